"""Conversion between joint angles and the real Inspire hand controller's 0–1000 units.

The controller takes 6 integers 0…1000 (1000 = open) in the order little, ring, middle,
index, thumb bend, thumb rotation. Each is linear in its joint's range:
``value = 1000 · (upper − q) / (upper − lower)``, so the lower limit (open finger, thumb
unrotated) is 1000 and the upper limit (closed) is 0.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from gaafdex_core.errors import InputError
from gaafdex_core.hand.model import ACTUATED_JOINTS, InspireHand

#: The controller's channel order, each with the joint it drives.
CONTROLLER_CHANNELS: tuple[tuple[str, str], ...] = (
    ("little", "R_pinky_proximal_joint"),
    ("ring", "R_ring_proximal_joint"),
    ("middle", "R_middle_proximal_joint"),
    ("index", "R_index_proximal_joint"),
    ("thumb_bend", "R_thumb_proximal_pitch_joint"),
    ("thumb_rotation", "R_thumb_proximal_yaw_joint"),
)
CONTROLLER_MAX = 1000


def to_controller(hand: InspireHand, joints: Mapping[str, float]) -> list[int]:
    """The 6 controller integers (little, ring, middle, index, thumb bend, thumb rotation)."""
    q = hand.check_actuated(joints)
    out = []
    for _, joint in CONTROLLER_CHANNELS:
        lo, hi = hand.limits(joint)
        out.append(round(CONTROLLER_MAX * (hi - q[joint]) / (hi - lo)))
    return out


def controller_units(hand: InspireHand, joints: Mapping[str, float]) -> dict[str, int]:
    """:func:`to_controller` by channel name (little, ring, …, thumb_rotation)."""
    return dict(zip([c for c, _ in CONTROLLER_CHANNELS], to_controller(hand, joints),
                    strict=True))


def from_controller(hand: InspireHand, values: Sequence[int | float]) -> dict[str, float]:
    """Joint angles (radians, by name) from the 6 controller values."""
    if len(values) != len(CONTROLLER_CHANNELS):
        raise InputError(None, "controller", "6 values: little, ring, middle, index, thumb bend, "
                         "thumb rotation", list(values))
    out = {}
    for (channel, joint), value in zip(CONTROLLER_CHANNELS, values, strict=True):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise InputError(None, f"controller.{channel}", "a number 0…1000", value) from None
        if not 0 <= v <= CONTROLLER_MAX:
            raise InputError(None, f"controller.{channel}", "a number 0…1000", value)
        lo, hi = hand.limits(joint)
        out[joint] = hi - (v / CONTROLLER_MAX) * (hi - lo)
    return {name: out[name] for name in ACTUATED_JOINTS}
