"""Post-processing: heatmap + depth + gesture → contact point, functional finger and wrist pose.

Contact rule (:func:`robust_contact`):
1. take the N brightest heatmap pixels that have valid depth;
2. split their depths into layers wherever sorted depths jump by more than
   ``max(layer_gap_m, layer_gap_rel · depth)``; layers holding less than ``min_layer_fraction``
   of the pixels (and fewer than 3) are isolated outliers (flying pixels, specks);
3. keep the nearest remaining layer: a heatmap that spills over an object's edge also covers
   whatever lies behind it (the published method's failure case: a tool rack behind a
   button), and the tool being touched is in front;
4. in 3-D, drop points farther than 3 robust standard deviations (MAD) from the layer's
   median; the contact is the layer point nearest the heat-weighted centroid, so it always
   lies on the measured surface.

The surface normal is the smallest principal axis of the valid points in a window around the
contact pixel (same depth layer), turned towards the camera. The hand orientation and the
wrist solve are those of :mod:`gaafdex_core.hand.wrist`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.capture.rgbd import check_pose
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import backproject_pixels, transform_point
from gaafdex_core.hand.gestures import get_gesture
from gaafdex_core.hand.model import ACTUATED_JOINTS, FINGERS, TIP_LINKS, InspireHand, load_hand
from gaafdex_core.hand.surface import hand_surface_points
from gaafdex_core.hand.wrist import orientation_candidates, solve_wrist_pose
from gaafdex_core.io import read_json, write_json
from gaafdex_core.robot.arm import arm_target, check_arm
from gaafdex_core.taxonomy import (
    NUM_GESTURES,
    check_gesture_id,
    check_task,
    check_tool,
    gesture_for,
)

#: The proposal file's schema: 2 nests the grasp (:class:`Grasp`) under ``grasp``.
SCHEMA_VERSION = 2
#: The corrected heatmap an operator's new contact gets: a Gaussian of this σ around it.
CORRECTED_HEAT_SIGMA_PX = 10.0
HAND_SAMPLES = 300  # surface points of the hand tested against the depth


@dataclass(frozen=True)
class ContactParams:
    """Settings of the contact rule (see the module docstring)."""

    top_n: int = 50
    layer_gap_m: float = 0.015
    layer_gap_rel: float = 0.03
    min_layer_fraction: float = 0.1
    normal_window_px: int = 7


@dataclass
class Contact:
    """A robust contact: pixel (u, v), camera-frame point and normal, and the pixels used."""

    pixel: tuple[int, int]
    point_camera: np.ndarray
    normal_camera: np.ndarray
    used_pixels: np.ndarray  # K×2 (u, v) of the top-N pixels kept
    rejected_pixels: np.ndarray  # M×2 of the top-N pixels dropped (background, outliers)


def _finite(obj: Mapping[str, Any], key: str, shape: tuple[int, ...], source: str | None
            ) -> np.ndarray:
    try:
        raw = np.asarray(obj[key])
    except (TypeError, ValueError):  # ragged lists
        raise InputError(source, key, f"numbers of shape {shape}", obj[key]) from None
    if raw.dtype.kind not in "iuf":  # strings, booleans, nulls, objects: never converted
        raise InputError(source, key, f"numbers of shape {shape}", obj[key])
    arr = raw.astype(np.float64)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise InputError(source, key, f"finite numbers of shape {shape}", obj[key])
    return arr


def check_pixels(value: Any, source: str | None, name: str,
                 size: tuple[int, int] | None = None) -> np.ndarray:
    """A list of ``[u, v]`` pixels: non-negative integers, inside a ``(width, height)`` image
    when ``size`` is given (an :class:`InputError` naming ``name`` otherwise)."""
    expected = "a list of [u, v] pixels (non-negative integers" + (
        f" inside the {size[0]}×{size[1]} image)" if size else ")")
    try:
        arr = np.asarray(value) if isinstance(value, list) else None
    except ValueError:  # ragged
        arr = None
    if arr is None or (arr.size and (arr.ndim != 2 or arr.shape[1] != 2
                                     or arr.dtype.kind not in "iu" or (arr < 0).any())):
        raise InputError(source, name, expected, value)
    arr = arr.reshape(-1, 2).astype(np.int64)
    if size is not None and ((arr[:, 0] >= size[0]).any() or (arr[:, 1] >= size[1]).any()):
        raise InputError(source, name, expected, value)
    return arr


GRASP_FIELDS = ("contact_pixel", "contact_camera", "contact_world", "functional_finger",
                "gesture_id", "joints", "T_world_hand")


@dataclass(frozen=True, eq=False)
class Grasp:
    """One grasp, the same value from proposal to record to export: where the functional
    fingertip touches (``contact_pixel`` (u, v), ``contact_camera`` / ``contact_world``, 3-D,
    metres), which finger, the gesture and its 6 actuated joint values (radians, by name),
    and the wrist pose ``T_world_hand`` (maps ``R_hand_base_link`` points into the world)."""

    contact_pixel: tuple[int, int]
    contact_camera: np.ndarray
    contact_world: np.ndarray
    functional_finger: str
    gesture_id: int
    joints: Mapping[str, float]
    T_world_hand: np.ndarray

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (arrays as lists, joints in the URDF's actuated order)."""
        return {"contact_pixel": [int(self.contact_pixel[0]), int(self.contact_pixel[1])],
                "contact_camera": [float(x) for x in self.contact_camera],
                "contact_world": [float(x) for x in self.contact_world],
                "functional_finger": self.functional_finger,
                "gesture_id": int(self.gesture_id),
                "joints": {n: float(self.joints[n]) for n in ACTUATED_JOINTS},
                "T_world_hand": np.asarray(self.T_world_hand, dtype=np.float64).tolist()}

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Grasp) and self.to_json() == other.to_json()

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_json(cls, obj: Any, *, source: str | None = None, field_name: str = "grasp"
                  ) -> Grasp:
        """Read and validate :meth:`to_json`'s form; a bad field is an :class:`InputError`
        naming ``field_name.field``."""
        if not isinstance(obj, Mapping):
            raise InputError(source, field_name, "a JSON object", type(obj).__name__)
        missing = [f for f in GRASP_FIELDS if f not in obj]
        if missing:
            raise InputError(source, f"{field_name}.{missing[0]}", "a value",
                             "the field is missing")
        try:
            pixel = _finite(obj, "contact_pixel", (2,), source)
            if np.any(pixel != np.round(pixel)) or np.any(pixel < 0):
                raise InputError(source, "contact_pixel", "two non-negative integers (u, v)",
                                 obj["contact_pixel"])
            check_gesture_id(obj["gesture_id"], source=source, field="gesture_id")
            if obj["functional_finger"] not in FINGERS:
                raise InputError(source, "functional_finger", f"one of {', '.join(FINGERS)}",
                                 obj["functional_finger"])
            if not isinstance(obj["joints"], Mapping):
                raise InputError(source, "joints", "a mapping of joint name to radians",
                                 obj["joints"])
            joints = load_hand().check_actuated(obj["joints"], source=source)
            return cls((int(pixel[0]), int(pixel[1])),
                       _finite(obj, "contact_camera", (3,), source),
                       _finite(obj, "contact_world", (3,), source),
                       str(obj["functional_finger"]), int(obj["gesture_id"]), joints,
                       check_pose(_finite(obj, "T_world_hand", (4, 4), source),
                                  source=source, field_name="T_world_hand"))
        except InputError as err:
            raise InputError(source, f"{field_name}.{err.field}", err.expected, err.got
                             ) from None

    def fingertip_world(self, hand: InspireHand) -> np.ndarray:
        """Where the posed hand's functional fingertip is, world frame (on the contact
        unless the wrist was moved by hand)."""
        tip = hand.link_poses(self.joints)[TIP_LINKS[self.functional_finger]][:3, 3]
        return transform_point(self.T_world_hand, tip)


