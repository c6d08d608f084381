"""One tab's control panel: its widgets, their labels, and setting them from the session
(without firing their callbacks)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import viser

from gaafdex_app.session import ReviewSession
from gaafdex_core.hand import ACTUATED_JOINTS, FINGERS, InspireHand, default_gestures
from gaafdex_core.records import FINAL_STATUSES
from gaafdex_core.render import ColorMode

#: The colour modes as the panel names them.
COLOR_LABELS: dict[ColorMode, str] = {"rgb": "RGB", "heat_over_rgb": "Heatmap over RGB",
                                      "heat": "Heatmap only"}


class Panel:
    """The widgets of one tab. ``syncing`` is true while the panel is being set from the
    session, so that callbacks can tell the operator's changes from the panel's own."""

    def __init__(self, gui: viser.GuiApi, hand: InspireHand, *, title: str) -> None:
        self.syncing = False
        self.gestures = default_gestures()
        self.title = gui.add_markdown(title)
        self.message = gui.add_markdown("")
        self.scene = gui.add_dropdown("Scene", ["…"])
        self.task = gui.add_dropdown("Task", ["hold"])
        self.gesture_labels = [f"{g.id} · {g.name}" for g in self.gestures.values()]
        self.gesture = gui.add_dropdown("Gesture", self.gesture_labels)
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
        self.accept = gui.add_button("Accept", color="green")
        self.reason = gui.add_text("Reject reason", initial_value="")
        self.reject = gui.add_button("Reject", color="red")
        self.skip = gui.add_button("Skip")
        self.undo = gui.add_button("Undo")
        self.reset = gui.add_button("Reset to prediction")
        self.next = gui.add_button("Next unreviewed")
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
    def gesture_id(self) -> int:
        """The gesture chosen in the dropdown."""
        return list(self.gestures)[self.gesture_labels.index(self.gesture.value)]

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
                       self.gesture, self.finger, *self.sliders.values()):
            widget.disabled = not ready
        done, total = s.progress(statuses)
        status = s.status if ready else "no proposal"
        self.progress.content = (f"Reviewed **{done} / {total}** · this record: {status}"
                                 f" (revision {s.revision})")
