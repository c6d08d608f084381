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

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import backproject_pixels, transform_point
from gaafdex_core.hand.gestures import get_gesture
from gaafdex_core.hand.model import FINGERS, InspireHand, load_hand
from gaafdex_core.hand.surface import hand_surface_points
from gaafdex_core.hand.wrist import orientation_candidates, solve_wrist_pose
from gaafdex_core.proposal import Grasp, GraspProposal
from gaafdex_core.robot.arm import arm_target
from gaafdex_core.taxonomy import (
    check_gesture_id,
    check_task,
    gesture_for,
)

#: The corrected heatmap an operator's new contact gets: a Gaussian of this σ around it.
CORRECTED_HEAT_SIGMA_PX = 10.0
HAND_SAMPLES = 300  # surface points of the hand tested against the depth
#: how far behind the observed surface a hand point may lie before it counts as hidden
HIDDEN_MARGIN_M = 0.02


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


def hidden_depth(capture: RGBDCapture, pts_camera: np.ndarray, margin_m: float) -> np.ndarray:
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
                            *, hidden_margin_m: float = HIDDEN_MARGIN_M) -> np.ndarray:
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
    hidden = hidden_depth(capture, pts_cam, hidden_margin_m).mean(axis=1)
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
    gesture_source: str | None = None,
) -> GraspProposal:
    """A :class:`GraspProposal` from a capture, a heatmap (H×W, [0, 1]) and a task.

    ``gesture_id`` defaults to the published one for the capture's tool; ``finger`` to the
    gesture's functional finger; ``joints`` to the gesture's joint values; ``R_world_hand``
    to the surface rule of :mod:`gaafdex_core.hand.wrist`. ``contact_mask`` (H×W bool, an
    object's pixels): the contact and its normal come from the depth inside it only; the
    hand's orientation still avoids every surface the camera sees. ``gesture_source`` says
    where the gesture came from (:data:`~gaafdex_core.proposal.GESTURE_SOURCES`): by default
    ``"tool: T"`` when FAH's table gave it for the capture's tool, else ``"given"``.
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
        arm=arm_target(hand, q, finger, grasp.T_world_hand).to_json(),
        gesture_source=gesture_source or (
            "given" if gesture_id is not None else f"tool: {capture.tool}"))