@dataclass
class GraspProposal:
    """A complete grasp proposal for one capture and task: the :class:`Grasp` and what it
    came from (surface normals, the heatmap pixels used, the gesture scores, the model).

    ``T_camera_hand`` maps hand-frame points (``R_hand_base_link``) into the camera frame.
    """

    capture_id: str
    task: str
    tool: str | None
    grasp: Grasp
    gesture_name: str
    normal_camera: list[float]
    normal_world: list[float]
    T_camera_hand: list[list[float]]
    top_pixels: list[list[int]]
    gesture_scores: list[float] | None = None
    model: str | None = None
    #: the object worked on: {"id" (a candidate's, or None for a box), "box" [u0, v0, u1,
    #: v1], "score"}; None for the whole image
    object: dict[str, Any] | None = None
    #: every candidate scored when the object was chosen: [{"id", "box", "score"}]
    candidates: list[dict[str, Any]] | None = None
    #: the arm's flange target (:class:`~gaafdex_core.robot.arm.ArmTarget`, base = world)
    arm: dict[str, Any] | None = None
    #: the checkpoint that made it (name and weights hash; a batch run writes it)
    checkpoint: str | None = None
    schema_version: int = SCHEMA_VERSION
    #: where this copy came from ("model", or "batch DIR"); not written to the JSON
    source: str | None = field(default=None, compare=False)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {"schema_version": self.schema_version, "capture_id": self.capture_id,
                "task": self.task, "tool": self.tool, "grasp": self.grasp.to_json(),
                "gesture_name": self.gesture_name, "normal_camera": list(self.normal_camera),
                "normal_world": list(self.normal_world),
                "T_camera_hand": [list(r) for r in self.T_camera_hand],
                "top_pixels": [list(p) for p in self.top_pixels],
                "gesture_scores": self.gesture_scores, "model": self.model,
                "object": self.object, "candidates": self.candidates, "arm": self.arm,
                "checkpoint": self.checkpoint}

    @classmethod
    def from_json(cls, obj: Any, *, source: str | None = None) -> GraspProposal:
        """Read a proposal back from :meth:`to_json`'s form, validating every field."""
        if not isinstance(obj, Mapping):
            raise InputError(source, None, "a JSON object", type(obj).__name__)
        if obj.get("schema_version") != SCHEMA_VERSION:
            raise InputError(source, "schema_version", f"{SCHEMA_VERSION}",
                             obj.get("schema_version"))
        for key in ("capture_id", "task", "grasp", "gesture_name", "normal_camera",
                    "normal_world", "T_camera_hand", "top_pixels"):
            if key not in obj:
                raise InputError(source, key, "a value", "the field is missing")
        check_task(obj["task"], source=source)
        grasp = Grasp.from_json(obj["grasp"], source=source)
        for key, shape in (("normal_camera", (3,)), ("normal_world", (3,)),
                           ("T_camera_hand", (4, 4))):
            _finite(obj, key, shape, source)
        check_pose(obj["T_camera_hand"], source=source, field_name="T_camera_hand")
        check_pixels(obj["top_pixels"], source, "top_pixels")
        scores = obj.get("gesture_scores")
        if scores is not None:
            _finite(obj, "gesture_scores", (NUM_GESTURES,), source)
        if obj.get("tool") is not None:
            check_tool(obj["tool"], source=source)
        target = obj.get("object")
        if target is not None:
            check_object_ref(target, source, "object")
        candidates = obj.get("candidates")
        if candidates is not None:
            if not isinstance(candidates, list):
                raise InputError(source, "candidates", "a list of objects", candidates)
            for i, c in enumerate(candidates):
                check_object_ref(c, source, f"candidates[{i}]")
        arm = obj.get("arm")
        if arm is not None:
            check_arm(arm, source, "arm")
        return cls(str(obj["capture_id"]), obj["task"], obj.get("tool"), grasp,
                   str(obj["gesture_name"]), list(obj["normal_camera"]),
                   list(obj["normal_world"]), [list(r) for r in obj["T_camera_hand"]],
                   [list(p) for p in obj["top_pixels"]], obj.get("gesture_scores"),
                   obj.get("model"), target, candidates, arm,
                   obj.get("checkpoint") if isinstance(obj.get("checkpoint"), str) else None)

    def save(self, path: str | Path) -> None:
        """Write the proposal as JSON (atomically)."""
        write_json(Path(path), self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> GraspProposal:
        """Read a proposal JSON file."""
        return cls.from_json(read_json(Path(path)), source=str(path))


def check_object_ref(value: Any, source: str | None, name: str) -> None:
    """Check a reference to an object of a capture (a proposal's ``object`` or one of its
    ``candidates``, a record's ``object``): an id (an integer or null), a box of four
    integers with u0 < u1 and v0 < v1, an optional finite score."""
    if not isinstance(value, Mapping):
        raise InputError(source, name, "a JSON object", value)
    oid = value.get("id")
    if oid is not None and (isinstance(oid, bool) or not isinstance(oid, int) or oid < 0):
        raise InputError(source, f"{name}.id", "a candidate id (an integer ≥ 0) or null", oid)
    box = value.get("box")
    if (not isinstance(box, list) or len(box) != 4
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in box)
            or not (box[0] < box[2] and box[1] < box[3])):
        raise InputError(source, f"{name}.box", "[u0, v0, u1, v1] integers, u0 < u1, v0 < v1",
                         box)
    score = value.get("score")
    if score is not None and not (isinstance(score, int | float) and np.isfinite(score)):
        raise InputError(source, f"{name}.score", "a finite number", score)


