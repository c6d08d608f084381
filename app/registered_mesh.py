"""A known tool's fitted mesh in a tab's scene (issue 34, ``gaafdex-review --tools``): drawn
at its registered pose over the points, so that the operator sees whether the fit is right."""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.geometry import transform_points
from gaafdex_core.known_tools import KnownTool
from gaafdex_core.proposal import GraspProposal

COLOR = (40, 150, 255)
OPACITY = 0.6
#: the mesh is drawn this share of its distance nearer the capture's camera (1 cm at 1 m):
#: exactly on the surface, the points over it would hide it
PULL = 0.01


class RegisteredMesh:
    """The scene node of the proposal's registered tool (one at most)."""

    def __init__(self, client: viser.ClientHandle, tools: list[KnownTool]) -> None:
        self.client = client
        self.tools = {k.name: k for k in tools}
        self.handle: Any = None
        self._drawn: tuple | None = None  # what the handle shows (redrawn only on a change)

    def draw(self, capture: RGBDCapture | None, proposal: GraspProposal | None,
             visible: bool) -> None:
        """Draw the proposal's registered tool (world frame), or nothing: no fit, hidden. The
        mesh is sent again only when the fit or the capture changes (not on every edit)."""
        reg = (proposal.object or {}).get("registration") if proposal is not None else None
        known = self.tools.get(reg["tool"]) if reg else None
        key = None
        if visible and capture is not None and reg is not None and known is not None:
            key = (capture.capture_id, reg["tool"], str(reg["T_camera_tool"]))
        if key == self._drawn:
            return
        if self.handle is not None:
            self.handle.remove()
            self.handle = None
        self._drawn = key
        if key is None or capture is None or reg is None or known is None:
            return
        T = capture.T_world_camera @ np.asarray(reg["T_camera_tool"], dtype=np.float64)
        eye = capture.T_world_camera[:3, 3]
        world = eye + (transform_points(T, known.vertices) - eye) * (1.0 - PULL)
        self.handle = self.client.scene.add_mesh_simple(
            "/registered", world.astype(np.float32),
            known.triangles.astype(np.uint32), color=COLOR, opacity=OPACITY,
            cast_shadow=False, receive_shadow=False)
