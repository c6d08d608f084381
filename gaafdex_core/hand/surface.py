"""The hand's surface: its URDF's primitive visuals as posed triangle meshes, and points
spread over them (what the grasp's occlusion check and the synthetic data's contact test use)."""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache

import numpy as np

from gaafdex_core.hand.model import InspireHand, load_hand
from gaafdex_core.meshes import MeshPart, primitive_mesh, surface_samples


def hand_parts(hand: InspireHand, joints: Mapping[str, float],
               T_frame_hand: np.ndarray | None = None) -> list[MeshPart]:
    """The hand's primitive visuals as meshes posed at ``joints`` (mesh visuals are skipped)."""
    poses = hand.link_poses(joints)
    T0 = np.eye(4) if T_frame_hand is None else T_frame_hand
    parts = []
    for vis in hand.visuals():
        if vis.kind == "mesh":
            continue
        v, f = primitive_mesh(vis.kind, vis.size)
        T = T0 @ poses[vis.link] @ vis.origin
        parts.append(MeshPart(vis.link, v, f, vis.rgba[:3]).transformed(T))
    return parts


def hand_surface_points(hand: InspireHand, joints: Mapping[str, float], count: int
                        ) -> np.ndarray:
    """About ``count`` points spread over the hand's surface by area, hand frame
    (deterministic; cached per URDF and pose)."""
    key = tuple(sorted((k, round(float(v), 6)) for k, v in joints.items()))
    return _surface_points_cached(str(hand.urdf_path), key, count)


@lru_cache(maxsize=64)
def _surface_points_cached(urdf: str, joints_key: tuple[tuple[str, float], ...], count: int
                           ) -> np.ndarray:
    points = surface_samples(hand_parts(load_hand(urdf), dict(joints_key)), count)
    points.flags.writeable = False
    return points
