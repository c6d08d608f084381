"""One browser tab of the review app: its own panel and scene over a ReviewSession.

Every value drawn here comes from :mod:`gaafdex_core.review`; this module only maps panel
events to session calls and session state to viser nodes. Callbacks of one tab run one at a
time (a lock), so a tab never sees its own half-applied change.
"""

from __future__ import annotations

import functools
import threading
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from gaafdex_app.hand_view import HandView, pose_matrix, wxyz_position
from gaafdex_core.errors import InputError
from gaafdex_core.hand.gestures import default_gestures
from gaafdex_core.hand.model import ACTUATED_JOINTS, FINGERS
from gaafdex_core.records import FINAL_STATUSES, ConflictError
from gaafdex_core.render import COLOR_MODES, heat_colormap
from gaafdex_core.review import ReviewSession, SceneCloud

if TYPE_CHECKING:
    from gaafdex_app.server import ReviewApp

POINT_SIZE_M = 0.0025
FRUSTUM_SCALE_M = 0.08
HEAT_OVERLAY_WIDTH = 80  # the frustum's heat overlay: the model's map is 16×16 upsampled


def _guarded(method: Callable) -> Callable:
    """Run a panel callback under the tab's lock; show errors in the page, never crash."""

    @functools.wraps(method)
    def wrapper(self: ClientView, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            if self._syncing:  # the panel is being set from the session, not by the operator
                return None
            try:
                return method(self, *args, **kwargs)
            except ConflictError as err:
                self.notify("Saved by someone else", f"{err}. Reloaded their version.",
                            color="red")
                self._reload_after_conflict()
            except InputError as err:
                self.notify("Cannot do that", str(err), color="red")
            except Exception as err:  # keep serving; the operator sees what broke
                traceback.print_exc()
                self.notify("Internal error", f"{type(err).__name__}: {err}", color="red")
        return None

    return wrapper


class ClientView:
    """The panel and scene of one connected browser."""

    def __init__(self, app: ReviewApp, client: viser.ClientHandle) -> None:
        self.app = app
        self.client = client
        self.session = ReviewSession(app.scenes, app.store, app.predictions,
                                     operator=f"{app.operator}#{client.client_id}",
                                     hand=app.hand)
        self.cloud: SceneCloud | None = None
        self.cloud_handle: Any = None
        self._lock = threading.RLock()
        self._syncing = False
        self._colour_key: tuple | None = None
        self._gestures = default_gestures()
        self._build_panel()
        self._build_scene_nodes()
        with self._lock:
            self._open_first()

    # ------------------------------------------------------------------ panel

    def _build_panel(self) -> None:
        gui = self.client.gui
        version = self.app.predictions.checkpoint_version
        self.title = gui.add_markdown(
            f"**GAAF-Dex review** · model: {self.app.predictions.model_name}"
            + (f" · `{version.rsplit(' ', 1)[-1]}`" if version else ""))
        self.message = gui.add_markdown(self.app.startup_message or "")
        self.scene_dd = gui.add_dropdown("Scene", self._scene_labels())
        self.task_dd = gui.add_dropdown("Task", ["hold"])
        self.gesture_labels = [f"{g.id} · {g.name}" for g in self._gestures.values()]
        self.gesture_dd = gui.add_dropdown("Gesture", self.gesture_labels)
        self.finger_dd = gui.add_dropdown("Functional finger", list(FINGERS))
        with gui.add_folder("Joints"):
            self.sliders = {}
            for name in ACTUATED_JOINTS:
                lo, hi = self.app.hand.limits(name)
                self.sliders[name] = gui.add_slider(name, min=float(lo), max=float(hi),
                                                    step=0.01, initial_value=float(lo))
        with gui.add_folder("View"):
            self.color_dd = gui.add_dropdown("Colour", list(COLOR_MODES),
                                             initial_value="Heatmap over RGB")
            self.opacity = gui.add_slider("Heatmap opacity", min=0.0, max=1.0, step=0.05,
                                          initial_value=0.8)
            self.keep_heat = gui.add_checkbox("Keep model heatmap", initial_value=False)
        self.accept_btn = gui.add_button("Accept", color="green")
        self.reason = gui.add_text("Reject reason", initial_value="")
        self.reject_btn = gui.add_button("Reject", color="red")
        self.skip_btn = gui.add_button("Skip")
        self.undo_btn = gui.add_button("Undo")
        self.reset_btn = gui.add_button("Reset to prediction")
        self.next_btn = gui.add_button("Next unreviewed")
        self.export_btn = gui.add_button("Export")
        self.progress = gui.add_markdown("")

        self.scene_dd.on_update(lambda _: self.on_scene())
        self.task_dd.on_update(lambda _: self.on_task())
        self.gesture_dd.on_update(lambda _: self.on_gesture())
        self.finger_dd.on_update(lambda _: self.on_finger())
        for name, slider in self.sliders.items():
            slider.on_update(functools.partial(lambda n, _: self.on_joint(n), name))
        self.color_dd.on_update(lambda _: self.on_colours())
        self.opacity.on_update(lambda _: self.on_colours())
        self.accept_btn.on_click(lambda _: self.on_accept())
        self.reject_btn.on_click(lambda _: self.on_reject())
        self.skip_btn.on_click(lambda _: self.on_skip())
        self.undo_btn.on_click(lambda _: self.on_undo())
        self.reset_btn.on_click(lambda _: self.on_reset())
        self.next_btn.on_click(lambda _: self.on_next())
        self.export_btn.on_click(lambda _: self.on_export())
        # keyboard shortcuts (viser's command palette hotkeys)
        for label, key, fn in (("Accept", "A", self.on_accept), ("Reject", "R", self.on_reject),
                               ("Next unreviewed", "N", self.on_next)):
            cmd = gui.add_command(label, hotkey=key, modifier="shift",
                                  description=f"Shift+{key}")
            cmd.on_trigger(functools.partial(lambda f, _: f(), fn))

    def _scene_labels(self) -> list[str]:
        labels = []
        self._label_to_index: dict[str, int] = {}
        tasks_of: dict[int, list[str]] = {}
        for i, t in self.session.pairs():
            tasks_of.setdefault(i, []).append(t)
        for i, entry in enumerate(self.session.scenes):
            if entry.error:
                label = f"{entry.capture_id} · unreadable"
            else:
                tasks = tasks_of.get(i, [])
                done = sum(self.session.status_of(i, t) in FINAL_STATUSES for t in tasks)
                label = f"{entry.capture_id} · {done}/{len(tasks)} reviewed"
            labels.append(label)
            self._label_to_index[label] = i
        return labels

    def notify(self, title: str, body: str, *, color: str | None = None) -> None:
        """A notification in this tab (and the message line for errors)."""
        self.client.add_notification(title, body, auto_close_seconds=8.0, color=color)
        if color == "red":
            self.message.content = f"**{title}:** {body}"

    # ------------------------------------------------------------------ scene nodes

    def _build_scene_nodes(self) -> None:
        scene = self.client.scene
        self.wrist = scene.add_transform_controls("/wrist", scale=0.08, depth_test=False)
        self.hand_view = HandView(self.client, self.app.hand, root="/wrist/hand")
        self.contact = scene.add_icosphere("/grasp/contact", radius=0.005,
                                           color=(230, 30, 30))
        self.fingertip = scene.add_icosphere("/grasp/fingertip", radius=0.0035,
                                             color=(30, 200, 60))
        self.top_points = scene.add_point_cloud("/grasp/top_pixels", np.zeros((1, 3)),
                                                (250, 220, 0), point_size=0.003)
        self.wrist.on_update(self._on_wrist_event)
        scene.on_click()(self._on_click_event)

    # ------------------------------------------------------------------ opening

    def _open_first(self) -> None:
        """Resume where the operators left off: the first scene × task not yet finished."""
        found = None
        try:
            found = self.session.next_unreviewed()
        except InputError as err:
            self.notify("Cannot open", str(err), color="red")
        if found is None:
            first = next((i for i, e in enumerate(self.session.scenes) if not e.error), None)
            if first is None:
                self.message.content = "**No readable scene** in the scene folder."
                return
            self._open(first)
        else:
            self._after_open_scene()

    def _open(self, index: int, task: str | None = None) -> None:
        try:
            self.session.open_scene(index, task)
        except InputError as err:
            if self.session.capture is not None and self.session.scene_index == index:
                self._after_open_scene()  # the capture is shown; the model failed
            self.notify("Cannot open the scene", str(err), color="red")
            return
        self._after_open_scene()

    def _after_open_scene(self) -> None:
        cap = self.session.capture
        assert cap is not None
        self.cloud = SceneCloud(cap, self.app.max_points)
        scene = self.client.scene
        heat = self._heat()
        self._colour_key = ("RGB",) if self.color_dd.value == "RGB" else None
        self.cloud_handle = scene.add_point_cloud(
            "/capture/cloud", self.cloud.points,
            self.cloud.colors(heat, self.color_dd.value, self.opacity.value),
            point_size=POINT_SIZE_M, point_shape="square")
        scene.add_camera_frustum("/capture/camera", **self._frustum(), scale=FRUSTUM_SCALE_M,
                                 image=cap.color, format="jpeg", jpeg_quality=85,
                                 thickness=0.001)
        self._draw_heat_overlay(heat)
        self.message.content = self.app.startup_message or ""
        self._sync_panel(task_options=True)
        self._draw_grasp()
        self._aim_camera()

    def _heat(self) -> np.ndarray:
        s, cap = self.session.state, self.session.capture
        assert cap is not None
        return s.heatmap if s is not None else np.zeros((cap.height, cap.width), np.float32)

    def _draw_heat_overlay(self, heat: np.ndarray) -> None:
        """The heatmap as a translucent image just in front of the frustum's photo."""
        import cv2

        cap = self.session.capture
        assert cap is not None
        h = max(1, round(HEAT_OVERLAY_WIDTH * cap.height / cap.width))
        small = cv2.resize(heat, (HEAT_OVERLAY_WIDTH, h), interpolation=cv2.INTER_AREA)
        alpha = np.round(np.clip(small, 0, 1) * 200).astype(np.uint8)[..., None]
        rgba = np.concatenate([heat_colormap(small), alpha], axis=-1)
        self.client.scene.add_camera_frustum(
            "/capture/heat", **self._frustum(), scale=FRUSTUM_SCALE_M * 0.985, image=rgba,
            format="png", thickness=0.0005)

    def _frustum(self) -> dict[str, Any]:
        """The capture camera's frustum: vertical field of view, aspect and pose."""
        cap = self.session.capture
        assert cap is not None
        intr = cap.intrinsics
        wxyz, pos = wxyz_position(cap.T_world_camera)
        return {"fov": 2 * float(np.arctan2(intr.height / 2, intr.fy)),
                "aspect": intr.width / intr.height, "wxyz": wxyz, "position": pos}

    def _aim_camera(self) -> None:
        """Look at the contact from near the capture's camera, a little to the side and
        above (so the hand, the heatmap and the frustum are all in view)."""
        cap = self.session.capture
        assert cap is not None
        T = cap.T_world_camera
        target = (self.session.contact_world() if self.session.state is not None
                  else self.cloud.points.mean(axis=0) if self.cloud is not None else T[:3, 3])
        dist = float(np.linalg.norm(target - T[:3, 3]))
        eye = T[:3, 3] + 0.1 * (target - T[:3, 3]) - 0.3 * dist * T[:3, 0] \
            - 0.15 * dist * T[:3, 1]
        self.client.camera.position = tuple(float(x) for x in eye)
        self.client.camera.look_at = tuple(float(x) for x in target)
        self.client.camera.up_direction = tuple(float(x) for x in -T[:3, 1])

    # ------------------------------------------------------------------ drawing the grasp

    def _sync_panel(self, *, task_options: bool = False) -> None:
        """Set the panel from the session (without firing the panel's own callbacks)."""
        s = self.session
        self._syncing = True
        try:
            labels = self._scene_labels()
            current = next(lbl for lbl, i in self._label_to_index.items()
                           if i == s.scene_index)
            if tuple(labels) != tuple(self.scene_dd.options):  # a status changed
                self.scene_dd.options = labels
            self.scene_dd.value = current
            if task_options:
                self.task_dd.options = s.task_choices()
            if s.task:
                self.task_dd.value = s.task
            if s.state is not None:
                self.gesture_dd.value = self.gesture_labels[
                    list(self._gestures).index(s.state.gesture_id)]
                self.finger_dd.value = s.state.finger
                for name, slider in self.sliders.items():
                    slider.value = round(float(s.state.joints[name]), 4)
        finally:
            self._syncing = False
        ready = s.state is not None
        for widget in (self.accept_btn, self.reject_btn, self.skip_btn, self.undo_btn,
                       self.reset_btn, self.gesture_dd, self.finger_dd, *self.sliders.values()):
            widget.disabled = not ready
        done, total = s.progress()
        status = s.status if ready else "no proposal"
        self.progress.content = (f"Reviewed **{done} / {total}** · this record: {status}"
                                 f" (revision {s.revision})")

    def _draw_grasp(self) -> None:
        s = self.session
        self.wrist.visible = s.state is not None
        self.contact.visible = self.fingertip.visible = s.state is not None
        if s.state is None:
            return
        self.hand_view.set_joints(s.state.joints)
        wxyz, pos = wxyz_position(s.state.T_world_hand)
        self.wrist.wxyz, self.wrist.position = wxyz, pos
        self.contact.position = tuple(float(x) for x in s.contact_world())
        self.fingertip.position = tuple(float(x) for x in s.fingertip_world())
        top = s.top_points_world()
        if len(top) == 0:
            top = np.zeros((1, 3))
        self.top_points.points = top.astype(np.float32)

    def _recolour(self) -> None:
        """Send only the cloud's colours (and the small heat overlay): points stay. In RGB
        mode the colours do not depend on the heatmap and are not re-sent."""
        assert self.cloud is not None and self.cloud_handle is not None
        heat = self._heat()
        mode = self.color_dd.value
        key = ("RGB",) if mode == "RGB" else (mode, self.opacity.value, id(heat))
        if key != self._colour_key:
            self.cloud_handle.colors = self.cloud.colors(heat, mode, self.opacity.value)
            self._colour_key = key
        self._draw_heat_overlay(heat)

    def _after_edit(self, *, heat_changed: bool = False) -> None:
        self._sync_panel()
        self._draw_grasp()
        if heat_changed:
            self._recolour()

    def _reload_after_conflict(self) -> None:
        s = self.session
        if s.capture is not None and s.task:
            s.open_task(s.task)
            self._after_edit(heat_changed=True)

    # ------------------------------------------------------------------ callbacks

    @_guarded
    def on_scene(self) -> None:
        index = self._label_to_index.get(self.scene_dd.value)
        if index is None or index == self.session.scene_index:
            return
        entry = self.session.scenes[index]
        if entry.error:
            self.notify("Unreadable capture", entry.error, color="red")
            self._sync_panel()
            return
        self._open(index)

    @_guarded
    def on_task(self) -> None:
        task = self.task_dd.value
        if task == self.session.task or self.session.capture is None:
            return
        self.session.open_task(task)
        self._after_edit(heat_changed=True)

    @_guarded
    def on_gesture(self) -> None:
        gid = list(self._gestures)[self.gesture_labels.index(self.gesture_dd.value)]
        if self.session.state is not None and gid != self.session.state.gesture_id:
            self.session.set_gesture(gid)
            self._after_edit()

    @_guarded
    def on_finger(self) -> None:
        if self.session.state is not None and self.finger_dd.value != self.session.state.finger:
            self.session.set_finger(self.finger_dd.value)
            self._after_edit()

    @_guarded
    def on_joint(self, name: str) -> None:
        s = self.session.state
        value = float(self.sliders[name].value)
        if s is not None and abs(value - s.joints[name]) > 1e-6:
            self.session.set_joint(name, value)
            self._after_edit()

    @_guarded
    def on_colours(self) -> None:
        if self.cloud is not None:
            self._recolour()

    def _on_wrist_event(self, event: Any) -> None:
        if getattr(event, "phase", "end") == "end":
            self.on_wrist_moved()

    @_guarded
    def on_wrist_moved(self) -> None:
        if self.session.state is None:
            return
        T = pose_matrix(self.wrist.wxyz, self.wrist.position)
        self.session.set_wrist(T)
        self._after_edit()

    def _on_click_event(self, event: Any) -> None:
        self.on_click_ray(np.asarray(event.ray_origin), np.asarray(event.ray_direction))

    @_guarded
    def on_click_ray(self, origin: np.ndarray, direction: np.ndarray) -> None:
        if self.cloud is None or self.session.state is None:
            return
        if self.session.pick_contact(self.cloud, origin, direction,
                                     keep_model_heatmap=bool(self.keep_heat.value)):
            self._after_edit(heat_changed=not self.keep_heat.value)
        else:
            self.notify("No point there", "The click ray passes no cloud point.")

    @_guarded
    def on_accept(self) -> None:
        if self.session.state is None:
            return
        rec = self.session.accept()
        self.notify("Saved", f"{rec.record_id}: {rec.status}")
        self._after_edit()

    @_guarded
    def on_reject(self) -> None:
        if self.session.state is None:
            return
        rec = self.session.reject(self.reason.value)
        self._syncing = True
        self.reason.value = ""
        self._syncing = False
        self.notify("Saved", f"{rec.record_id}: rejected ({rec.reject_reason})")
        self._after_edit()

    @_guarded
    def on_skip(self) -> None:
        if self.session.state is not None:
            self.session.skip()
            self._after_edit()

    @_guarded
    def on_undo(self) -> None:
        if not self.session.undo():
            self.notify("Nothing to undo", "No change since this record was opened.")
        self._after_edit(heat_changed=True)

    @_guarded
    def on_reset(self) -> None:
        if self.session.state is not None:
            self.session.reset()
            self._after_edit(heat_changed=True)

    @_guarded
    def on_next(self) -> None:
        before = self.session.scene_index
        found = self.session.next_unreviewed()
        if found is None:
            self.notify("All reviewed", "Every scene × task has a final record.")
            return
        if found[0] == before and self.cloud is not None:  # same cloud, another task
            self._sync_panel(task_options=True)
            self._draw_grasp()
            self._recolour()
        else:
            self._after_open_scene()

    @_guarded
    def on_export(self) -> None:
        paths = self.app.export()
        data = paths["parquet"].read_bytes()
        self.client.send_file_download("corrections.parquet", data, save_immediately=True)
        self.notify("Exported", f"{paths['count']} records → {paths['root']}")
