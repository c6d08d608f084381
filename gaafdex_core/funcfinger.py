"""FuncExtract (which finger is functional, from 21 hand landmarks) and the fine ROI mask.

Landmarks are MediaPipe's 21 points (0 wrist; thumb 1–4 = CMC, MCP, IP, TIP; then index,
middle, ring, little = MCP, PIP, DIP, TIP each), in pixels or any consistent 2-D/3-D units.

The rule (τ = ``tau_deg``):

1. no hand, a wrong shape, non-finite or degenerate landmarks (a zero-length finger or hand)
   → the index finger, with that reason;
2. each finger's bend is the angle between its first and its last segment (MCP→PIP vs
   DIP→TIP; thumb: CMC→MCP vs IP→TIP), computed from that finger's own joints; a finger is
   extended when its bend is below τ;
3. if some but not all of index, middle, ring and little are extended, the first of them
   (pointing → index; a "victory" → index);
4. else, if the thumb is extended and not parallel to the index — the angle between their
   directions (MCP→TIP vectors, not positions) exceeds τ — the thumb (a thumbs-up, a thumb on
   a switch);
5. else, if one of the four fingers is less bent than the median of the other three by more
   than τ, that finger (a half-bent index on a trigger);
6. else the index finger (a fist or a flat hand: the default of a grasp).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaafdex_core.hand.landmarks import FINGER_LANDMARKS

FOUR = ("index", "middle", "ring", "pinky")


@dataclass(frozen=True)
class FuncExtractConfig:
    """τ (degrees) for "extended" and "parallel"; the fine ROI radius as a fraction of the
    image's shorter side."""

    tau_deg: float = 30.0
    roi_radius_frac: float = 0.06


@dataclass(frozen=True)
class FunctionalFinger:
    """FuncExtract's answer: the finger, its tip (landmark units; None without a hand), and
    which rule decided."""

    finger: str
    tip: tuple[float, ...] | None
    reason: str


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0))))


def finger_bends(landmarks: np.ndarray) -> dict[str, float]:
    """Bend angle (degrees, 0 = straight) of each finger from its own joints."""
    bends = {}
    for finger, (a, b, c, d) in FINGER_LANDMARKS.items():
        bends[finger] = _angle(landmarks[b] - landmarks[a], landmarks[d] - landmarks[c])
    return bends


def func_extract(landmarks: np.ndarray | None,
                 config: FuncExtractConfig = FuncExtractConfig()) -> FunctionalFinger:
    """The functional finger of a hand (rule in the module docstring)."""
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
        return FunctionalFinger(finger, tuple(float(x) for x in lm[FINGER_LANDMARKS[finger][3]]),
                                reason)

    tau = config.tau_deg
    bends = finger_bends(lm)
    extended = [f for f in FOUR if bends[f] < tau]
    if 0 < len(extended) < 4:
        return answer(extended[0], f"{extended[0]} extended, others bent")
    direction = {f: lm[ids[3]] - lm[ids[0] if f != "thumb" else ids[1]]
                 for f, ids in FINGER_LANDMARKS.items()}
    thumb_apart = _angle(direction["thumb"], direction["index"]) > tau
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
