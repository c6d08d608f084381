"""FuncExtract (which finger is functional, from 21 hand landmarks) and the fine ROI mask.

Landmarks are MediaPipe's 21 points (0 wrist; thumb 1–4 = CMC, MCP, IP, TIP; then index,
middle, ring, little = MCP, PIP, DIP, TIP each), in pixels or any consistent 2-D/3-D units.

``rule="paper"`` (the default) is the paper's two equations, τ a cosine threshold:

1. the four non-thumb fingers are *parallel* when the cosine between every adjacent pair of
   their direction vectors (index–middle, middle–ring, ring–little; a finger's direction is
   MCP→TIP) exceeds τ: then the **thumb** is the functional finger;
2. otherwise the functional finger is
   ``argmin_{i ∈ index..little} 1 − cos(p_i2 − p_i1, p_i3 − p_i2)`` over each finger's
   first three joints (MCP, PIP, DIP): the least bent finger at its PIP joint.

``rule="first-extended"`` is the rule we used before (kept as a named option and measured in
``benchmarks/funcextract.py``): τ in degrees; a finger is extended when the angle between
its first and last segment (MCP→PIP vs DIP→TIP) is below τ; some but not all of the four
extended → the first of them in index→little order; else a straight thumb not parallel to
the index → the thumb; else a finger less bent than the median of the others by τ; else the
index.

Both rules give a defined answer for every input: no hand, a wrong shape, non-finite or
degenerate landmarks (a zero-length segment) → the index finger, with that reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from gaafdex_core.hand.landmarks import FINGER_LANDMARKS

FOUR = ("index", "middle", "ring", "pinky")
FuncRule = Literal["paper", "first-extended"]
FUNC_RULES: tuple[str, ...] = ("paper", "first-extended")


@dataclass(frozen=True)
class FuncExtractConfig:
    """Which rule, and its threshold: ``tau`` is the paper's cosine threshold for "parallel";
    ``tau_deg`` the angle of the ``first-extended`` rule."""

    rule: FuncRule = "paper"
    tau: float = 0.9
    tau_deg: float = 30.0

    def __post_init__(self) -> None:
        if self.rule not in FUNC_RULES:
            raise ValueError(f"FuncExtract rule: expected one of {FUNC_RULES}, got {self.rule!r}")
        if not -1.0 <= self.tau <= 1.0:
            raise ValueError(f"FuncExtract tau: expected a cosine in [-1, 1], got {self.tau}")


@dataclass(frozen=True)
class FunctionalFinger:
    """FuncExtract's answer: the finger, its tip (landmark units; None without a hand), and
    which rule decided."""

    finger: str
    tip: tuple[float, ...] | None
    reason: str


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0))


def finger_bends(landmarks: np.ndarray) -> dict[str, float]:
    """Bend angle (degrees, 0 = straight) of each finger, first vs last segment."""
    return {finger: float(np.degrees(np.arccos(_cos(landmarks[b] - landmarks[a],
                                                    landmarks[d] - landmarks[c]))))
            for finger, (a, b, c, d) in FINGER_LANDMARKS.items()}


def pip_bend(landmarks: np.ndarray, finger: str) -> float:
    """The paper's bend of a finger: 1 − cos(p2 − p1, p3 − p2) over MCP, PIP, DIP."""
    p1, p2, p3 = (landmarks[i] for i in FINGER_LANDMARKS[finger][:3])
    return 1.0 - _cos(p2 - p1, p3 - p2)


def adjacent_cosines(landmarks: np.ndarray) -> list[float]:
    """Cos between adjacent non-thumb fingers' directions (MCP→TIP): index–middle,
    middle–ring, ring–little."""
    direction = [landmarks[FINGER_LANDMARKS[f][3]] - landmarks[FINGER_LANDMARKS[f][0]]
                 for f in FOUR]
    return [_cos(direction[i], direction[i + 1]) for i in range(3)]


def func_extract(landmarks: np.ndarray | None,
                 config: FuncExtractConfig = FuncExtractConfig()) -> FunctionalFinger:
    """The functional finger of a hand (the rules in the module docstring)."""
    if landmarks is None:
        return FunctionalFinger("index", None, "no hand")
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.ndim != 2 or lm.shape[0] != 21 or lm.shape[1] not in (2, 3):
        return FunctionalFinger("index", None, f"landmarks of shape {lm.shape}, not 21×2/3")
    if not np.all(np.isfinite(lm)):
        return FunctionalFinger("index", None, "non-finite landmarks")
    scale = float(np.linalg.norm(lm.max(axis=0) - lm.min(axis=0)))
    seg = [np.linalg.norm(lm[ids[i + 1]] - lm[ids[i]]) for ids in FINGER_LANDMARKS.values()
           for i in range(3)]
    if scale <= 1e-9 or min(seg) <= 1e-6 * scale:
        return FunctionalFinger("index", tuple(lm[8]), "degenerate landmarks")

    def answer(finger: str, reason: str) -> FunctionalFinger:
        tip = lm[FINGER_LANDMARKS[finger][3]]
        return FunctionalFinger(finger, tuple(float(x) for x in tip), reason)

    if config.rule == "paper":
        cosines = adjacent_cosines(lm)
        if min(cosines) > config.tau:
            return answer("thumb", f"four fingers parallel (min adjacent cos "
                          f"{min(cosines):.3f} > τ {config.tau})")
        bends = {f: pip_bend(lm, f) for f in FOUR}
        finger = min(FOUR, key=lambda f: bends[f])
        return answer(finger, f"{finger} least bent (1 − cos = {bends[finger]:.3f})")
    return _first_extended(lm, config.tau_deg, answer)


def _first_extended(lm: np.ndarray, tau: float, answer) -> FunctionalFinger:
    """The ``first-extended`` rule (module docstring), τ in degrees."""
    bends = finger_bends(lm)
    extended = [f for f in FOUR if bends[f] < tau]
    if 0 < len(extended) < 4:
        return answer(extended[0], f"{extended[0]} extended, others bent")
    direction = {f: lm[ids[3]] - lm[ids[0] if f != "thumb" else ids[1]]
                 for f, ids in FINGER_LANDMARKS.items()}
    thumb_apart = np.degrees(np.arccos(_cos(direction["thumb"], direction["index"]))) > tau
    if bends["thumb"] < tau and thumb_apart:
        return answer("thumb", "thumb extended, not parallel to the index")
    for f in FOUR:
        others = [bends[o] for o in FOUR if o != f]
        if bends[f] < np.median(others) - tau:
            return answer(f, f"{f} less bent than the others")
    return answer("index", "no finger stands out")


def fine_roi_mask(tip_px: tuple[float, float], shape_hw: tuple[int, int],
                  radius_px: float) -> np.ndarray:
    """H×W bool: the disc of ``radius_px`` around the functional fingertip (u, v)."""
    h, w = shape_hw
    yy, xx = np.mgrid[0:h, 0:w]
    return (xx - tip_px[0]) ** 2 + (yy - tip_px[1]) ** 2 <= radius_px ** 2
