"""The review session: one operator's state over a folder of captures (one browser tab), with
every change saved at once as a correction record.

A session opens a scene and a task, gets the model's proposal (from the bounded cache of
:mod:`gaafdex_app.predictions`, shared by every tab) for the chosen object (``auto``: the
candidate the model scores best for the task; ``whole``: the whole image; or a candidate's
id) and tool (unknown: the model's gesture), and applies the operator's corrections
through the library's own functions: the grasp at a pixel
(:func:`~gaafdex_core.grasp.grasp_at_pixel`, for a new contact, gesture, finger or joint
values) and the corrected heatmap. Accept / reject / skip finish a record;
undo and reset go back. The app draws what this module holds.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Literal, cast

import numpy as np

from gaafdex_app.predictions import AUTO, WHOLE, PredictionCache, default_tool
from gaafdex_app.queue import ReviewQueue
from gaafdex_app.scenes import CaptureCache, SceneCloud, SceneEntry
from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import backproject_pixels, transform_points
from gaafdex_core.grasp import corrected_heatmap, grasp_at_pixel
from gaafdex_core.hand import FINGERS, InspireHand, get_gesture, load_hand
from gaafdex_core.io import read_heatmap
from gaafdex_core.objects import SceneObjects
from gaafdex_core.proposal import MAP_SOURCES, Grasp, GraspProposal
from gaafdex_core.records import CorrectionRecord, ReviewStore, record_id
from gaafdex_core.taxonomy import check_task, check_tool, gesture_for

UNDO_STEPS = 100  # undo history per open record (steps share arrays: each is small)
HeatmapSource = Literal["model", "corrected"]


@dataclass(frozen=True)
class Draft:
    """What the operator sees and edits for one scene × task (one undo step)."""

    grasp: Grasp
    heatmap: np.ndarray
    heatmap_source: HeatmapSource
    status: str = "draft"
    reject_reason: str | None = None
    choice: str = AUTO  # the object choice the proposal was made for
    tool: str | None = None  # the tool it was made for (None: unknown)
    object: dict | None = None  # the object the grasp is on: {"id", "box"}; None: the image


class ReviewSession(ReviewQueue):
    """One operator's review (one browser tab in the app)."""

    def __init__(self, scenes: list[SceneEntry], store: ReviewStore,
                 predictions: PredictionCache, *, captures: CaptureCache | None = None,
                 operator: str = "operator", hand: InspireHand | None = None,
                 capture_tools: bool = True, default_choice: str = AUTO) -> None:
        self.scenes = scenes
        self.store = store
        self.predictions = predictions
        self.captures = captures if captures is not None else CaptureCache()
        self.operator = operator
        self.hand = hand or load_hand()
        self.capture_tools = capture_tools  # a capture's own tool starts as the tool
        self.default_choice = default_choice  # the object choice a new record starts with
        self.scene_index = -1
        self.capture: RGBDCapture | None = None
        self.task: str | None = None
        self.proposal: GraspProposal | None = None
        self.model_heatmap: np.ndarray | None = None
        self.state: Draft | None = None
        self.revision = 0
        self.notices: list[str] = []  # what the operator should be told (the view shows them)
        self.execution: dict | None = None  # the open record's outcome on the hand
        self.use_tools = True  # the known tools fitted (--tools); False: the model's map
        self._undo: deque[Draft] = deque(maxlen=UNDO_STEPS)
        self._pairs: list[tuple[int, str]] | None = None
        self._opened = time.monotonic()
        self._spent_before = 0.0

    # ------------------------------------------------------------------ navigation

    @property
    def scene(self) -> SceneEntry:
        """The open scene's entry."""
        return self.scenes[self.scene_index]

    @property
    def status(self) -> str:
        """The open record's status ("draft" until accepted, rejected or skipped)."""
        return self.state.status if self.state is not None else "draft"

    def open_scene(self, index: int, task: str | None = None) -> None:
        """Load a scene (an unreadable one raises :class:`InputError` and nothing changes)."""
        entry = self.scenes[index]
        capture = self.captures.get(entry)
        self.scene_index, self.capture = index, capture
        self.open_task(task or entry.task_choices()[0])

    def open_task(self, task: str) -> None:
        """Show the model's proposal for ``task``, or the saved record when there is one
        (with the object and tool it was made for)."""
        assert self.capture is not None, "open a scene first"
        check_task(task)
        self.task, self.proposal, self.model_heatmap, self.state = task, None, None, None
        self.execution = None
        self._undo.clear()
        rid = record_id(self.capture.capture_id, task)
        try:
            saved = self.store.load(rid)
        except InputError as err:  # never lost: moved aside, and this record starts afresh
            where = self.store.set_aside(rid, str(err))
            self.notices.append(f"{rid} could not be read ({err}); it was set aside as {where}")
            saved = None
        choice = self.default_choice
        tool = default_tool(self.capture, task) if self.capture_tools else None
        if saved is not None:
            obj = saved.object
            choice = WHOLE if obj is None or obj.get("id") is None else str(obj["id"])
            known = saved.tool is not None and gesture_for(task, saved.tool) is not None
            tool = saved.tool if known else None
        self._fetch(choice, tool)
        self.state, self.revision, self._spent_before = self._proposed(choice, tool), 0, 0.0
        if saved is not None:
            assert self.model_heatmap is not None
            heat, source = self.model_heatmap, cast(HeatmapSource, "model")
            if saved.heatmap_path and saved.heatmap_source == "corrected":
                heat, source = read_heatmap(self.store.root / saved.heatmap_path), "corrected"
            self.state = Draft(saved.grasp, heat, source, saved.status, saved.reject_reason,
                               choice, tool, saved.object)
            self.revision, self._spent_before = saved.revision, saved.seconds_spent
            self.execution = saved.execution
        self._opened = time.monotonic()

    def _fetch(self, choice: str, tool: str | None) -> None:
        """The model's proposal for an object choice and a tool."""
        assert self.capture is not None and self.task is not None
        self.proposal, self.model_heatmap = self.predictions.get(
            self.capture, self.task, choice, tool, use_tools=self.use_tools)
        source = self.proposal.source or ""
        if source.startswith("model (the batch's") and source not in self.notices:
            self.notices.append(source)

    def _proposed(self, choice: str | None = None, tool: str | None = None) -> Draft:
        assert self.proposal is not None and self.model_heatmap is not None
        if choice is None and self.state is not None:
            choice, tool = self.state.choice, self.state.tool
        obj = self.proposal.object
        return Draft(self.proposal.grasp, self.model_heatmap, "model",
                     choice=choice or AUTO, tool=tool,
                     object=None if obj is None else {"id": obj.get("id"), "box": obj["box"]})

    # ------------------------------------------------------------------ object and tool

    def objects(self) -> SceneObjects:
        """The open capture's object candidates."""
        assert self.capture is not None, "open a scene first"
        return self.predictions.objects(self.capture)

    @property
    def choice(self) -> str:
        """The object choice of the open record."""
        return self.state.choice if self.state is not None else AUTO

    @property
    def tool(self) -> str | None:
        """The tool of the open record (None: unknown)."""
        return self.state.tool if self.state is not None else None

    def choose(self, choice: str | None = None, tool: str | None = None, *,
               keep_tool: bool = True) -> None:
        """Another object (``auto``, ``whole`` or a candidate id) and/or tool (None:
        unknown, when ``keep_tool`` is false): the model proposes again for them, and that
        proposal becomes the record's draft (undoable)."""
        assert self.state is not None, "open a scene first"
        choice = self.state.choice if choice is None else choice
        if choice not in (AUTO, WHOLE):  # an unknown id: an error naming the candidates
            self.objects().get(int(choice) if choice.isdigit() else -1, source=None)
        if keep_tool:
            tool = self.state.tool
        elif tool is not None:
            check_tool(tool)
            if gesture_for(self.task or "", tool) is None:
                raise InputError(None, "tool", f"a tool that goes with {self.task}", tool)
        self._fetch(choice, tool)
        self._apply(self._proposed(choice, tool))

    def set_map_source(self, source: str) -> None:
        """``registered`` (the known tools fitted: a trusted fit's part is the map) or
        ``model`` (the heads' map and choice): the proposal again, as the draft (undoable)."""
        if source not in MAP_SOURCES:
            raise InputError(None, "map source", " or ".join(MAP_SOURCES), source)
        self.use_tools = source == "registered"
        if self.state is not None:
            self._fetch(self.state.choice, self.state.tool)
            self._apply(self._proposed())

    # ------------------------------------------------------------------ edits

    def _regrasp(self, grasp: Grasp, *, gesture_id: int | None = None,
                 finger: str | None = None, joints: dict[str, float] | None = None) -> Grasp:
        """The same contact with another hand: orientation kept, the tip on the contact."""
        assert self.capture is not None
        return grasp_at_pixel(
            self.capture, grasp.contact_pixel, point_camera=grasp.contact_camera,
            gesture_id=grasp.gesture_id if gesture_id is None else gesture_id,
            finger=finger or grasp.functional_finger,
            joints=grasp.joints if joints is None else joints, hand=self.hand,
            R_world_hand=np.asarray(grasp.T_world_hand)[:3, :3])

    def _apply(self, state: Draft) -> CorrectionRecord:
        """Make ``state`` current (undoable) and save it; an edit reopens a finished
        record."""
        assert self.state is not None, "open a scene first"
        self._undo.append(self.state)
        self.state = state
        return self._save()

    def _edit(self, grasp: Grasp, **changes: object) -> None:
        assert self.state is not None, "open a scene first"
        self._apply(replace(self.state, grasp=grasp, status="draft", reject_reason=None,
                            **changes))  # type: ignore[arg-type]

    def set_gesture(self, gesture_id: int) -> None:
        """Another gesture: its joint values and default finger; the tip stays on the contact."""
        assert self.state is not None, "open a scene first"
        g = get_gesture(gesture_id)
        self._edit(self._regrasp(self.state.grasp, gesture_id=g.id,
                                 finger=g.functional_finger, joints=dict(g.joints)))

    def set_finger(self, finger: str) -> None:
        """Another functional finger (its tip goes on the contact)."""
        assert self.state is not None, "open a scene first"
        if finger not in FINGERS:
            raise InputError(None, "functional_finger", f"one of {', '.join(FINGERS)}", finger)
        self._edit(self._regrasp(self.state.grasp, finger=finger))

    def set_joint(self, name: str, value: float) -> None:
        """One joint value (radians, within its limits)."""
        assert self.state is not None, "open a scene first"
        q = self.hand.check_actuated(dict(self.state.grasp.joints, **{name: value}))
        self._edit(self._regrasp(self.state.grasp, joints=q))

    def move_contact(self, pixel: tuple[int, int], *, keep_model_heatmap: bool = False
                     ) -> None:
        """Put the contact on the cloud at ``pixel``; the hand re-oriented to the surface
        there and re-solved; a corrected heatmap centred on it replaces the model's unless
        kept."""
        assert self.capture is not None and self.state is not None, "open a scene first"
        g = self.state.grasp
        grasp = grasp_at_pixel(self.capture, pixel, gesture_id=g.gesture_id,
                               finger=g.functional_finger, joints=g.joints, hand=self.hand)
        obj = self.state.object
        if obj is not None and not (obj["box"][0] <= pixel[0] < obj["box"][2]
                                    and obj["box"][1] <= pixel[1] < obj["box"][3]):
            # the contact left the object: the grasp is on the candidate there, or the image
            hit = self.objects().at_pixel(*pixel)
            obj = None if hit is None else {"id": hit.id, "box": list(hit.box)}
        if keep_model_heatmap:
            self._edit(grasp, object=obj)
        else:
            self._edit(grasp, heatmap=corrected_heatmap(self.capture.depth_m.shape, pixel),
                       heatmap_source="corrected", object=obj)

    def set_wrist(self, T_world_hand: np.ndarray) -> None:
        """The wrist pose set by hand (it overrides the solve)."""
        assert self.state is not None, "open a scene first"
        T = np.asarray(T_world_hand, dtype=np.float64)
        assert T.shape == (4, 4), "T_world_hand should be 4×4"
        self._edit(replace(self.state.grasp, T_world_hand=T))

    def undo(self) -> bool:
        """Go back one change (False when there is none)."""
        if not self._undo:
            return False
        self.state = self._undo.pop()
        self._fetch(self.state.choice, self.state.tool)  # the proposal it was made for
        self._save()
        return True

    def reset(self) -> None:
        """Back to the model's proposal (itself undoable)."""
        self._apply(self._proposed())

    # ------------------------------------------------------------------ decisions

    def is_modified(self) -> bool:
        """Whether the grasp differs from the model's proposal."""
        assert self.state is not None and self.proposal is not None
        return self.state.grasp != self.proposal.grasp or self.state.heatmap_source != "model"

    def accept(self) -> CorrectionRecord:
        """Accepted as proposed, or corrected when the operator changed it."""
        assert self.state is not None, "open a scene first"
        status = "corrected" if self.is_modified() else "accepted"
        return self._apply(replace(self.state, status=status, reject_reason=None))

    def reject(self, reason: str) -> CorrectionRecord:
        """Rejected, with a reason."""
        assert self.state is not None, "open a scene first"
        if not reason.strip():
            raise InputError(None, "reject_reason", "a reason", reason)
        return self._apply(replace(self.state, status="rejected",
                                   reject_reason=reason.strip()))

    def skip(self) -> CorrectionRecord:
        """Skipped (left for someone else)."""
        assert self.state is not None, "open a scene first"
        return self._apply(replace(self.state, status="skipped", reject_reason=None))

    def record_execution(self, outcome: dict) -> CorrectionRecord:
        """Save the outcome of executing the grasp on the hand (GraspOutcome's JSON, with
        the operator's success mark) in the open record."""
        assert self.state is not None, "open a scene first"
        self.execution = outcome
        return self._save()

    def _save(self) -> CorrectionRecord:
        assert self.capture is not None and self.state is not None and self.proposal
        s = self.state
        rec = CorrectionRecord(
            record_id=record_id(self.capture.capture_id, self.task or ""),
            capture_id=self.capture.capture_id, task=self.task or "", tool=s.tool,
            object=s.object, execution=self.execution,
            status=s.status, grasp=s.grasp, proposed=self.proposal.grasp,
            heatmap_source=s.heatmap_source, capture_path=str(self.scene.folder.resolve()),
            capture_origin=self.capture.origin,
            reject_reason=s.reject_reason, model=self.proposal.model,
            checkpoint=self.proposal.checkpoint or self.predictions.checkpoint_version,
            proposal_source=self.proposal.source, confidence=self.proposal.confidence,
            operator=self.operator,
            seconds_spent=round(self._spent_before + time.monotonic() - self._opened, 2))
        # the heatmap goes with the record once it is corrected or the record is final, so an
        # export holds the heatmap each record stands for (the model's, when accepted)
        keep = s.heatmap_source == "corrected" or s.status in ("accepted", "corrected")
        saved = self.store.save(rec, expected_revision=self.revision,
                                heatmap=s.heatmap if keep else None)
        self.revision = saved.revision
        return saved

    # ------------------------------------------------------------------ what to draw

    def contact_world(self) -> np.ndarray:
        """The contact point, world frame."""
        assert self.state is not None
        return np.asarray(self.state.grasp.contact_world)

    def fingertip_world(self) -> np.ndarray:
        """Where the posed hand's functional fingertip is, world frame."""
        assert self.state is not None
        return self.state.grasp.fingertip_world(self.hand)

    def top_points_world(self) -> np.ndarray:
        """The model's top-N contact pixels as world-frame points (valid depth only)."""
        assert self.capture is not None and self.proposal is not None
        px = np.asarray(self.proposal.top_pixels, dtype=np.int64).reshape(-1, 2)
        px = px[np.isfinite(self.capture.depth_m[px[:, 1], px[:, 0]])]
        pts = backproject_pixels(self.capture.depth_m, px[:, 0], px[:, 1],
                                 self.capture.intrinsics)
        return transform_points(self.capture.T_world_camera, pts)

    def select_object(self, cloud: SceneCloud, origin: np.ndarray, direction: np.ndarray
                      ) -> bool:
        """Choose the object candidate under the cloud point a click ray hits (False when
        it hits no candidate)."""
        pixel = cloud.pick(origin, direction)
        obj = None if pixel is None else self.objects().at_pixel(*pixel)
        if obj is None:
            return False
        if str(obj.id) != self.choice:
            self.choose(str(obj.id))
        return True

    def pick_contact(self, cloud: SceneCloud, origin: np.ndarray, direction: np.ndarray, *,
                     keep_model_heatmap: bool = False) -> bool:
        """Move the contact to the cloud point a click ray hits (False when it hits none)."""
        hit = cloud.pick(origin, direction)
        if hit is None:
            return False
        self.move_contact(hit, keep_model_heatmap=keep_model_heatmap)
        return True
