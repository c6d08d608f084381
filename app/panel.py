"""One tab's control panel: its widgets, their labels, and setting them from the session
(without firing their callbacks)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import viser

from gaafdex_app.predictions import AUTO, WHOLE
from gaafdex_app.session import ReviewSession
from gaafdex_core.hand import ACTUATED_JOINTS, FINGERS, InspireHand, default_gestures
from gaafdex_core.objects import ObjectCandidate
from gaafdex_core.proposal import MAP_SOURCES, GraspProposal
from gaafdex_core.records import FINAL_STATUSES
from gaafdex_core.render import ColorMode
from gaafdex_core.taxonomy import tools_for_task

#: The colour modes as the panel names them.
COLOR_LABELS: dict[ColorMode, str] = {"rgb": "RGB", "heat_over_rgb": "Heatmap over RGB",
                                      "heat": "Heatmap only"}


#: The object choices that are not a candidate, as the panel names them.
OBJECT_LABELS = {AUTO: "auto (best for the task)", WHOLE: "whole image"}
UNKNOWN_TOOL = "unknown"


def object_label(obj: ObjectCandidate) -> str:
    """A candidate's label in the Object dropdown: its id, box size and place."""
    u0, v0, u1, v1 = obj.box
    return f"{obj.id} · {u1 - u0}×{v1 - v0} px at ({u0}, {v0})"


def fit_text(proposal: GraspProposal | None) -> str:
    """The panel's line on the proposal's map: the registered tool and its fit, or the
    model's."""
    reg = (proposal.object or {}).get("registration") if proposal is not None else None
    if not reg:
        return "Map: **the model's** (no trusted fit of a known tool)"
    cover = reg.get("coverage")  # proposals before 2026-12-25 lack it
    return (f"Map: **registered {reg['tool']}** — fitness {reg['fitness']:.2f}, RMSE "
            f"{1000 * reg['rmse_m']:.1f} mm, free space {reg['free_space_violation']:.2f}"
            + ("" if cover is None else f", coverage {cover:.2f}"))


#: the queue orders (:data:`~gaafdex_app.queue.QUEUE_ORDERS`) as the panel names them
ORDER_LABELS = {"folder": "folder order", "doubtful": "most doubtful first",
                "sure": "least doubtful first"}


def gesture_text(proposal: GraspProposal | None, gesture_id: int | None) -> str:
    """The panel's line on where the gesture came from (the proposal's ``gesture_source``),
    or that the operator changed it."""
    if proposal is None:
        return ""
    said = proposal.gesture_source
    if said is None:
        came = "not recorded (a proposal written before it was)"
    elif said == "heads":
        scores = proposal.gesture_scores
        p = f" ({scores[proposal.grasp.gesture_id]:.2f})" if scores else ""
        came = f"**the model's gesture heads**{p}"
    elif said.startswith("tool classifier:"):
        came = f"**the tool classifier's {said.split(':', 1)[1].strip()}**, by FAH's table"
    elif said.startswith("tool:"):
        came = f"**the tool, {said.split(':', 1)[1].strip()}**, by FAH's table"
    else:
        came = "**the request** (its gesture id)"
    if gesture_id is not None and gesture_id != proposal.grasp.gesture_id:
        return f"Gesture **changed by you**; the proposal's came from {came}"
    return f"Gesture from {came}"


def confidence_text(proposal: GraspProposal | None) -> str:
    """The panel's line on the proposal's confidence and its weakest part."""
    conf = proposal.confidence if proposal is not None else None
    if not conf:
        return "Confidence: not computed (a proposal written before it existed)"
    if conf.get("probability") is None:
        return "Confidence: no calibration for this checkpoint (the parts are in the proposal)"
    weakest = f" · weakest: **{conf['why']}**" if conf.get("why") else ""
    return f"Confidence **{conf['probability']:.2f}**{weakest}"


