"""Where one tab's 3-D view looks, and how big things are drawn, from each scene's own scale.

Sizes come from the capture, not constants (real captures and the synthetic scenes differ in
scale 3–5×): the median valid depth ``d`` sets the capture camera's frustum (viser's scale
0.008 d; its photo on it only when "Camera photo" is ticked), the markers and the wrist gizmo;
the displayed points are as big as a pixel's footprint at ``d`` times the display's
subsampling. The first view of a scene looks through the capture's own camera, from a little
behind and above it, along its optical axis; "Frame grasp" fits the contact, the hand and the
object into the view from the capture camera's side; a new proposal on the open scene (task,
object or tool) frames the grasp unless the operator has moved the camera since the view last
moved.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import viser

from gaafdex_app.hand_view import wxyz_position
from gaafdex_app.scenes import SceneCloud
from gaafdex_core.capture import RGBDCapture
from gaafdex_core.hand import InspireHand
from gaafdex_core.proposal import Grasp
from gaafdex_core.render import heat_colormap

HEAT_OVERLAY_WIDTH = 80  # the frustum's heat overlay: the model's map is 16×16 upsampled


@dataclass(frozen=True)
class SceneSizes:
    """How big a scene's things are drawn (metres)."""

    depth: float  # the median valid depth
    point: float
    frustum: float
    contact: float
    fingertip: float
    gizmo: float


def scene_sizes(capture: RGBDCapture, displayed: int) -> SceneSizes:
    """Sizes from the median depth and the pixel footprint (``displayed`` points shown of the
    capture's valid ones)."""
    valid = capture.depth_m[np.isfinite(capture.depth_m)]
    d = float(np.median(valid)) if valid.size else 1.0
    stride = max(1.0, float(np.sqrt(valid.size / max(displayed, 1))))
    footprint = d / capture.intrinsics.fx
    gizmo = float(np.clip(0.2 * d, 0.05, 0.12))  # about the hand's half length, at most
    return SceneSizes(d, 1.5 * footprint * stride, 0.008 * d, 0.012 * d, 0.008 * d, gizmo)


def fov_y(capture: RGBDCapture) -> float:
    """The capture camera's vertical field of view (radians)."""
    return 2 * float(np.arctan2(capture.intrinsics.height / 2, capture.intrinsics.fy))