# ---------------------------------------------------------------------------- contact


def check_heatmap(heatmap: np.ndarray, capture: RGBDCapture, *, source: str | None = None
                  ) -> np.ndarray:
    """Validate a heatmap against its capture: H×W like the image, finite, not all zero."""
    heat = np.asarray(heatmap, dtype=np.float32)
    if heat.shape != (capture.height, capture.width):
        raise InputError(source, "heatmap", f"the capture's size {capture.width}×"
                         f"{capture.height} (W×H)", f"shape {heat.shape}")
    if not np.all(np.isfinite(heat)):
        raise InputError(source, "heatmap", "finite values in [0, 1]", "NaN or infinite values")
    if not float(heat.max()) > 0.0:
        raise InputError(source, "heatmap", "some positive heat", "an all-zero heatmap")
    return heat


def _layers(z: np.ndarray, gap_m: float, gap_rel: float) -> np.ndarray:
    """Layer label per depth value (0 = nearest), split at large jumps of sorted depth."""
    order = np.argsort(z)
    zs = z[order]
    jumps = np.diff(zs) > np.maximum(gap_m, gap_rel * zs[:-1])
    labels_sorted = np.concatenate([[0], np.cumsum(jumps)])
    labels = np.empty_like(labels_sorted)
    labels[order] = labels_sorted
    return labels


