import re

import numpy as np
import pytest

from gaafdex_core.funcfinger import FuncExtractConfig, fine_roi_mask, func_extract


def read_pbtxt(path):
    text = path.read_text()
    block = text[text.index("landmarks {"):text.index("world_landmarks")]
    pts = re.findall(r"x: ([-\d.e]+)\s+y: ([-\d.e]+)\s+z: ([-\d.e]+)", block)
    return np.array(pts, dtype=float)


@pytest.mark.parametrize("shape, finger", [("thumb_up", "thumb"), ("pointing_up", "index"),
                                           ("victory", "index"), ("fist", "index")])
def test_real_mediapipe_hands(shared, shape, finger):
    lm = read_pbtxt(shared / "reference/hands/expected_landmarks" / f"{shape}_landmarks.pbtxt")
    assert lm.shape == (21, 3)
    got = func_extract(lm[:, :2] * [640, 480])  # in pixels of a 640×480 image
    assert got.finger == finger
    assert got.tip == pytest.approx(tuple(lm[4 if finger == "thumb" else 8, :2] * [640, 480]))
    assert func_extract(lm).finger == finger  # 3-D landmarks too


def test_defined_answer_for_every_input():
    assert func_extract(None).reason == "no hand"
    assert func_extract(np.zeros((21, 2))).reason == "degenerate landmarks"
    assert func_extract(np.zeros((5, 2))).finger == "index"
    nan = np.ones((21, 2))
    nan[3] = np.nan
    assert func_extract(nan).reason == "non-finite landmarks"


def test_direction_not_position_decides_the_thumb():
    """A straight thumb parallel to a straight index is not picked as the thumb."""
    lm = np.zeros((21, 2))
    lm[0] = (0, 0)
    for f, ids in enumerate([(1, 2, 3, 4), (5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16),
                             (17, 18, 19, 20)]):
        for j, i in enumerate(ids):
            lm[i] = (10 * f, -10 - 10 * j)  # all five straight and parallel
    assert func_extract(lm).finger == "index"
    bent = lm.copy()
    for ids in [(5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16), (17, 18, 19, 20)]:
        base = bent[ids[1]]
        bent[ids[2]] = base + np.array([5, 5])
        bent[ids[3]] = base + np.array([4, 8])  # folded back
    assert func_extract(bent).finger == "thumb"


def test_tau_is_configuration():
    lm = np.zeros((21, 2))
    for f, ids in enumerate([(1, 2, 3, 4), (5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16),
                             (17, 18, 19, 20)]):
        lm[ids[0]] = (10 * f, -10)
        lm[ids[1]] = (10 * f, -20)
        lm[ids[2]] = (10 * f + 3, -28)  # every finger bent ~20–25°
        lm[ids[3]] = (10 * f + 7, -36)
    lm[0] = (20, 0)
    assert func_extract(lm, FuncExtractConfig(tau_deg=30)).reason != "no finger stands out" \
        or func_extract(lm, FuncExtractConfig(tau_deg=10)).finger == "index"
    assert func_extract(lm, FuncExtractConfig(tau_deg=10)).reason == "no finger stands out"


def test_fine_roi_mask():
    m = fine_roi_mask((10.0, 5.0), (20, 30), 3.0)
    assert m[5, 10] and m[5, 13] and not m[5, 14] and m.sum() == 29