def camera_view(capture: RGBDCapture, depth: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eye, look-at and up of a view through the capture's camera: 0.12 d behind it and
    0.05 d above, looking along its optical axis to depth d (the principal point centred)."""
    T = capture.T_world_camera
    c, y, z = T[:3, 3], T[:3, 1], T[:3, 2]
    eye = c - 0.12 * depth * z - 0.05 * depth * y
    return eye, c + depth * z, -y


def frame_view(capture: RGBDCapture, points: np.ndarray, fov: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eye, look-at and up of a view that fits ``points`` (N×3, world), seen from the
    capture camera's side: left of it and above, as the robot usually stands."""
    T = capture.T_world_camera
    cam, x, y = T[:3, 3], T[:3, 0], T[:3, 1]
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
    back = centre - cam
    dist = float(np.linalg.norm(back))
    toward = -back / max(dist, 1e-9) - 0.3 * x - 0.25 * y  # from the centre to the eye
    toward /= np.linalg.norm(toward)
    eye = centre + toward * radius / np.sin(fov / 2) * 1.25
    return eye, centre, -y


def frustum_args(capture: RGBDCapture) -> dict[str, Any]:
    """The capture camera's frustum: vertical field of view, aspect and pose."""
    intr = capture.intrinsics
    wxyz, pos = wxyz_position(capture.T_world_camera)
    return {"fov": fov_y(capture), "aspect": intr.width / intr.height, "wxyz": wxyz,
            "position": pos}


def heat_overlay(heat: np.ndarray, capture: RGBDCapture) -> np.ndarray:
    """The heatmap as a small translucent RGBA image (alpha follows the heat)."""
    h = max(1, round(HEAT_OVERLAY_WIDTH * capture.height / capture.width))
    small = cv2.resize(heat, (HEAT_OVERLAY_WIDTH, h), interpolation=cv2.INTER_AREA)
    alpha = np.round(np.clip(small, 0, 1) * 200).astype(np.uint8)[..., None]
    return np.concatenate([heat_colormap(small), alpha], axis=-1)


def grasp_points(grasp: Grasp, hand: InspireHand, cloud: SceneCloud,
                 obj: dict[str, Any] | None) -> np.ndarray:
    """What "Frame grasp" fits into the view (world frame): the contact, the wrist and every
    fingertip of the posed hand, and the displayed points of the grasp's object (its box)."""
    T = np.asarray(grasp.T_world_hand, np.float64)
    tips = [T[:3, :3] @ P[:3, 3] + T[:3, 3] for P in hand.tip_poses(grasp.joints).values()]
    pts = [np.asarray(grasp.contact_world, np.float64), T[:3, 3], *tips]
    if obj is not None and obj.get("box"):
        u0, v0, u1, v1 = obj["box"]
        px = cloud.pixels
        inside = (px[:, 0] >= u0) & (px[:, 0] < u1) & (px[:, 1] >= v0) & (px[:, 1] < v1)
        sel = cloud.points[inside]
        if len(sel):
            pts += list(sel[:: max(1, len(sel) // 2000)].astype(np.float64))
    return np.stack(pts)


class ViewFraming:
    """One tab's camera policy and the capture camera's frustum."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self.capture: RGBDCapture | None = None
        self.sizes: SceneSizes | None = None
        self._set: tuple[np.ndarray, float] | None = None  # last eye we set, and when
        self.moved_by_operator = False
        self._photo: bool | None = None  # whether the frustum now shows the photo
        client.camera.on_update(self._on_camera)

    def _on_camera(self, camera: Any) -> None:
        if self._set is None or self.sizes is None:
            return
        eye, when = self._set
        off = float(np.linalg.norm(np.asarray(camera.position) - eye))
        if time.monotonic() - when > 0.5 and off > 0.02 * self.sizes.depth:
            self.moved_by_operator = True

    def _look(self, eye: np.ndarray, look_at: np.ndarray, up: np.ndarray) -> None:
        cam = self.client.camera
        assert self.capture is not None
        cam.fov = fov_y(self.capture)
        cam.up_direction, cam.position, cam.look_at = up, eye, look_at
        self._set = (np.asarray(eye, np.float64), time.monotonic())
        self.moved_by_operator = False

    def new_scene(self, capture: RGBDCapture, displayed: int) -> SceneSizes:
        """A scene opened: its sizes, and the view through its camera."""
        self.capture = capture
        self.sizes = scene_sizes(capture, displayed)
        self.camera_view()
        return self.sizes

    def camera_view(self) -> None:
        """Look through the capture's camera ("Camera view")."""
        assert self.capture is not None and self.sizes is not None
        self._look(*camera_view(self.capture, self.sizes.depth))

    def frame(self, points: np.ndarray) -> None:
        """Fit ``points`` into the view ("Frame grasp")."""
        assert self.capture is not None
        self._look(*frame_view(self.capture, points, fov_y(self.capture)))

    def proposal_arrived(self, points: np.ndarray) -> None:
        """Frame a new proposal, unless the operator has moved the camera."""
        if not self.moved_by_operator:
            self.frame(points)

    def draw_frustum(self, heat: np.ndarray, photo: bool) -> None:
        """The capture camera's frustum (a small one), with its photo and the heat on it
        when ``photo``."""
        cap, sizes = self.capture, self.sizes
        assert cap is not None and sizes is not None
        scene = self.client.scene
        args = frustum_args(cap)
        scene.add_camera_frustum("/capture/camera", **args, scale=sizes.frustum,
                                 image=cap.color if photo else None, format="jpeg",
                                 jpeg_quality=85, thickness=sizes.frustum * 0.02)
        self._photo = photo
        self.draw_heat(heat, photo)

    def update(self, heat: np.ndarray, photo: bool) -> None:
        """A new heatmap or photo setting: the photo re-sent only when it was toggled."""
        if photo != self._photo:
            self.draw_frustum(heat, photo)
        else:
            self.draw_heat(heat, photo)

    def draw_heat(self, heat: np.ndarray, photo: bool) -> None:
        """The heat overlay just in front of the frustum's photo (only with the photo)."""
        cap, sizes = self.capture, self.sizes
        assert cap is not None and sizes is not None
        handle = self.client.scene.add_camera_frustum(
            "/capture/heat", **frustum_args(cap), scale=sizes.frustum * 0.985,
            image=heat_overlay(heat, cap), format="png", thickness=sizes.frustum * 0.01)
        handle.visible = photo