def robust_contact(capture: RGBDCapture, heatmap: np.ndarray,
                   params: ContactParams = ContactParams(), *, source: str | None = None
                   ) -> Contact:
    """The contact of a heatmap on a capture, by the rule in the module docstring."""
    heat = check_heatmap(heatmap, capture, source=source)
    valid = capture.valid_depth & (heat > 0)
    if not valid.any():
        heat_file = f" ({source})" if source and source != capture.source else ""
        raise InputError(capture.depth_source or capture.source, "depth",
                         f"valid depth under the heatmap's non-zero pixels{heat_file}",
                         f"no valid (finite, positive) depth there "
                         f"({capture.valid_depth.mean():.1%} of the image has depth)")
    flat = np.flatnonzero(valid)
    n = min(params.top_n, flat.size)
    top = flat[np.argpartition(-heat.ravel()[flat], n - 1)[:n]]
    v, u = np.unravel_index(top, heat.shape)
    w = heat.ravel()[top].astype(np.float64)
    pts = backproject_pixels(capture.depth_m, u, v, capture.intrinsics)
    labels = _layers(pts[:, 2], params.layer_gap_m, params.layer_gap_rel)
    counts = np.bincount(labels)
    big = counts >= max(min(3, n), params.min_layer_fraction * n)
    if not big.any():  # every layer is tiny: take the heaviest one
        big = counts == counts.max()
    keep = labels == int(np.flatnonzero(big)[0])
    kp, kw = pts[keep], w[keep]
    med = np.median(kp, axis=0)
    dist = np.linalg.norm(kp - med, axis=1)
    mad = 1.4826 * np.median(dist) + 1e-4
    inl = dist <= 3.0 * mad
    kp, kw, ku, kv = kp[inl], kw[inl], u[keep][inl], v[keep][inl]
    centroid = (kp * kw[:, None]).sum(0) / kw.sum()
    i = int(np.argmin(np.linalg.norm(kp - centroid, axis=1)))
    pixel = (int(ku[i]), int(kv[i]))
    normal = surface_normal(capture, pixel, kp[i], params)
    used = np.zeros(n, dtype=bool)
    used[np.flatnonzero(keep)[inl]] = True
    return Contact(pixel, kp[i], normal, np.stack([u[used], v[used]], 1),
                   np.stack([u[~used], v[~used]], 1))


