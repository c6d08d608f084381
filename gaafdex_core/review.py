"""The review session: one operator's state over a folder of captures, with every change saved
as a correction record — the app's whole logic, without a browser (the app only draws it).

A session opens a scene and a task, gets the model's proposal (cached per scene × task and
shared between sessions), and applies the operator's corrections: another gesture, finger
or joint values (the wrist is re-solved so the fingertip stays on the contact), a new contact
point (a corrected heatmap centred on it, the wrist re-solved), or a wrist pose set by hand.
Accept / reject / skip finish a record; undo and reset to the prediction go back.
"""

from __future__ import annotations

import copy
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaafdex_core.capture import (
    RGBDCapture,
    backproject_pixels,
    load_capture_folder,
    point_cloud,
    transform_points,
)
from gaafdex_core.errors import InputError
from gaafdex_core.grasp import (
    GraspProposal,
    choose_hand_orientation,
    surface_normal,
)
from gaafdex_core.hand.gestures import get_gesture
from gaafdex_core.hand.model import FINGERS, InspireHand, load_hand
from gaafdex_core.hand.wrist import solve_wrist_pose
from gaafdex_core.records import (
    FINAL_STATUSES,
    CorrectionRecord,
    GraspFields,
    ReviewStore,
    record_id,
)
from gaafdex_core.render import blend_heat
from gaafdex_core.taxonomy import TASKS, check_task, tasks_for_tool

CORRECTED_HEAT_SIGMA_PX = 10.0
DEFAULT_MAX_POINTS = 100_000


class SceneCloud:
    """A capture's point cloud for display and picking.

    Display: a deterministic subset of at most ``max_points`` valid pixels, back-projected
    into the world frame. Picking: the full cloud, in the camera frame, built on the first
    click (a click ray is moved into the camera frame instead of the cloud into the world).
    """

    def __init__(self, capture: RGBDCapture, max_points: int = DEFAULT_MAX_POINTS) -> None:
        valid = np.flatnonzero(np.isfinite(capture.depth_m).ravel())
        if valid.size == 0:
            raise InputError(capture.source, "depth", "some valid depth pixels", "none")
        if valid.size > max_points:
            valid = valid[np.linspace(0, valid.size - 1, max_points).round().astype(np.int64)]
        v, u = np.divmod(valid, capture.width)
        self.capture = capture
        self.pixels = np.stack([u, v], axis=-1).astype(np.int32)  # displayed points' (u, v)
        cam = backproject_pixels(capture.depth_m, u, v, capture.intrinsics)
        self.points = transform_points(capture.T_world_camera, cam).astype(np.float32)
        self.rgb = capture.color[v, u]
        self._full: tuple[np.ndarray, np.ndarray] | None = None

    def colors(self, heatmap: np.ndarray, mode: str, opacity: float) -> np.ndarray:
        """The displayed points' colours in a colour mode."""
        return blend_heat(self.rgb, heatmap[self.pixels[:, 1], self.pixels[:, 0]], mode,
                          opacity)

    def full_cloud(self) -> tuple[np.ndarray, np.ndarray]:
        """Every valid pixel: camera-frame points N×3 and their (u, v)."""
        if self._full is None:
            pc = point_cloud(self.capture)
            self._full = (pc.points, pc.pixels)
        return self._full

    def pick(self, origin: np.ndarray, direction: np.ndarray, *,
             cones: tuple[float, ...] = (0.002, 0.004, 0.008, 0.016),
             min_radius_m: float = 0.0015, layer_m: float = 0.01) -> tuple[int, int] | None:
        """The pixel (u, v) of the cloud point a world-frame click ray hits. Of the full
        cloud's points within ``max(min_radius_m, cone × distance)`` of the ray, for the
        narrowest cone of ``cones`` that holds any (dense clouds pick precisely, sparse or
        holed ones still pick): those within ``layer_m`` of the nearest along the ray (the
        front surface), and of those the one closest to the ray. None when even the widest
        cone holds no point."""
        T = self.capture.T_world_camera
        o = T[:3, :3].T @ (np.asarray(origin, np.float64) - T[:3, 3])
        d = T[:3, :3].T @ np.asarray(direction, np.float64)
        d = d / np.linalg.norm(d)
        points, pixels = self.full_cloud()
        rel = points.astype(np.float64) - o
        t = rel @ d
        perp = np.linalg.norm(rel - t[:, None] * d, axis=1)
        ahead = t > 0
        for cone in cones:
            near = np.flatnonzero(ahead & (perp <= np.maximum(min_radius_m, cone * t)))
            if near.size:
                front = near[t[near] <= t[near].min() + layer_m]
                best = front[np.argmin(perp[front])]
                return int(pixels[best][0]), int(pixels[best][1])
        return None


