"""The 21 MediaPipe hand landmarks of the Inspire hand, from its forward kinematics.

Mapping (MediaPipe order; frames are our URDF's link frames):

====  ===========  ==========================================================
 id   landmark     Inspire hand point
====  ===========  ==========================================================
 0    WRIST        fixed point (0, −0.02, −0.0035) in R_hand_base_link (palm base)
 1    THUMB_CMC    origin of R_thumb_proximal (the thumb pitch joint)
 2    THUMB_MCP    origin of R_thumb_intermediate
 3    THUMB_IP     origin of R_thumb_distal
 4    THUMB_TIP    R_thumb_tip
 5+4k MCP          origin of R_<finger>_proximal (the knuckle joint)
 6+4k PIP          origin of R_<finger>_intermediate
 7+4k DIP          60 % of the way from the intermediate joint to the tip (the Inspire
                   finger has two links, so the DIP is a point on its second link)
 8+4k TIP          R_<finger>_tip
====  ===========  ==========================================================

with k = 0, 1, 2, 3 for index, middle, ring, pinky (MediaPipe's "little" is our pinky).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gaafdex_core.geometry import transform_points
from gaafdex_core.hand.model import InspireHand

NUM_LANDMARKS = 21
WRIST_POINT_HAND = np.array([0.0, -0.02, -0.0035])
DIP_FRACTION = 0.6
#: Landmark ids of each finger's 4 points, MediaPipe order (MCP/CMC … TIP).
FINGER_LANDMARKS: dict[str, tuple[int, int, int, int]] = {
    "thumb": (1, 2, 3, 4), "index": (5, 6, 7, 8), "middle": (9, 10, 11, 12),
    "ring": (13, 14, 15, 16), "pinky": (17, 18, 19, 20),
}


def hand_landmarks(hand: InspireHand, joints: Mapping[str, float],
                   T_frame_hand: np.ndarray | None = None) -> np.ndarray:
    """21×3 landmark positions (metres) in the frame of ``T_frame_hand`` (default: hand)."""
    poses = hand.link_poses(joints)
    pts = np.zeros((NUM_LANDMARKS, 3))
    pts[0] = WRIST_POINT_HAND
    pts[1] = poses["R_thumb_proximal"][:3, 3]
    pts[2] = poses["R_thumb_intermediate"][:3, 3]
    pts[3] = poses["R_thumb_distal"][:3, 3]
    pts[4] = poses["R_thumb_tip"][:3, 3]
    for finger in ("index", "middle", "ring", "pinky"):
        mcp, pip, dip, tip = FINGER_LANDMARKS[finger]
        pts[mcp] = poses[f"R_{finger}_proximal"][:3, 3]
        pts[pip] = poses[f"R_{finger}_intermediate"][:3, 3]
        pts[tip] = poses[f"R_{finger}_tip"][:3, 3]
        pts[dip] = pts[pip] + DIP_FRACTION * (pts[tip] - pts[pip])
    if T_frame_hand is not None:
        pts = transform_points(T_frame_hand, pts)
    return pts
