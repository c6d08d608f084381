"""One browser tab of the review app: its panel and scene over a ReviewSession.

Every value drawn here comes from the session (and so from ``gaafdex_core``); this module
maps panel events to session calls and session state to viser nodes. Callbacks of one tab run
one at a time (a lock), so a tab never sees its own half-applied change.
"""

from __future__ import annotations

import functools
import threading
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from gaafdex_app.execute_panel import ExecutePanel
from gaafdex_app.framing import ViewFraming, grasp_points
from gaafdex_app.hand_view import HandView, pose_matrix, wxyz_position
from gaafdex_app.panel import Panel
from gaafdex_app.registered_mesh import RegisteredMesh
from gaafdex_app.scenes import SceneCloud
from gaafdex_app.session import ReviewSession
from gaafdex_core.errors import InputError
from gaafdex_core.records import ConflictError

if TYPE_CHECKING:
    from gaafdex_app.server import ReviewApp


def _guarded(method: Callable[..., None]) -> Callable[..., None]:
    """Run a panel callback under the tab's lock; show errors in the page, never crash."""

    @functools.wraps(method)
    def wrapper(self: ClientView, *args: Any, **kwargs: Any) -> None:
        with self._lock:
            if self.panel.syncing:  # the panel is being set from the session
                return
            try:
                method(self, *args, **kwargs)
            except ConflictError as err:
                self.notify("Saved by someone else", f"{err}. Reloaded their version.",
                            color="red")
                self._reload_after_conflict()
            except InputError as err:
                self.notify("Cannot do that", str(err), color="red")
            except Exception as err:  # keep serving; the operator sees what broke
                traceback.print_exc()
                self.notify("Internal error", f"{type(err).__name__}: {err}", color="red")

    return wrapper