@dataclass
class SceneEntry:
    """A capture folder of the scene list: loaded lazily; ``error`` says why it cannot be."""

    folder: Path
    capture_id: str
    tool: str | None = None
    tasks: tuple[str, ...] = ()
    error: str | None = None


def scan_scenes(folder: Path) -> list[SceneEntry]:
    """Every capture folder below ``folder``; a corrupt one is listed with its error."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "--scenes", "a folder of capture folders", "no such folder")
    out = []
    for sub in sorted(p for p in folder.iterdir() if (p / "camera.json").exists()):
        try:
            cap = load_capture_folder(sub)
            out.append(SceneEntry(sub, cap.capture_id, cap.tool, cap.tasks))
        except InputError as err:
            out.append(SceneEntry(sub, sub.name, error=str(err)))
    if not out:
        raise InputError(folder, "--scenes", "at least one capture folder (with camera.json)",
                         "none")
    return out


def review_pairs(scenes: list[SceneEntry]) -> list[tuple[int, str]]:
    """Every (scene index, task) to review: each readable scene's own tasks (or its tool's,
    or all six when it names neither)."""
    out = []
    for i, e in enumerate(scenes):
        if not e.error:
            out += [(i, t) for t in e.tasks or (tasks_for_tool(e.tool) if e.tool else TASKS)]
    return out


@dataclass
class GraspState:
    """What the operator sees and edits for one scene × task."""

    gesture_id: int
    finger: str
    joints: dict[str, float]
    contact_pixel: tuple[int, int]
    contact_camera: np.ndarray
    T_world_hand: np.ndarray
    heatmap: np.ndarray
    heatmap_source: str  # "model" or "corrected"

    def fields(self, capture: RGBDCapture) -> GraspFields:
        T = capture.T_world_camera
        world = T[:3, :3] @ self.contact_camera + T[:3, 3]
        return GraspFields(list(map(int, self.contact_pixel)), self.contact_camera.tolist(),
                           world.tolist(), self.finger, int(self.gesture_id),
                           {k: float(v) for k, v in self.joints.items()},
                           np.asarray(self.T_world_hand).tolist())


class PredictionCache:
    """Model proposals per (capture id, task), shared by every session of a server.

    ``predictor`` is a :class:`~gaafdex_core.predict.Predictor` (anything with its
    ``predict`` and ``name``), or None with ``unavailable`` saying why there is no model.
    """

    def __init__(self, predictor, *, hand: InspireHand | None = None,
                 unavailable: str | None = None) -> None:
        self.predictor = predictor
        self.hand = hand
        self.unavailable = unavailable
        self._cache: dict[tuple[str, str], tuple[GraspProposal, np.ndarray]] = {}
        self._lock = threading.Lock()

    @property
    def model_name(self) -> str:
        return self.predictor.name if self.predictor is not None else "no model"

    @property
    def checkpoint_version(self) -> str | None:
        """The checkpoint's name and weights hash (None without a model)."""
        ck = getattr(self.predictor, "checkpoint", None)
        return ck.version if ck is not None else None

    def get(self, capture: RGBDCapture, task: str) -> tuple[GraspProposal, np.ndarray]:
        """The proposal and fine heatmap (computed once per capture × task)."""
        key = (capture.capture_id, task)
        hit = self._cache.get(key)  # a cached answer never waits for a running inference
        if hit is not None:
            return hit
        with self._lock:  # one inference at a time (the background prefetch, other tabs)
            if key not in self._cache:
                if self.predictor is None:
                    raise InputError(None, "--checkpoint", "a model checkpoint",
                                     self.unavailable or "none loaded")
                proposal, maps = self.predictor.predict(capture, task, hand=self.hand)
                self._cache[key] = (proposal, maps["fine"])
            return self._cache[key]


