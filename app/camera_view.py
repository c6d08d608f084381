"""The capture's camera in the 3-D view: its frustum, the heatmap drawn on it, and where the
viewer's camera starts (pure functions of the capture; view.py sends them to viser)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from gaafdex_app.hand_view import wxyz_position
from gaafdex_core.capture import RGBDCapture
from gaafdex_core.render import heat_colormap

HEAT_OVERLAY_WIDTH = 80  # the frustum's heat overlay: the model's map is 16×16 upsampled


def frustum(capture: RGBDCapture) -> dict[str, Any]:
    """The capture camera's frustum: vertical field of view, aspect and pose."""
    intr = capture.intrinsics
    wxyz, pos = wxyz_position(capture.T_world_camera)
    return {"fov": 2 * float(np.arctan2(intr.height / 2, intr.fy)),
            "aspect": intr.width / intr.height, "wxyz": wxyz, "position": pos}


def heat_overlay(heat: np.ndarray, capture: RGBDCapture) -> np.ndarray:
    """The heatmap as a small translucent RGBA image (alpha follows the heat)."""
    h = max(1, round(HEAT_OVERLAY_WIDTH * capture.height / capture.width))
    small = cv2.resize(heat, (HEAT_OVERLAY_WIDTH, h), interpolation=cv2.INTER_AREA)
    alpha = np.round(np.clip(small, 0, 1) * 200).astype(np.uint8)[..., None]
    return np.concatenate([heat_colormap(small), alpha], axis=-1)


def aim(capture: RGBDCapture, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eye, look-at point and up direction of a view of ``target`` from near the capture's
    camera, a little to the side and above (so the hand, the heatmap and the frustum are all
    in view)."""
    T = capture.T_world_camera
    dist = float(np.linalg.norm(target - T[:3, 3]))
    eye = T[:3, 3] + 0.1 * (target - T[:3, 3]) - 0.3 * dist * T[:3, 0] - 0.15 * dist * T[:3, 1]
    return eye, np.asarray(target, np.float64), -T[:3, 1]
