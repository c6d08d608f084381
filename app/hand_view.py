"""The Inspire hand in a viser scene: a URDF posed by named joint values at a wrist pose."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from gaafdex_core.hand import InspireHand, load_hand


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix as a unit quaternion, wxyz (viser's order)."""
    import viser.transforms as vtf

    return tuple(float(x) for x in vtf.SO3.from_matrix(R).wxyz)


class HandView:
    """A posable hand under ``root`` in ``server``'s scene (composes viser's ViserUrdf).

    Any URDF with the Inspire joint names works, for example the real hand with its meshes.
    """

    def __init__(self, server: viser.ViserServer, urdf_path: str | Path | None = None, *,
                 root: str = "/hand") -> None:
        self.hand: InspireHand = load_hand(Path(urdf_path)) if urdf_path else load_hand()
        urdf = yourdfpy.URDF.load(str(self.hand.urdf_path), load_meshes=True,
                                  build_scene_graph=True)
        self.frame = server.scene.add_frame(root, show_axes=False)
        self.urdf = ViserUrdf(server, urdf, root_node_name=root)
        self._names = tuple(self.urdf.get_actuated_joint_names())

    def set_pose(self, joints: Mapping[str, float], T_world_hand: np.ndarray) -> None:
        """Pose the fingers (6 named actuated values, radians) and place the hand's root."""
        q = self.hand.check_actuated(joints)
        self.urdf.update_cfg(np.array([q[name] for name in self._names]))
        T = np.asarray(T_world_hand, dtype=np.float64)
        self.frame.wxyz = _wxyz(T[:3, :3])
        self.frame.position = tuple(float(x) for x in T[:3, 3])
