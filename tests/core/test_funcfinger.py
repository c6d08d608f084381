import re

import numpy as np
import pytest

from gaafdex_core.funcfinger import (
    FuncExtractConfig,
    adjacent_cosines,
    fine_roi_mask,
    func_extract,
    pip_bend,
)

OURS = FuncExtractConfig(rule="first-extended")


def read_pbtxt(path):
    text = path.read_text()
    block = text[text.index("landmarks {"):text.index("world_landmarks")]
    pts = re.findall(r"x: ([-\d.e]+)\s+y: ([-\d.e]+)\s+z: ([-\d.e]+)", block)
    return np.array(pts, dtype=float)


# By looking: thumb_up → thumb, pointing_up → index, victory → index (index and middle both
# straight; by convention the first), fist → no functional finger (index by convention).
# The paper's rule answers victory → middle (a tie at 1 − cos ≈ 0 that the argmin breaks by
# a hair) and fist → pinky (the curled fingers are not parallel at τ 0.9, so the least bent
# one wins): two misses of four, reported in docs/model.md. Ours answers all four.
@pytest.mark.parametrize("shape, paper, ours", [("thumb_up", "thumb", "thumb"),
                                                ("pointing_up", "index", "index"),
                                                ("victory", "middle", "index"),
                                                ("fist", "pinky", "index")])
def test_real_mediapipe_hands(shared, shape, paper, ours):
    lm = read_pbtxt(shared / "reference/hands/expected_landmarks" / f"{shape}_landmarks.pbtxt")
    assert lm.shape == (21, 3)
    px = lm[:, :2] * [640, 480]  # in pixels of a 640×480 image
    got = func_extract(px)
    assert got.finger == paper
    tip = {"thumb": 4, "index": 8, "middle": 12, "pinky": 20}[paper]
    assert got.tip == pytest.approx(tuple(px[tip]))
    assert func_extract(lm).finger == paper  # 3-D landmarks too
    assert func_extract(px, OURS).finger == ours


def test_defined_answer_for_every_input():
    for config in (FuncExtractConfig(), OURS):
        assert func_extract(None, config).reason == "no hand"
        assert func_extract(np.zeros((21, 2)), config).reason == "degenerate landmarks"
        assert func_extract(np.zeros((5, 2)), config).finger == "index"
        nan = np.ones((21, 2))
        nan[3] = np.nan
        assert func_extract(nan, config).reason == "non-finite landmarks"
    with pytest.raises(ValueError, match="rule"):
        FuncExtractConfig(rule="vote")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="cosine"):
        FuncExtractConfig(tau=30.0)


BASES = {"thumb": (-30.0, -20.0), "index": (-15.0, -40.0), "middle": (0.0, -42.0),
         "ring": (15.0, -40.0), "pinky": (30.0, -36.0)}
IDS = {"thumb": (1, 2, 3, 4), "index": (5, 6, 7, 8), "middle": (9, 10, 11, 12),
       "ring": (13, 14, 15, 16), "pinky": (17, 18, 19, 20)}


def hand(direction_deg: dict[str, float], pip_deg: dict[str, float]) -> np.ndarray:
    """A 2-D hand, wrist at the origin: each finger starts at its base, its first segment
    points along ``direction_deg`` (0 = straight up, image y down), and each of its two
    further segments turns by ``pip_deg`` more (a bend at PIP and at DIP)."""
    lm = np.zeros((21, 2))
    for finger, ids in IDS.items():
        p = np.array(BASES[finger])
        lm[ids[0]] = p
        angle = np.radians(direction_deg.get(finger, 0.0))
        for j in range(1, 4):
            p = p + 10.0 * np.array([np.sin(angle), -np.cos(angle)])
            lm[ids[j]] = p
            angle += np.radians(pip_deg.get(finger, 0.0))
    return lm


def test_four_parallel_fingers_make_the_thumb_functional():
    """The paper's first equation: all adjacent cosines above τ → thumb, however straight."""
    lm = hand({}, {})  # all five straight and parallel
    assert min(adjacent_cosines(lm)) == pytest.approx(1.0)
    assert func_extract(lm).finger == "thumb"
    curled = hand({}, {f: 80.0 for f in IDS})  # curled alike: still parallel
    assert func_extract(curled).finger == "thumb"
    assert func_extract(lm, OURS).finger == "index"  # ours: a flat hand → the index


def test_one_straight_finger_among_bent_ones_is_functional():
    for straight in ("index", "middle", "ring", "pinky"):
        pip = {f: 70.0 for f in ("index", "middle", "ring", "pinky") if f != straight}
        spread = {"index": -20.0, "middle": 0.0, "ring": 20.0, "pinky": 40.0}
        assert func_extract(hand(spread, pip)).finger == straight


def test_the_argmin_not_the_first():
    """Index a little bent, ring less: the paper takes the ring (the smallest 1 − cos);
    the first-extended rule takes the index, the first finger under its τ."""
    spread = {"index": -25.0, "middle": 0.0, "ring": 25.0, "pinky": 50.0}
    lm = hand(spread, {"index": 12.0, "middle": 80.0, "ring": 5.0, "pinky": 80.0})
    assert pip_bend(lm, "ring") < pip_bend(lm, "index")
    assert func_extract(lm).finger == "ring"
    assert func_extract(lm, OURS).finger == "index"


def test_tau_is_a_cosine_threshold():
    """Four alike fingers 20° apart (cos 0.940): parallel at τ 0.9, not at τ 0.95."""
    spread = {"index": -30.0, "middle": -10.0, "ring": 10.0, "pinky": 30.0}
    lm = hand(spread, {f: 20.0 for f in IDS})
    assert adjacent_cosines(lm) == pytest.approx([np.cos(np.radians(20.0))] * 3, abs=1e-9)
    assert func_extract(lm, FuncExtractConfig(tau=0.9)).finger == "thumb"
    got = func_extract(lm, FuncExtractConfig(tau=0.95))
    assert got.finger != "thumb" and "least bent" in got.reason


def test_fine_roi_mask():
    m = fine_roi_mask((10.0, 5.0), (20, 30), 3.0)
    assert m[5, 10] and m[5, 13] and not m[5, 14] and m.sum() == 29