def surface_normal(capture: RGBDCapture, pixel: tuple[int, int], point: np.ndarray,
                   params: ContactParams = ContactParams()) -> np.ndarray:
    """Unit surface normal (camera frame, facing the camera) at a contact pixel."""
    u0, v0 = pixel
    r = params.normal_window_px
    grid_u, grid_v = np.meshgrid(np.arange(max(0, u0 - r), min(capture.width, u0 + r + 1)),
                                 np.arange(max(0, v0 - r), min(capture.height, v0 + r + 1)))
    us, vs = grid_u.ravel(), grid_v.ravel()
    ok = np.isfinite(capture.depth_m[vs, us])
    us, vs = us[ok], vs[ok]
    pts = backproject_pixels(capture.depth_m, us, vs, capture.intrinsics)
    gap = max(params.layer_gap_m, params.layer_gap_rel * point[2])
    pts = pts[np.abs(pts[:, 2] - point[2]) <= gap]
    view = point / np.linalg.norm(point)
    if len(pts) < 3:
        return -view
    centred = pts - pts.mean(0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if s[1] < 1e-9:  # collinear points: no plane
        return -view
    n = vt[-1]
    return n if np.dot(n, view) < 0 else -n


# ---------------------------------------------------------------------------- orientation


def _hidden_depth(capture: RGBDCapture, pts_camera: np.ndarray, margin_m: float) -> np.ndarray:
    """Per point (…×3, camera frame): how far beyond ``margin_m`` it lies behind the surface
    the camera sees at its pixel (0 where it is in front, or nothing is known there).
    """
    K = capture.intrinsics
    z = pts_camera[..., 2]
    safe = np.where(z > 1e-3, z, 1.0)
    u = np.round(K.fx * pts_camera[..., 0] / safe + K.cx).astype(np.int64)
    v = np.round(K.fy * pts_camera[..., 1] / safe + K.cy).astype(np.int64)
    inside = (z > 1e-3) & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    observed = np.full(z.shape, np.nan, dtype=np.float64)
    observed[inside] = capture.depth_m[v[inside], u[inside]]
    behind = np.nan_to_num(z - observed, nan=0.0) - margin_m
    return np.clip(behind, 0.0, 0.2)


def choose_hand_orientation(capture: RGBDCapture, hand: InspireHand,
                            joints: Mapping[str, float], finger: str,
                            contact_camera: np.ndarray, normal_camera: np.ndarray,
                            *, hidden_margin_m: float = 0.02) -> np.ndarray:
    """``R_camera_hand`` for a contact: the rule of :mod:`gaafdex_core.hand.wrist` unless the
    hand would then sit inside or under what the camera sees.

    Candidates around the rule (:func:`~gaafdex_core.hand.wrist.orientation_candidates`)
    are scored by how far the hand's surface points lie more than ``hidden_margin_m``
    behind the observed depth (a hand under the table or through the tool), then by how far
    they depart from the rule; the lowest score wins.
    """
    Rs, prior = orientation_candidates(hand, joints, finger, normal_camera,
                                       contact_camera / np.linalg.norm(contact_camera))
    pts = hand_surface_points(hand, joints, HAND_SAMPLES)
    tip = hand.link_poses(joints)[f"R_{finger}_tip"][:3, 3]
    t = contact_camera[None] - Rs @ tip
    pts_cam = np.swapaxes(Rs @ pts.T, 1, 2) + t[:, None, :]
    hidden = _hidden_depth(capture, pts_cam, hidden_margin_m).mean(axis=1)
    return Rs[int(np.argmin(100.0 * hidden + prior))]


# ---------------------------------------------------------------------------- the grasp


def resolve_gesture(task: str, tool: str | None, gesture_id: int | None,
                    *, source: str | None = None) -> int:
    """The gesture to use: the one given, else the published one for (task, tool)."""
    if gesture_id is not None:
        return check_gesture_id(gesture_id, source=source)
    if tool is None:
        raise InputError(source, "gesture", "a gesture id (the capture names no tool, so the "
                         "task alone does not fix one)", None)
    gid = gesture_for(task, tool)
    if gid is None:
        raise InputError(source, "gesture", f"a gesture id ({task} {tool} is not one of FAH's "
                         "task–tool pairs)", None)
    return gid


def grasp_at_pixel(capture: RGBDCapture, pixel: tuple[int, int], *, gesture_id: int,
                   finger: str, joints: Mapping[str, float], hand: InspireHand,
                   point_camera: np.ndarray | None = None,
                   normal_camera: np.ndarray | None = None,
                   R_world_hand: np.ndarray | None = None,
                   source: str | None = None) -> Grasp:
    """The grasp whose ``finger`` tip touches the capture at ``pixel`` (u, v) in a hand pose.

    What :func:`propose_grasp` ends with and every edit of an operator calls: the contact
    point is the pixel's back-projected depth (or ``point_camera``); the hand orientation
    ``R_world_hand`` when given (an edit that keeps the hand's orientation), else the rule
    of :func:`choose_hand_orientation` at the surface normal (``normal_camera``, else
    :func:`surface_normal`); then the wrist that puts the tip on the contact.
    """
    if finger not in FINGERS:
        raise InputError(source, "finger", f"one of {', '.join(FINGERS)}", finger)
    q = hand.check_actuated(joints, source=source)
    u, v = int(pixel[0]), int(pixel[1])
    if not (0 <= u < capture.width and 0 <= v < capture.height):
        raise InputError(source, "contact pixel", f"a pixel inside the {capture.width}×"
                         f"{capture.height} image", (u, v))
    if point_camera is None:
        if not np.isfinite(capture.depth_m[v, u]):
            raise InputError(source or capture.source, "depth", "valid depth at the contact "
                             "pixel", f"no depth at ({u}, {v})")
        point_camera = backproject_pixels(capture.depth_m, np.array([u]), np.array([v]),
                                          capture.intrinsics)[0]
    p_cam = np.asarray(point_camera, dtype=np.float64)
    T_wc = capture.T_world_camera
    if R_world_hand is None:
        n = surface_normal(capture, (u, v), p_cam) if normal_camera is None else normal_camera
        R_world_hand = T_wc[:3, :3] @ choose_hand_orientation(capture, hand, q, finger, p_cam,
                                                              np.asarray(n))
    p_world = transform_point(T_wc, p_cam)
    T_world_hand = solve_wrist_pose(hand, q, finger, p_world, R_world_hand)
    return Grasp((u, v), p_cam, p_world, finger, int(gesture_id), q, T_world_hand)


def corrected_heatmap(shape_hw: tuple[int, int], pixel: tuple[int, int], *,
                      sigma_px: float = CORRECTED_HEAT_SIGMA_PX) -> np.ndarray:
    """The heatmap of an operator's contact: H×W float32, a Gaussian peaking (1) at it."""
    h, w = shape_hw
    yy, xx = np.mgrid[0:h, 0:w]
    u, v = pixel
    return np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma_px ** 2)).astype(np.float32)


