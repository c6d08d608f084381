"""The Inspire right hand: URDF, joints, gestures, forward kinematics and the wrist solve."""

from gaafdex_core.hand.controller import (
    CONTROLLER_CHANNELS,
    controller_units,
    from_controller,
    to_controller,
)
from gaafdex_core.hand.gestures import Gesture, default_gestures, get_gesture, load_gestures
from gaafdex_core.hand.model import (
    ACTUATED_JOINTS,
    DEFAULT_URDF,
    FINGER_JOINT,
    FINGERS,
    ROOT_LINK,
    TIP_LINKS,
    InspireHand,
    load_hand,
    open_hand,
)
from gaafdex_core.hand.surface import hand_parts, hand_surface_points
from gaafdex_core.hand.wrist import hand_orientation_from_surface, solve_wrist_pose

__all__ = [
    "ACTUATED_JOINTS",
    "CONTROLLER_CHANNELS",
    "DEFAULT_URDF",
    "FINGERS",
    "FINGER_JOINT",
    "ROOT_LINK",
    "TIP_LINKS",
    "Gesture",
    "InspireHand",
    "controller_units",
    "default_gestures",
    "from_controller",
    "get_gesture",
    "hand_orientation_from_surface",
    "hand_parts",
    "hand_surface_points",
    "load_gestures",
    "load_hand",
    "open_hand",
    "solve_wrist_pose",
    "to_controller",
]