class ReviewSession:
    """One operator's review (one browser tab in the app)."""

    def __init__(self, scenes: list[SceneEntry], store: ReviewStore,
                 predictions: PredictionCache, *, operator: str = "operator",
                 hand: InspireHand | None = None) -> None:
        self.scenes = scenes
        self.store = store
        self.predictions = predictions
        self.operator = operator
        self.hand = hand or load_hand()
        self.scene_index = -1
        self.capture: RGBDCapture | None = None
        self.task: str | None = None
        self.proposal: GraspProposal | None = None
        self.model_heatmap: np.ndarray | None = None
        self.state: GraspState | None = None
        self.status = "draft"
        self.reject_reason: str | None = None
        self.revision = 0
        self._undo: list[tuple[GraspState, str, str | None]] = []
        self._opened = time.monotonic()
        self._spent_before = 0.0

    # ------------------------------------------------------------------ navigation

    @property
    def scene(self) -> SceneEntry:
        return self.scenes[self.scene_index]

    def task_choices(self, entry: SceneEntry | None = None) -> list[str]:
        """Tasks for a scene: those of the capture and of its tool first, then the rest."""
        entry = entry or self.scene
        first = list(dict.fromkeys([*entry.tasks, *(tasks_for_tool(entry.tool)
                                                    if entry.tool else [])]))
        return first + [t for t in TASKS if t not in first]

    def open_scene(self, index: int, task: str | None = None) -> None:
        """Load a scene (a corrupt one raises :class:`InputError` and nothing changes)."""
        entry = self.scenes[index]
        if entry.error:
            raise InputError(entry.folder, None, "a readable capture", entry.error)
        capture = load_capture_folder(entry.folder)
        self.scene_index, self.capture = index, capture
        self.open_task(task or self.task_choices(entry)[0])

    def open_task(self, task: str) -> None:
        """Show the model's proposal for ``task``, or the saved record when there is one."""
        assert self.capture is not None, "open a scene first"
        check_task(task)
        self.task, self.proposal, self.model_heatmap, self.state = task, None, None, None
        proposal, heat = self.predictions.get(self.capture, task)
        self.task, self.proposal, self.model_heatmap = task, proposal, heat
        self._undo.clear()
        saved = self.store.load(record_id(self.capture.capture_id, task))
        self.state = self._state_from_proposal()
        self.status, self.reject_reason, self.revision = "draft", None, 0
        self._spent_before = 0.0
        if saved is not None:
            self.revision = saved.revision
            self.status, self.reject_reason = saved.status, saved.reject_reason
            self._spent_before = saved.seconds_spent
            self.state = self._state_from_fields(saved.grasp, saved.heatmap_path,
                                                 saved.heatmap_source)
        self._opened = time.monotonic()

    def _state_from_proposal(self) -> GraspState:
        p = self.proposal
        assert p is not None and self.model_heatmap is not None
        return GraspState(p.gesture_id, p.functional_finger, dict(p.joints),
                          tuple(p.contact_pixel), np.asarray(p.contact_camera),
                          np.asarray(p.T_world_hand), self.model_heatmap, "model")

    def _state_from_fields(self, g: GraspFields, heatmap_path: str | None,
                           heatmap_source: str) -> GraspState:
        import cv2

        heat, source = self.model_heatmap, "model"
        if heatmap_path and heatmap_source == "corrected":
            img = cv2.imread(str(self.store.root / heatmap_path), cv2.IMREAD_GRAYSCALE)
            if img is not None:
                heat, source = img.astype(np.float32) / 255.0, "corrected"
        return GraspState(g.gesture_id, g.functional_finger, dict(g.joints),
                          tuple(g.fingertip_pixel), np.asarray(g.contact_camera),
                          np.asarray(g.T_world_hand), heat, source)

    # ------------------------------------------------------------------ edits

    def _edit(self) -> GraspState:
        assert self.state is not None, "open a scene first"
        self._undo.append((copy.deepcopy(self.state), self.status, self.reject_reason))
        return self.state

    def _resolve_wrist(self, state: GraspState) -> None:
        """Keep the hand's orientation, move it so the functional tip is on the contact."""
        assert self.capture is not None
        T_wc = self.capture.T_world_camera
        contact_world = T_wc[:3, :3] @ state.contact_camera + T_wc[:3, 3]
        state.T_world_hand = solve_wrist_pose(self.hand, state.joints, state.finger,
                                              contact_world, state.T_world_hand[:3, :3])

    def set_gesture(self, gesture_id: int) -> None:
        """Another gesture: its joint values and default finger; the tip stays on the contact."""
        g = get_gesture(gesture_id)
        s = self._edit()
        s.gesture_id, s.joints, s.finger = g.id, dict(g.joints), g.functional_finger
        self._resolve_wrist(s)
        self._changed()

    def set_finger(self, finger: str) -> None:
        """Another functional finger (its tip goes on the contact)."""
        if finger not in FINGERS:
            raise InputError(None, "Functional finger", f"one of {', '.join(FINGERS)}", finger)
        s = self._edit()
        s.finger = finger
        self._resolve_wrist(s)
        self._changed()

    def set_joint(self, name: str, value: float) -> None:
        """One joint value (radians, within its limits)."""
        q = self.hand.check_actuated(dict(self.state.joints, **{name: value}))  # type: ignore
        s = self._edit()
        s.joints = q
        self._resolve_wrist(s)
        self._changed()

    def move_contact(self, point_camera: np.ndarray, pixel: tuple[int, int], *,
                     keep_model_heatmap: bool = False) -> None:
        """Put the contact on a cloud point; re-orient and re-solve the hand; a corrected
        heatmap centred on the new contact replaces the model's unless kept."""
        assert self.capture is not None
        s = self._edit()
        s.contact_camera = np.asarray(point_camera, dtype=np.float64)
        s.contact_pixel = (int(pixel[0]), int(pixel[1]))
        normal = surface_normal(self.capture, s.contact_pixel, s.contact_camera)
        R_ch = choose_hand_orientation(self.capture, self.hand, s.joints, s.finger,
                                       s.contact_camera, normal)
        s.T_world_hand = np.eye(4)
        s.T_world_hand[:3, :3] = self.capture.T_world_camera[:3, :3] @ R_ch
        self._resolve_wrist(s)
        if not keep_model_heatmap:
            h, w = self.capture.height, self.capture.width
            yy, xx = np.mgrid[0:h, 0:w]
            u, v = s.contact_pixel
            s.heatmap = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) /
                               (2 * CORRECTED_HEAT_SIGMA_PX ** 2)).astype(np.float32)
            s.heatmap_source = "corrected"
        self._changed()

    def set_wrist(self, T_world_hand: np.ndarray) -> None:
        """The wrist pose set by hand (it overrides the solve)."""
        T = np.asarray(T_world_hand, dtype=np.float64)
        assert T.shape == (4, 4), "T_world_hand should be 4×4"
        s = self._edit()
        s.T_world_hand = T
        self._changed()

    def undo(self) -> bool:
        """Go back one change (False when there is none)."""
        if not self._undo:
            return False
        self.state, self.status, self.reject_reason = self._undo.pop()
        self._save()
        return True

    def reset(self) -> None:
        """Back to the model's proposal (itself undoable)."""
        self._edit()
        self.state = self._state_from_proposal()
        self.status, self.reject_reason = "draft", None
        self._save()

    def _changed(self) -> None:
        if self.status in FINAL_STATUSES:
            self.status = "draft"  # an edit reopens a finished record
        self._save()

    # ------------------------------------------------------------------ decisions

    def is_modified(self) -> bool:
        """Whether the grasp differs from the model's proposal."""
        assert self.state is not None and self.capture is not None
        return self.state.fields(self.capture) != self._state_from_proposal().fields(
            self.capture) or self.state.heatmap_source != "model"

    def accept(self) -> CorrectionRecord:
        """Accepted as proposed, or corrected when the operator changed it."""
        self._edit()
        self.status = "corrected" if self.is_modified() else "accepted"
        self.reject_reason = None
        return self._save()

    def reject(self, reason: str) -> CorrectionRecord:
        """Rejected, with a reason."""
        if not reason.strip():
            raise InputError(None, "Reject reason", "a reason", reason)
        self._edit()
        self.status, self.reject_reason = "rejected", reason.strip()
        return self._save()

    def skip(self) -> CorrectionRecord:
        """Skipped (left for someone else)."""
        self._edit()
        self.status, self.reject_reason = "skipped", None
        return self._save()

    def _save(self) -> CorrectionRecord:
        assert self.capture is not None and self.state is not None and self.proposal
        rid = record_id(self.capture.capture_id, self.task or "")
        rec = CorrectionRecord(
            record_id=rid, capture_id=self.capture.capture_id, task=self.task or "",
            tool=self.capture.tool, status=self.status,
            grasp=self.state.fields(self.capture),
            proposed=self._state_from_proposal().fields(self.capture),
            reject_reason=self.reject_reason, model=self.proposal.model,
            checkpoint=self.predictions.checkpoint_version, operator=self.operator,
            seconds_spent=round(self._spent_before + time.monotonic() - self._opened, 2))
        rec.heatmap_source = self.state.heatmap_source
        rec.capture_path = str(self.scene.folder.resolve())
        # the heatmap goes with the record once it is corrected or the record is final, so an
        # export holds the heatmap each record stands for (the model's, when accepted)
        keep = self.state.heatmap_source == "corrected" or self.status in ("accepted",
                                                                            "corrected")
        saved = self.store.save(rec, expected_revision=self.revision,
                                heatmap=self.state.heatmap if keep else None)
        self.revision = saved.revision
        return saved

    # ------------------------------------------------------------------ progress

    def pairs(self) -> list[tuple[int, str]]:
        """Every (scene index, task) to review (:func:`review_pairs`)."""
        return review_pairs(self.scenes)

    def status_of(self, index: int, task: str) -> str:
        """The saved status of a scene × task ('unreviewed' when there is no record)."""
        return self.store.status(record_id(self.scenes[index].capture_id, task)) or "unreviewed"

    def progress(self) -> tuple[int, int]:
        """(reviewed, total) over :meth:`pairs`."""
        pairs = self.pairs()
        done = sum(self.status_of(i, t) in FINAL_STATUSES for i, t in pairs)
        return done, len(pairs)

    def next_unreviewed(self) -> tuple[int, str] | None:
        """Open the next scene × task without a final record, after the current one."""
        pairs = self.pairs()
        here = (self.scene_index, self.task)
        start = pairs.index(here) + 1 if here in pairs else 0
        for i, t in pairs[start:] + pairs[:start]:
            if self.status_of(i, t) not in FINAL_STATUSES:
                self.open_scene(i, t)
                return i, t
        return None

    # ------------------------------------------------------------------ what to draw

    def contact_world(self) -> np.ndarray:
        """The contact point, world frame."""
        assert self.capture is not None and self.state is not None
        return transform_points(self.capture.T_world_camera, self.state.contact_camera[None])[0]

    def fingertip_world(self) -> np.ndarray:
        """Where the posed hand's functional fingertip is, world frame."""
        assert self.state is not None
        tip = self.hand.link_poses(self.state.joints)[f"R_{self.state.finger}_tip"][:3, 3]
        return self.state.T_world_hand[:3, :3] @ tip + self.state.T_world_hand[:3, 3]

    def top_points_world(self) -> np.ndarray:
        """The model's top-N contact pixels as world-frame points (valid depth only)."""
        assert self.capture is not None and self.proposal is not None
        px = np.asarray(self.proposal.top_pixels, dtype=np.int64).reshape(-1, 2)
        if len(px) == 0:
            return np.zeros((0, 3))
        ok = np.isfinite(self.capture.depth_m[px[:, 1], px[:, 0]])
        px = px[ok]
        pts = backproject_pixels(self.capture.depth_m, px[:, 0], px[:, 1],
                                 self.capture.intrinsics)
        return transform_points(self.capture.T_world_camera, pts)

    def pick_contact(self, cloud: SceneCloud, origin: np.ndarray, direction: np.ndarray, *,
                     keep_model_heatmap: bool = False) -> bool:
        """Move the contact to the cloud point a click ray hits (False when it hits none)."""
        assert self.capture is not None
        hit = cloud.pick(origin, direction)
        if hit is None:
            return False
        u, v = hit
        point = backproject_pixels(self.capture.depth_m, np.array([u]), np.array([v]),
                                   self.capture.intrinsics)[0]
        self.move_contact(point, (u, v), keep_model_heatmap=keep_model_heatmap)
        return True