class ClientView:
    """The panel and scene of one connected browser."""

    def __init__(self, app: ReviewApp, client: viser.ClientHandle) -> None:
        self.app = app
        self.client = client
        self.session = ReviewSession(app.scenes, app.store, app.predictions,
                                     captures=app.captures,
                                     operator=f"{app.operator}#{client.client_id}",
                                     hand=app.hand)
        self.cloud: SceneCloud | None = None
        self.cloud_handle: Any = None
        self._lock = threading.RLock()
        self._colour_key: tuple | None = None
        app.predictions.wait_loaded()  # the title names the model; records are checked
        version = app.predictions.checkpoint_version
        #: the model's known tools (--tools): their fitted meshes are drawn
        self.registered = RegisteredMesh(client, list(getattr(app.predictions.model,
                                                              "known_tools", None) or ()))
        self.panel = Panel(client.gui, app.hand, title=(
            f"**GAAF-Dex review** · model: {app.predictions.model_name}"
            + (f" · `{version.rsplit(' ', 1)[-1]}`" if version else "")),
            known_tools=bool(self.registered.tools))
        self._connect_panel()
        self._build_scene_nodes()
        self.execute = ExecutePanel(self, app.execute_config, app.hand_url,
                                    app.hand_timeout_s)
        with self._lock:
            self._open_first()

    def _connect_panel(self) -> None:
        p = self.panel
        updates = [(p.scene, self.on_scene), (p.task, self.on_task), (p.object, self.on_target),
                   (p.tool, self.on_target), (p.map_source, self.on_target),
                   (p.registered_mesh, self._draw_registered), (p.gesture, self.on_gesture),
                   (p.finger, self.on_finger), (p.color, self.on_colours),
                   (p.photo, self.on_colours), (p.opacity, self.on_colours),
                   (p.queue_order, self.on_queue), (p.below, self.on_queue)]
        for widget, fn in updates:
            if widget is not None:  # the known tools' widgets exist only with --tools
                widget.on_update(lambda _, f=fn: f())
        for name, slider in p.sliders.items():
            slider.on_update(functools.partial(lambda n, _: self.on_joint(n), name))
        clicks = [(p.camera_view, self.on_camera_view), (p.frame_grasp, self.on_frame_grasp),
                  (p.accept, self.on_accept), (p.reject, self.on_reject), (p.skip, self.on_skip),
                  (p.undo, self.on_undo), (p.reset, self.on_reset), (p.next, self.on_next),
                  (p.export, self.on_export)]
        for button, fn in clicks:
            button.on_click(lambda _, f=fn: f())
        p.shortcut("Accept", "A", self.on_accept)
        p.shortcut("Reject", "R", self.on_reject)
        p.shortcut("Next unreviewed", "N", self.on_next)

    def _error_of(self, index: int) -> str | None:
        return self.app.captures.error(self.session.scenes[index])

    def notify(self, title: str, body: str, *, color: str | None = None) -> None:
        """A notification in this tab (and the message line for errors)."""
        self.client.add_notification(title, body, auto_close_seconds=8.0,
                                     color=color)  # type: ignore[arg-type]
        if color == "red":
            self.panel.message.content = f"**{title}:** {body}"

    def _build_scene_nodes(self) -> None:
        scene = self.client.scene
        self.wrist = scene.add_transform_controls("/wrist", scale=0.08, depth_test=False)
        self.hand_view = HandView(self.client, self.app.hand, root="/wrist/hand")
        self.contact = scene.add_icosphere("/grasp/contact", radius=0.005, color=(230, 30, 30))
        self.fingertip = scene.add_icosphere("/grasp/fingertip", radius=0.0035,
                                             color=(30, 200, 60))
        self.top_points = scene.add_point_cloud("/grasp/top_pixels", np.zeros((1, 3)),
                                                (250, 220, 0), point_size=0.003)
        self.wrist.on_update(self._on_wrist_event)
        scene.on_click()(self._on_click_event)
        self.framing = ViewFraming(self.client)

    # ------------------------------------------------------------------ opening

    def _open_first(self) -> None:
        """Resume where the operators left off: the first scene × task not yet finished."""
        found = None
        try:
            found = self.session.next_unreviewed()
        except InputError as err:
            self.notify("Cannot open", str(err), color="red")
        if found is not None:
            self._after_open_scene()
            return
        first = next((i for i in range(len(self.session.scenes)) if not self._error_of(i)),
                     None)
        if first is None:
            self.panel.message.content = "**No readable scene** in the scene folder."
            self.panel.sync(self.session, self._error_of, task_options=True)
            return
        self._open(first)

    def _open(self, index: int, task: str | None = None) -> None:
        try:
            self.session.open_scene(index, task)
        except InputError as err:
            if self.session.capture is not None and self.session.scene_index == index:
                self._after_open_scene()  # the capture is shown; the model failed
            else:
                self.panel.sync(self.session, self._error_of, task_options=True)
            self.notify("Cannot open the scene", str(err), color="red")
            return
        self._after_open_scene()

    def _after_open_scene(self) -> None:
        cap = self.session.capture
        assert cap is not None
        self.cloud = SceneCloud(cap, self.app.max_points)
        sizes = self.framing.new_scene(cap, len(self.cloud.points))
        heat = self._heat()
        mode = self.panel.color_mode
        self._colour_key = ("rgb",) if mode == "rgb" else None
        self.cloud_handle = self.client.scene.add_point_cloud(
            "/capture/cloud", self.cloud.points,
            self.cloud.colors(heat, mode, self.panel.opacity.value),
            point_size=sizes.point, point_shape="square")
        self.framing.draw_frustum(heat, self.panel.photo.value)
        self.contact.radius, self.fingertip.radius = sizes.contact, sizes.fingertip
        self.top_points.point_size, self.wrist.scale = 2 * sizes.point, sizes.gizmo
        self.panel.message.content = self.app.startup_message or ""
        self.panel.sync(self.session, self._error_of, task_options=True)
        self._draw_grasp()
        self._show_notices()

    def _frame_grasp(self, *, new_proposal: bool = False) -> None:
        """Fit the contact, the hand and the object into the view ("Frame grasp"); for a
        new proposal, unless the operator has moved the camera."""
        s = self.session
        if s.state is None or s.capture is None or self.cloud is None:
            return
        pts = grasp_points(s.state.grasp, self.app.hand, self.cloud, s.state.object)
        (self.framing.proposal_arrived if new_proposal else self.framing.frame)(pts)

    def _show_notices(self) -> None:
        """What the session asks the operator to know (a record set aside, …)."""
        while self.session.notices:
            note = self.session.notices.pop(0)
            self.client.add_notification("Record set aside", note, auto_close_seconds=20.0,
                                         color="orange")
            self.panel.message.content += f"\n\n⚠ {note}"

    def _heat(self) -> np.ndarray:
        s, cap = self.session.state, self.session.capture
        assert cap is not None
        return s.heatmap if s is not None else np.zeros((cap.height, cap.width), np.float32)

    # ------------------------------------------------------------------ drawing the grasp

    def _draw_grasp(self) -> None:
        s = self.session
        self.wrist.visible = s.state is not None
        self.contact.visible = self.fingertip.visible = s.state is not None
        if s.state is None:
            return
        g = s.state.grasp
        self.hand_view.set_joints(g.joints)
        self.wrist.wxyz, self.wrist.position = wxyz_position(g.T_world_hand)
        self.contact.position = s.contact_world()
        self.fingertip.position = s.fingertip_world()
        top = s.top_points_world()
        self.top_points.points = (top if len(top) else np.zeros((1, 3))).astype(np.float32)
        self._draw_registered()

    def _draw_registered(self) -> None:
        on, s = self.panel.registered_mesh, self.session
        self.registered.draw(s.capture, s.proposal if s.state else None, bool(on and on.value))

    def _recolour(self) -> None:
        """Send only the cloud's colours (and the small heat overlay): points stay. In RGB
        mode the colours do not depend on the heatmap and are not re-sent."""
        assert self.cloud is not None and self.cloud_handle is not None
        heat = self._heat()
        mode, opacity = self.panel.color_mode, self.panel.opacity.value
        key = ("rgb",) if mode == "rgb" else (mode, opacity, id(heat))
        if key != self._colour_key:
            self.cloud_handle.colors = self.cloud.colors(heat, mode, opacity)
            self._colour_key = key
        self.framing.update(heat, self.panel.photo.value)

    def _after_edit(self, *, heat_changed: bool = False, task_options: bool = False) -> None:
        self._show_notices()
        self.panel.sync(self.session, self._error_of, task_options=task_options)
        self._draw_grasp()
        if heat_changed:
            self._recolour()

    def refresh(self) -> None:
        """Redraw the panel and the grasp from the session (after a change made elsewhere)."""
        self._after_edit()

    def _reload_after_conflict(self) -> None:
        s = self.session
        if s.capture is not None and s.task:
            s.open_task(s.task)
            self._after_edit(heat_changed=True)

    # ------------------------------------------------------------------ callbacks

    @_guarded
    def on_scene(self) -> None:
        index = self.panel.scene_index()
        if index is None or index == self.session.scene_index:
            return
        error = self._error_of(index)
        if error:
            self.notify("Unreadable capture", error, color="red")
            self.panel.sync(self.session, self._error_of)
            return
        self._open(index)

    @_guarded
    def on_task(self) -> None:
        task = self.panel.task.value
        if task == self.session.task or self.session.capture is None:
            return
        self.session.open_task(task)
        self._after_edit(heat_changed=True)
        self._frame_grasp(new_proposal=True)

    @_guarded
    def on_target(self) -> None:
        """Another object, tool or map source (with --tools): the model proposes again."""
        p, s = self.panel, self.session
        choice, tool = p.object_choice, p.tool_choice
        fitted = p.map_source is None or p.map_source.value == "registered"
        if s.state is not None and (choice, tool, fitted) != (s.choice, s.tool, s.use_tools):
            if fitted != s.use_tools:
                s.set_map_source("registered" if fitted else "model")
            s.choose(choice, tool, keep_tool=False)
            self._after_edit(heat_changed=True)
            self._frame_grasp(new_proposal=True)

    @_guarded
    def on_camera_view(self) -> None:
        if self.session.capture is not None:
            self.framing.camera_view()

    @_guarded
    def on_frame_grasp(self) -> None:
        self._frame_grasp()

    @_guarded
    def on_gesture(self) -> None:
        s = self.session.state
        if s is not None and self.panel.gesture_id != s.grasp.gesture_id:
            self.session.set_gesture(self.panel.gesture_id)
            self._after_edit()

    @_guarded
    def on_finger(self) -> None:
        s = self.session.state
        if s is not None and self.panel.finger.value != s.grasp.functional_finger:
            self.session.set_finger(self.panel.finger.value)
            self._after_edit()

    @_guarded
    def on_joint(self, name: str) -> None:
        s = self.session.state
        value = float(self.panel.sliders[name].value)
        if s is not None and abs(value - s.grasp.joints[name]) > 1e-6:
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
        self.session.set_wrist(pose_matrix(self.wrist.wxyz, self.wrist.position))
        self._after_edit()

    def _on_click_event(self, event: Any) -> None:
        self.on_click_ray(np.asarray(event.ray_origin), np.asarray(event.ray_direction))

    @_guarded
    def on_click_ray(self, origin: np.ndarray, direction: np.ndarray) -> None:
        if self.cloud is None or self.session.state is None:
            return
        if self.panel.click_selects.value:  # the click chooses the object under it
            if self.session.select_object(self.cloud, origin, direction):
                self._after_edit(heat_changed=True)
            else:
                self.notify("No object there", "The click hits no object candidate.")
            return
        keep = bool(self.panel.keep_heat.value)
        if self.session.pick_contact(self.cloud, origin, direction, keep_model_heatmap=keep):
            self._after_edit(heat_changed=not keep)
        else:
            self.notify("No point there", "The click ray passes no cloud point.")

    @_guarded
    def on_accept(self) -> None:
        if self.session.state is not None:
            rec = self.session.accept()
            self.notify("Saved", f"{rec.record_id}: {rec.status}")
            self._after_edit()

    @_guarded
    def on_reject(self) -> None:
        if self.session.state is None:
            return
        rec = self.session.reject(self.panel.reason.value)
        self.panel.syncing = True
        self.panel.reason.value = ""
        self.panel.syncing = False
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
        elif found[0] == before and self.cloud is not None:  # same cloud, another task
            self._after_edit(heat_changed=True, task_options=True)
        else:
            self._after_open_scene()

    @_guarded
    def on_queue(self) -> None:
        if not self.panel.syncing:
            self.session.set_order(self.panel.order, float(self.panel.below.value))
            self.panel.sync(self.session, self._error_of)

    @_guarded
    def on_export(self) -> None:
        paths = self.app.export()
        data = paths["parquet"].read_bytes()
        self.client.send_file_download("corrections.parquet", data, save_immediately=True)
        self.notify("Exported", f"{paths['count']} records → {paths['root']}")
        if paths["skipped"]:  # never silently: how many, which, and where the reasons are
            self.notify("Export: records left out", paths["left_out"], color="red")
