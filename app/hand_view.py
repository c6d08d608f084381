"""The Inspire hand in a viser scene: a URDF posed by named joint values under a parent node."""

from __future__ import annotations

import threading
from collections.abc import Mapping

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from gaafdex_core.hand import InspireHand

#: one tab's hand built at a time (2 of 120 tabs connecting at once failed with a SystemError
#: inside trimesh/scipy when they were built in parallel)
_BUILD_LOCK = threading.Lock()


def wxyz_position(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A 4×4 pose as viser's (wxyz quaternion, position)."""
    import viser.transforms as vtf

    T = np.asarray(T, dtype=np.float64)
    return vtf.SO3.from_matrix(T[:3, :3]).wxyz.copy(), T[:3, 3].copy()


def pose_matrix(wxyz: tuple[float, ...], position: tuple[float, ...]) -> np.ndarray:
    """Viser's (wxyz, position) as a 4×4 pose."""
    import viser.transforms as vtf

    T = np.eye(4)
    T[:3, :3] = vtf.SO3(np.asarray(wxyz, dtype=np.float64)).as_matrix()
    T[:3, 3] = position
    return T


class HandView:
    """A posable hand under the scene node ``root`` (composes viser's ViserUrdf).

    ``hand`` is any URDF with the Inspire joint names, for example the real hand with its
    meshes; the caller places ``root`` (here: the wrist's transform controls).
    """

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, hand: InspireHand,
                 *, root: str) -> None:
        self.hand = hand
        with _BUILD_LOCK:  # trimesh/scipy's mesh export is not safe across connect threads
            urdf = yourdfpy.URDF.load(str(hand.urdf_path), load_meshes=True,
                                      build_scene_graph=True)
            self.urdf = ViserUrdf(target, urdf, root_node_name=root)
        self._names = tuple(self.urdf.get_actuated_joint_names())

    def set_joints(self, joints: Mapping[str, float]) -> None:
        """Pose the fingers (6 named actuated values, radians; mimic joints follow)."""
        q = self.hand.check_actuated(joints)
        self.urdf.update_cfg(np.array([q[name] for name in self._names]))
