"""The catalogue of the 14 coarse gestures for the Inspire hand, read from a YAML data file."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from gaafdex_core.assets import urdf_dir
from gaafdex_core.errors import InputError
from gaafdex_core.hand.model import ACTUATED_JOINTS, FINGERS, InspireHand, load_hand
from gaafdex_core.taxonomy import NUM_GESTURES, PAIR_GESTURE, check_gesture_id

DEFAULT_GESTURES = urdf_dir() / "inspire_gestures.yaml"


@dataclass(frozen=True)
class Gesture:
    """One coarse gesture: id, short name, a one-line description, its default functional
    finger, and the 6 actuated joint values (radians, by name).
    """

    id: int
    name: str
    description: str
    functional_finger: str
    joints: dict[str, float]

    @property
    def pairs(self) -> list[tuple[str, str]]:
        """The FAH (task, tool) pairs that use this gesture."""
        return [pair for pair, gid in PAIR_GESTURE.items() if gid == self.id]


def _parse_gesture(entry: Any, index: int, path: Path, hand: InspireHand) -> Gesture:
    where = f"gestures[{index}]"
    if not isinstance(entry, dict):
        raise InputError(path, where, "a mapping with id, name, description, "
                         "functional_finger, joints", entry)
    for key in ("id", "name", "description", "functional_finger", "joints"):
        if key not in entry:
            raise InputError(path, f"{where}.{key}", "a value", "the field is missing")
    gid = check_gesture_id(entry["id"], source=str(path), field=f"{where}.id")
    for key in ("name", "description"):
        if not isinstance(entry[key], str) or not entry[key].strip():
            raise InputError(path, f"{where}.{key}", "a non-empty string", entry[key])
    if entry["functional_finger"] not in FINGERS:
        raise InputError(path, f"{where}.functional_finger", f"one of {', '.join(FINGERS)}",
                         entry["functional_finger"])
    if not isinstance(entry["joints"], dict):
        raise InputError(path, f"{where}.joints", "a mapping of joint name to radians",
                         entry["joints"])
    try:
        joints = hand.check_actuated(entry["joints"], source=str(path))
    except InputError as err:
        raise InputError(path, f"{where}.{err.field}", err.expected, err.got) from None
    return Gesture(gid, entry["name"].strip(), entry["description"].strip(),
                   entry["functional_finger"], {n: joints[n] for n in ACTUATED_JOINTS})


def load_gestures(path: str | Path = DEFAULT_GESTURES,
                  hand: InspireHand | None = None) -> dict[int, Gesture]:
    """Read and validate a gesture catalogue: exactly one gesture per id 0…13."""
    path = Path(path)
    hand = hand or load_hand()
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise InputError(path, None, "an existing gesture file", "no such file") from None
    except yaml.YAMLError as err:
        raise InputError(path, None, "valid YAML", str(err)) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("gestures"), list):
        raise InputError(path, "gestures", "a list of gestures", doc)
    out: dict[int, Gesture] = {}
    for i, entry in enumerate(doc["gestures"]):
        g = _parse_gesture(entry, i, path, hand)
        if g.id in out:
            raise InputError(path, f"gestures[{i}].id", "each id once", g.id)
        out[g.id] = g
    missing = sorted(set(range(NUM_GESTURES)) - set(out))
    if missing:
        raise InputError(path, "gestures", f"one gesture for each id 0…{NUM_GESTURES - 1}",
                         f"missing ids {missing}")
    return dict(sorted(out.items()))


@lru_cache(maxsize=1)
def default_gestures() -> dict[int, Gesture]:
    """The shipped catalogue, loaded once."""
    return load_gestures()


def get_gesture(gesture_id: object) -> Gesture:
    """One gesture of the shipped catalogue by id (an unknown id raises :class:`InputError`)."""
    return default_gestures()[check_gesture_id(gesture_id)]
