"""The wrist solve: the hand pose that puts a chosen fingertip of a gesture on a contact point.

The published relation P_we = R (P_e − P_f) + P_wf, done with the full kinematics of every
finger (thumb yaw included): given the hand orientation R and the gesture's joint values,
forward kinematics gives the functional tip in the hand frame, p_tip, and the hand origin is
placed at ``contact − R p_tip``, so the tip lands exactly on the contact.

Default orientation rule (:func:`hand_orientation_from_surface`):
1. the direction in which the functional fingertip moves as its finger closes (its pressing
   direction, from the kinematics) points into the surface, along −n, where n is the
   surface normal at the contact, oriented towards the camera;
2. about that axis, the hand is turned so that the direction from the hand's root to the
   fingertip, projected on the tangent plane, follows the viewing ray projected on that
   plane: the hand reaches in from the camera's side, where the robot usually stands;
3. where the viewing ray is parallel to n, ``fallback_up`` (default: the frame's −y, "up" in
   an OpenCV camera) takes its place; where that is parallel too, any tangent is used.

:func:`orientation_candidates` lists orientations around that rule, for a caller that can
tell which of them keep the hand out of the scene (``gaafdex_core.grasp`` does, from depth).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gaafdex_core.hand.model import TIP_LINKS, InspireHand


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _tangent(d: np.ndarray, n: np.ndarray) -> np.ndarray | None:
    t = d - np.dot(d, n) * n
    norm = np.linalg.norm(t)
    return None if norm < 1e-6 else t / norm


def _reach_on_surface(view_ray: np.ndarray, n: np.ndarray,
                      fallback_up: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """The rule's reach direction on the tangent plane of ``n``: the viewing ray projected,
    else ``fallback_up``, else any tangent (steps 2–3 of the module docstring)."""
    for d in (view_ray, fallback_up, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)):
        t = _tangent(np.asarray(d, dtype=np.float64), n)
        if t is not None:
            return t
    raise AssertionError("no tangent direction: the normal should be a unit vector")


def hand_orientation_from_surface(
    hand: InspireHand,
    joints: Mapping[str, float],
    finger: str,
    normal: np.ndarray,
    view_ray: np.ndarray,
    *,
    fallback_up: tuple[float, float, float] | np.ndarray = (0.0, -1.0, 0.0),
) -> np.ndarray:
    """``R_frame_hand`` (3×3) by the default rule in the module docstring.

    ``normal`` and ``view_ray`` (camera → contact) are given in the same frame, which is the
    frame of the returned rotation.
    """
    n = _unit(np.asarray(normal, dtype=np.float64))
    press_hand = hand.closing_direction(joints, finger)
    tip_hand = hand.link_poses(joints)[TIP_LINKS[finger]][:3, 3]
    reach_hand = _tangent(tip_hand, press_hand)
    if reach_hand is None:  # tip on the pressing axis through the root: use the finger axis
        reach_hand = _tangent(np.array([0.0, -1.0, 0.0]), press_hand)
    assert reach_hand is not None, "the hand's finger axis should not be its pressing axis"
    target_press = -n
    target_reach = _reach_on_surface(view_ray, n, fallback_up)
    B_hand = np.stack([press_hand, reach_hand, np.cross(press_hand, reach_hand)], axis=1)
    B_target = np.stack([target_press, target_reach, np.cross(target_press, target_reach)],
                        axis=1)
    return B_target @ B_hand.T


def orientation_candidates(
    hand: InspireHand,
    joints: Mapping[str, float],
    finger: str,
    normal: np.ndarray,
    view_ray: np.ndarray,
    *,
    tilts_deg: tuple[float, ...] = (0.0, 30.0, 55.0, 80.0),
    rolls: int = 8,
    fallback_up: tuple[float, float, float] | np.ndarray = (0.0, -1.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Hand orientations around the default rule, and how far each departs from it.

    Returns K×3×3 rotations and K costs (0 for the rule's own orientation, the first one):
    the pressing direction tilted from −n by each of ``tilts_deg`` (in 6 directions), and
    the hand turned about it in ``rolls`` steps. Cost = (1 − cos tilt) + 0.1 · (1 − cos
    roll) / 2, where roll is measured from the rule's reach direction.
    """
    n = _unit(np.asarray(normal, dtype=np.float64))
    press_hand = hand.closing_direction(joints, finger)
    tip_hand = hand.link_poses(joints)[TIP_LINKS[finger]][:3, 3]
    reach_hand = _tangent(tip_hand, press_hand)
    if reach_hand is None:
        reach_hand = _tangent(np.array([0.0, -1.0, 0.0]), press_hand)
    assert reach_hand is not None, "the hand's finger axis should not be its pressing axis"
    B_hand = np.stack([press_hand, reach_hand, np.cross(press_hand, reach_hand)], axis=1)
    reach0 = _reach_on_surface(view_ray, n, fallback_up)
    side = np.cross(n, reach0)
    tilt_az = [(0.0, 0.0)] + [(np.radians(t), a) for t in tilts_deg if t
                              for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    tilt, az = np.array(tilt_az).T  # M
    n_t = (np.cos(tilt)[:, None] * n + np.sin(tilt)[:, None] *
           (np.cos(az)[:, None] * reach0 + np.sin(az)[:, None] * side))  # M×3
    r0 = reach0 - (n_t @ reach0)[:, None] * n_t
    r0 /= np.linalg.norm(r0, axis=1, keepdims=True)
    s0 = np.cross(n_t, r0)
    roll = 2 * np.pi * np.arange(rolls) / rolls  # L
    reach = (np.cos(roll)[None, :, None] * r0[:, None] +
             np.sin(roll)[None, :, None] * s0[:, None])  # M×L×3
    press = np.broadcast_to(-n_t[:, None], reach.shape)
    B_target = np.stack([press, reach, np.cross(press, reach)], axis=-1)  # M×L×3×3
    Rs = (B_target @ B_hand.T).reshape(-1, 3, 3)
    costs = ((1 - np.cos(tilt))[:, None] + 0.1 * (1 - np.cos(roll))[None] / 2).reshape(-1)
    return Rs, costs


def solve_wrist_pose(
    hand: InspireHand,
    joints: Mapping[str, float],
    finger: str,
    contact: np.ndarray,
    R_frame_hand: np.ndarray,
) -> np.ndarray:
    """``T_frame_hand`` (4×4) with rotation ``R_frame_hand`` whose ``finger`` tip lies on
    ``contact`` (a point in the same frame) when the hand takes ``joints``.
    """
    R = np.asarray(R_frame_hand, dtype=np.float64)
    assert R.shape == (3, 3), "R_frame_hand should be 3×3"
    tip_hand = hand.link_poses(joints)[TIP_LINKS[finger]][:3, 3]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(contact, dtype=np.float64) - R @ tip_hand
    return T
