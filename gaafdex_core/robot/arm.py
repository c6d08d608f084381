"""The arm's target for a grasp: the flange pose ``T_base_flange`` that puts the hand at the
grasp's wrist pose, an approach pose backed off along the pressing direction, and both as
UR pose vectors ``[x, y, z, rx, ry, rz]`` (metres; axis–angle, radians) for ``ur_rtde``.

Frames: the grasp's wrist pose is ``T_world_hand`` in the capture's world frame. The robot's
base is that world when the capture's ``T_world_camera`` is the hand–eye calibration (the
default); otherwise ``T_base_camera`` (``--base-camera``) relates them:
``T_base_world = T_base_camera · T_world_camera⁻¹``.

The default mount :data:`DEFAULT_T_FLANGE_HAND` is an Inspire hand on a flat flange adapter
plate: the hand's wrist axis (its −y, along which the fingers point) on the flange's +z,
the palm (the hand's −x) facing the flange's −x, the hand's root
:data:`ADAPTER_THICKNESS_M` out from the flange face. Measure your own adapter and pass it as
a 4×4 (``flange_to_hand`` in the execute config).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from gaafdex_core.capture.rgbd import check_pose
from gaafdex_core.errors import InputError
from gaafdex_core.hand.model import InspireHand

ADAPTER_THICKNESS_M = 0.015
DEFAULT_T_FLANGE_HAND = np.array([[1.0, 0.0, 0.0, 0.0],
                                  [0.0, 0.0, 1.0, 0.0],
                                  [0.0, -1.0, 0.0, ADAPTER_THICKNESS_M],
                                  [0.0, 0.0, 0.0, 1.0]])
DEFAULT_APPROACH_M = 0.08


def ur_pose(T: np.ndarray) -> list[float]:
    """A 4×4 pose as a UR pose vector ``[x, y, z, rx, ry, rz]`` (rotation vector)."""
    T = np.asarray(T, dtype=np.float64)
    return [*T[:3, 3].tolist(), *Rotation.from_matrix(T[:3, :3]).as_rotvec().tolist()]


def ur_pose_matrix(p: list[float] | np.ndarray) -> np.ndarray:
    """A UR pose vector back as a 4×4."""
    p = np.asarray(p, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(p[3:6]).as_matrix()
    T[:3, 3] = p[:3]
    return T


def pose_from_json(value: Any, source: str | None, name: str) -> np.ndarray:
    """A 4×4 rigid transform read from JSON (a clear error naming ``name`` otherwise)."""
    try:
        return check_pose(value, source=source, field_name=name)
    except (TypeError, ValueError) as err:
        if isinstance(err, InputError):
            raise
        raise InputError(source, name, "a 4×4 matrix of numbers", value) from None


def check_arm(value: Any, source: str | None, name: str) -> None:
    """An arm target read from JSON (:meth:`ArmTarget.to_json`'s form)."""
    if not isinstance(value, dict):
        raise InputError(source, name, "an object with T_base_flange, ur_pose, …", value)
    for key in ("T_base_flange", "T_base_flange_approach", "T_flange_hand"):
        pose_from_json(value.get(key), source, f"{name}.{key}")
    for key in ("ur_pose", "ur_pose_approach"):
        v = value.get(key)
        if not (isinstance(v, list) and len(v) == 6 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)
                for x in v)):
            raise InputError(source, f"{name}.{key}", "6 numbers [x, y, z, rx, ry, rz]", v)


@dataclass(frozen=True)
class ArmTarget:
    """Where the flange goes for a grasp, and the approach pose before it (base frame)."""

    T_base_flange: np.ndarray
    T_base_flange_approach: np.ndarray
    T_flange_hand: np.ndarray
    press_direction_base: np.ndarray
    approach_m: float

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (4×4 row-major and UR vectors)."""
        return {"T_base_flange": self.T_base_flange.tolist(),
                "T_base_flange_approach": self.T_base_flange_approach.tolist(),
                "ur_pose": ur_pose(self.T_base_flange),
                "ur_pose_approach": ur_pose(self.T_base_flange_approach),
                "T_flange_hand": self.T_flange_hand.tolist(),
                "press_direction_base": self.press_direction_base.tolist(),
                "approach_m": self.approach_m}


def arm_target(hand: InspireHand, joints: Mapping[str, float], finger: str,
               T_world_hand: np.ndarray, *, T_base_world: np.ndarray | None = None,
               T_flange_hand: np.ndarray | None = None,
               approach_m: float = DEFAULT_APPROACH_M) -> ArmTarget:
    """The flange target of a grasp: ``T_base_flange · T_flange_hand = T_base_hand``, and the
    approach pose ``approach_m`` back against the functional finger's pressing direction."""
    T_bw = np.eye(4) if T_base_world is None else np.asarray(T_base_world, dtype=np.float64)
    T_fh = DEFAULT_T_FLANGE_HAND if T_flange_hand is None else np.asarray(T_flange_hand,
                                                                          dtype=np.float64)
    if not (np.isfinite(approach_m) and approach_m >= 0):
        raise InputError(None, "approach_m", "a distance ≥ 0 (metres)", approach_m)
    T_base_hand = T_bw @ np.asarray(T_world_hand, dtype=np.float64)
    T_base_flange = T_base_hand @ np.linalg.inv(T_fh)
    press = T_base_hand[:3, :3] @ hand.closing_direction(joints, finger)
    approach = T_base_flange.copy()
    approach[:3, 3] -= approach_m * press
    return ArmTarget(T_base_flange, approach, T_fh.copy(), press, float(approach_m))