def propose_grasp(
    capture: RGBDCapture,
    heatmap: np.ndarray,
    task: str,
    *,
    gesture_id: int | None = None,
    finger: str | None = None,
    joints: Mapping[str, float] | None = None,
    R_world_hand: np.ndarray | None = None,
    hand: InspireHand | None = None,
    params: ContactParams = ContactParams(),
    contact_mask: np.ndarray | None = None,
    gesture_scores: list[float] | None = None,
    model: str | None = None,
    source: str | None = None,
) -> GraspProposal:
    """A :class:`GraspProposal` from a capture, a heatmap (H×W, [0, 1]) and a task.

    ``gesture_id`` defaults to the published one for the capture's tool; ``finger`` to the
    gesture's functional finger; ``joints`` to the gesture's joint values; ``R_world_hand``
    to the surface rule of :mod:`gaafdex_core.hand.wrist`. ``contact_mask`` (H×W bool, an
    object's pixels): the contact and its normal come from the depth inside it only; the
    hand's orientation still avoids every surface the camera sees.
    """
    check_task(task, source=source)
    hand = hand or load_hand()
    gid = resolve_gesture(task, capture.tool, gesture_id, source=source)
    gesture = get_gesture(gid)
    finger = finger or gesture.functional_finger
    q = hand.check_actuated(joints if joints is not None else gesture.joints, source=source)
    contact_capture = capture
    if contact_mask is not None:
        mask = np.asarray(contact_mask, dtype=bool)
        if mask.shape != (capture.height, capture.width):
            raise InputError(source, "contact_mask", f"the capture's size {capture.width}×"
                             f"{capture.height} (W×H)", f"shape {mask.shape}")
        contact_capture = replace(capture, depth_m=np.where(mask, capture.depth_m, np.nan))
    contact = robust_contact(contact_capture, heatmap, params, source=source)
    grasp = grasp_at_pixel(capture, contact.pixel, gesture_id=gid, finger=finger, joints=q,
                           hand=hand, point_camera=contact.point_camera,
                           normal_camera=contact.normal_camera, R_world_hand=R_world_hand,
                           source=source)
    T_wc = capture.T_world_camera
    return GraspProposal(
        capture_id=capture.capture_id, task=task, tool=capture.tool, grasp=grasp,
        gesture_name=gesture.name, normal_camera=contact.normal_camera.tolist(),
        normal_world=(T_wc[:3, :3] @ contact.normal_camera).tolist(),
        T_camera_hand=(np.linalg.inv(T_wc) @ grasp.T_world_hand).tolist(),
        top_pixels=contact.used_pixels.tolist(), gesture_scores=gesture_scores, model=model,
        arm=arm_target(hand, q, finger, grasp.T_world_hand).to_json())


def proposal_json(proposal: GraspProposal) -> str:
    """The proposal as indented JSON text."""
    return json.dumps(proposal.to_json(), indent=2)