class Panel:
    """The widgets of one tab. ``syncing`` is true while the panel is being set from the
    session, so that callbacks can tell the operator's changes from the panel's own."""

    def __init__(self, gui: viser.GuiApi, hand: InspireHand, *, title: str,
                 known_tools: bool = False) -> None:
        self.syncing = False
        self.gestures = default_gestures()
        self.title = gui.add_markdown(title)
        self.message = gui.add_markdown("")
        self.confidence = gui.add_markdown("")
        self.scene = gui.add_dropdown("Scene", ["…"])
        self.task = gui.add_dropdown("Task", ["hold"])
        self.object = gui.add_dropdown("Object", [OBJECT_LABELS[AUTO], OBJECT_LABELS[WHOLE]])
        self.click_selects = gui.add_checkbox("Click selects object", initial_value=False)
        self.tool = gui.add_dropdown("Tool", [UNKNOWN_TOOL])
        #: with known tools (--tools): the map from a trusted fit, or the model's; the fit
        self.map_source = (gui.add_dropdown("Map source", list(MAP_SOURCES)[::-1])
                           if known_tools else None)
        self.fit = gui.add_markdown("") if known_tools else None
        self.gesture_labels = [f"{g.id} · {g.name}" for g in self.gestures.values()]
        self.gesture = gui.add_dropdown("Gesture", self.gesture_labels)
        self.gesture_from = gui.add_markdown("")
        self.finger = gui.add_dropdown("Functional finger", list(FINGERS))
        with gui.add_folder("Joints"):
            self.sliders = {}
            for name in ACTUATED_JOINTS:
                lo, hi = hand.limits(name)
                self.sliders[name] = gui.add_slider(name, min=float(lo), max=float(hi),
                                                    step=0.01, initial_value=float(lo))
        with gui.add_folder("View"):
            self.color = gui.add_dropdown("Colour", list(COLOR_LABELS.values()),
                                          initial_value=COLOR_LABELS["heat_over_rgb"])
            self.opacity = gui.add_slider("Heatmap opacity", min=0.0, max=1.0, step=0.05,
                                          initial_value=0.8)
            self.keep_heat = gui.add_checkbox("Keep model heatmap", initial_value=False)
            self.photo = gui.add_checkbox("Camera photo", initial_value=False,
                                          hint="the capture's photo on its camera frustum")
            self.registered_mesh = (gui.add_checkbox("Registered mesh", initial_value=True,
                                                     hint="the known tool's fitted mesh")
                                    if known_tools else None)
            self.camera_view = gui.add_button("Camera view")
            self.frame_grasp = gui.add_button("Frame grasp")
        self.accept = gui.add_button("Accept", color="green")
        self.reason = gui.add_text("Reject reason", initial_value="")
        self.reject = gui.add_button("Reject", color="red")
        self.skip = gui.add_button("Skip")
        self.undo = gui.add_button("Undo")
        self.reset = gui.add_button("Reset to prediction")
        self.next = gui.add_button("Next unreviewed")
        self.queue_order = gui.add_dropdown("Queue order", list(ORDER_LABELS.values()),
                                            hint="the order Next unreviewed follows")
        self.below = gui.add_slider("Only below", min=0.0, max=1.0, step=0.05,
                                    initial_value=1.0,
                                    hint="Next visits only proposals less sure than this")
        self.export = gui.add_button("Export")
        self.progress = gui.add_markdown("")
        self._label_to_index: dict[str, int] = {}
        self._gui = gui

    def shortcut(self, label: str, key: Literal["A", "N", "R"], fn: Callable[[], Any]) -> None:
        """A Shift+key command (viser's command palette hotkeys)."""
        cmd = self._gui.add_command(label, hotkey=key, modifier="shift",
                                    description=f"Shift+{key}")
        cmd.on_trigger(lambda _: fn())

    @property
    def color_mode(self) -> ColorMode:
        """The chosen colour mode."""
        return next(m for m, label in COLOR_LABELS.items() if label == self.color.value)

    @property
    def order(self) -> str:
        """The queue order chosen (a key of :data:`ORDER_LABELS`)."""
        return next(k for k, label in ORDER_LABELS.items() if label == self.queue_order.value)

    @property
    def gesture_id(self) -> int:
        """The gesture chosen in the dropdown."""
        return list(self.gestures)[self.gesture_labels.index(self.gesture.value)]

    @property
    def object_choice(self) -> str:
        """The object chosen in the dropdown: auto, whole or a candidate id."""
        value = self.object.value
        for choice, label in OBJECT_LABELS.items():
            if value == label:
                return choice
        return value.split(" ·", 1)[0]

    @property
    def tool_choice(self) -> str | None:
        """The tool chosen in the dropdown (None: unknown)."""
        return None if self.tool.value == UNKNOWN_TOOL else self.tool.value

    def scene_index(self) -> int | None:
        """The scene chosen in the dropdown."""
        return self._label_to_index.get(self.scene.value)

    @staticmethod
    def scene_label(session: ReviewSession, index: int, error: str | None,
                    statuses: dict[str, str]) -> str:
        """A scene's label: its id and its progress, or that it is unreadable."""
        entry = session.scenes[index]
        if error:
            return f"{entry.capture_id} · unreadable"
        tasks = entry.review_tasks()
        done = sum(session.status_of(index, t, statuses) in FINAL_STATUSES for t in tasks)
        return f"{entry.capture_id} · {done}/{len(tasks)} reviewed"

    def _set_labels(self, labels: list[str]) -> None:
        self._label_to_index = {label: i for i, label in enumerate(labels)}
        if tuple(labels) != tuple(self.scene.options):
            self.scene.options = labels

    def sync(self, session: ReviewSession, errors: Callable[[int], str | None], *,
             task_options: bool = False) -> None:
        """Set every widget from the session. ``task_options`` (a scene was opened) also
        relabels every scene (other tabs' saves); otherwise only the open one's label is
        redone (a review folder may hold thousands)."""
        s = session
        statuses = s.store.statuses()
        self.syncing = True
        try:
            labels = list(self.scene.options)
            if task_options or len(labels) != len(s.scenes):
                labels = [self.scene_label(s, i, errors(i), statuses)
                          for i in range(len(s.scenes))]
            elif s.scene_index >= 0:
                labels[s.scene_index] = self.scene_label(s, s.scene_index,
                                                         errors(s.scene_index), statuses)
            self._set_labels(labels)
            if s.scene_index >= 0:
                self.scene.value = labels[s.scene_index]  # type: ignore[misc]
                if task_options:
                    self.task.options = s.scene.task_choices()
            if s.task:
                self.task.value = s.task  # type: ignore[misc]
            if s.capture is not None:
                labels = [OBJECT_LABELS[AUTO], OBJECT_LABELS[WHOLE],
                          *(object_label(o) for o in s.objects().objects)]
                if tuple(labels) != tuple(self.object.options):
                    self.object.options = labels
                chosen = OBJECT_LABELS.get(s.choice) or next(
                    (x for x in labels[2:] if x.split(" ·", 1)[0] == s.choice), labels[0])
                self.object.value = chosen  # type: ignore[misc]
                tools = [UNKNOWN_TOOL, *tools_for_task(s.task or "hold")]
                if tuple(tools) != tuple(self.tool.options):
                    self.tool.options = tools
                self.tool.value = s.tool or UNKNOWN_TOOL  # type: ignore[misc]
            if self.map_source is not None and self.fit is not None:
                source = "registered" if s.use_tools else "model"
                self.map_source.value = source  # type: ignore[misc]
                self.fit.content = fit_text(s.proposal)
            self.confidence.content = confidence_text(s.proposal) if s.proposal else ""
            self.gesture_from.content = gesture_text(
                s.proposal, s.state.grasp.gesture_id if s.state is not None else None)
            if s.state is not None:
                g = s.state.grasp
                label = self.gesture_labels[list(self.gestures).index(g.gesture_id)]
                self.gesture.value = label  # type: ignore[misc]
                self.finger.value = g.functional_finger  # type: ignore[misc]
                for name, slider in self.sliders.items():
                    slider.value = round(float(g.joints[name]), 4)  # type: ignore[misc]
        finally:
            self.syncing = False
        ready = s.state is not None
        for widget in (self.accept, self.reject, self.skip, self.undo, self.reset,
                       self.gesture, self.finger, self.object, self.tool,
                       *self.sliders.values()):
            widget.disabled = not ready
        done, total = s.progress(statuses)
        status = s.status if ready else "no proposal"
        queue = "" if s.order == "folder" and s.below >= 1.0 else (
            f" · queue: {ORDER_LABELS[s.order]}, {s.scored()} of {total} scored")
        self.progress.content = (f"Reviewed **{done} / {total}** · this record: {status}"
                                 f" (revision {s.revision}){queue}")
