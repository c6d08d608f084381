"""The grasp and the proposal as values, and their JSON: :class:`Grasp` (what a proposal and a
record hold), :class:`GraspProposal` (the proposal file), and the checks of every field a file
may hold (numbers that are numbers, rigid poses, pixels inside the image)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture.rgbd import check_pose
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import transform_point
from gaafdex_core.hand.model import ACTUATED_JOINTS, FINGERS, TIP_LINKS, InspireHand, load_hand
from gaafdex_core.io import read_json, write_json
from gaafdex_core.robot.arm import check_arm
from gaafdex_core.taxonomy import (
    NUM_GESTURES,
    check_gesture_id,
    check_task,
    check_tool,
)

#: The proposal file's schema: 2 nests the grasp (:class:`Grasp`) under ``grasp``.
SCHEMA_VERSION = 2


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


#: the parts of a proposal's confidence (:mod:`gaafdex_core.confidence` says what each is)
CONFIDENCE_PARTS = ("object_margin", "task_probability", "heat_concentration",
                    "heat_peak_share", "heat_on_object", "gesture_probability",
                    "gesture_margin", "depth_at_contact", "normal_agreement", "hand_clearance",
                    "registration_fitness", "maps_agree")


def check_confidence(value: Any, source: str | None, name: str = "confidence") -> None:
    """Check a ``confidence`` read from a file (a proposal's, a record's): a probability in
    [0, 1] or null, parts of :data:`CONFIDENCE_PARTS` each in [0, 1] or null, a known
    weakest part."""
    if not isinstance(value, Mapping):
        raise InputError(source, name, "a JSON object", value)
    prob = value.get("probability")
    if prob is not None and (isinstance(prob, bool) or not isinstance(prob, int | float)
                             or not 0.0 <= prob <= 1.0):
        raise InputError(source, f"{name}.probability", "a number in [0, 1] or null", prob)
    parts = value.get("parts")
    if not isinstance(parts, Mapping):
        raise InputError(source, f"{name}.parts", "a JSON object of the parts", parts)
    for k, x in parts.items():
        if k not in CONFIDENCE_PARTS:
            raise InputError(source, f"{name}.parts",
                             f"parts among {', '.join(CONFIDENCE_PARTS)}", k)
        if x is not None and (isinstance(x, bool) or not isinstance(x, int | float)
                              or not 0.0 <= x <= 1.0):
            raise InputError(source, f"{name}.parts.{k}", "a number in [0, 1] or null", x)
    weakest = value.get("weakest")
    if weakest is not None and weakest not in CONFIDENCE_PARTS:
        raise InputError(source, f"{name}.weakest", f"one of {', '.join(CONFIDENCE_PARTS)} or null",
                         weakest)


#: where a proposal's fine map came from
MAP_SOURCES = ("model", "registered")
#: where a proposal's gesture came from, the first word(s) of its ``gesture_source``
#: (``"tool: drill"``, ``"heads"``, ``"tool classifier: cup (0.67)"``, ``"given"``): FAH's
#: table for the tool named (or the capture's), the gesture heads' likeliest, FAH's table for
#: the tool classifier's likeliest tool of the task (``--gesture-from tool``), the caller's id
GESTURE_SOURCES = ("tool", "heads", "tool classifier", "given")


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
    #: where the fine map came from: "model" (the heads', or the part memory's: ``model``
    #: says), "registered" (a known tool's fitted mesh, ``object.registration``); None in
    #: proposals written before it existed
    map_source: str | None = None
    #: how sure it is (:mod:`gaafdex_core.confidence`): {"probability" (of being accepted
    #: without correction, None uncalibrated), "parts", "weakest", "why", "calibration"};
    #: None in proposals written before it existed
    confidence: dict[str, Any] | None = None
    #: where the gesture came from (:data:`GESTURE_SOURCES`); None in proposals written
    #: before it existed
    gesture_source: str | None = None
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
                "checkpoint": self.checkpoint, "map_source": self.map_source,
                "confidence": self.confidence, "gesture_source": self.gesture_source}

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
        map_source = obj.get("map_source")
        if map_source not in (None, *MAP_SOURCES):
            raise InputError(source, "map_source", " or ".join(MAP_SOURCES), map_source)
        confidence = obj.get("confidence")
        if confidence is not None:
            check_confidence(confidence, source)
        said = obj.get("gesture_source")
        if said is not None and (not isinstance(said, str)
                                 or said.split(":", 1)[0] not in GESTURE_SOURCES):
            raise InputError(source, "gesture_source", "a text beginning with one of "
                             + ", ".join(GESTURE_SOURCES), said)
        return cls(str(obj["capture_id"]), obj["task"], obj.get("tool"), grasp,
                   str(obj["gesture_name"]), list(obj["normal_camera"]),
                   list(obj["normal_world"]), [list(r) for r in obj["T_camera_hand"]],
                   [list(p) for p in obj["top_pixels"]], obj.get("gesture_scores"),
                   obj.get("model"), target, candidates, arm,
                   obj.get("checkpoint") if isinstance(obj.get("checkpoint"), str) else None,
                   map_source, confidence, said)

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


def proposal_json(proposal: GraspProposal) -> str:
    """The proposal as indented JSON text."""
    return json.dumps(proposal.to_json(), indent=2)
