import numpy as np
import pytest

from gaafdex_core.metrics import centred_gaussian, kld, nss, score_maps, sim


def test_published_values_on_a_hand_checked_case():
    pred, gt = np.array([[1.0, 0, 0, 0]]), np.array([[0.5, 0.5, 0, 0]])
    assert kld(pred, gt) == pytest.approx(13.1224, abs=1e-3)
    assert sim(pred, gt) == pytest.approx(0.5, abs=1e-9)
    assert nss(pred, gt) == pytest.approx(0.57735, abs=1e-4)


def test_perfect_and_flat_predictions():
    rng = np.random.default_rng(0)
    gt = rng.random((20, 30))
    gt = (gt - gt.min()) / (gt.max() - gt.min())
    assert kld(2 * gt + 0.0, gt) == pytest.approx(0.0, abs=1e-6)  # scale does not matter
    assert sim(gt, gt) == pytest.approx(1.0, abs=1e-6)
    assert nss(np.ones_like(gt), gt) == pytest.approx(0.0, abs=1e-9)
    # the prediction is resized to the GT's size first
    yy, xx = np.mgrid[0:40, 0:40]
    smooth = np.exp(-((xx - 20) ** 2 + (yy - 18) ** 2) / 60.0)
    assert kld(smooth[::4, ::4], smooth) < 0.1 < kld(np.roll(smooth, 12, axis=1)[::4, ::4], smooth)
    # a constant prediction normalises to zeros, as in the published code
    assert kld(np.ones((5, 5)), smooth) > 20


def test_score_maps_and_prior():
    prior = centred_gaussian((48, 64))
    v, u = np.unravel_index(prior.argmax(), prior.shape)
    assert (v, u) in {(23, 31), (23, 32), (24, 31), (24, 32)}
    norm = (prior - prior.min()) / (prior.max() - prior.min())
    s = score_maps([norm, norm], [norm, norm], protocol="gt-size")
    assert s["KLD"] == pytest.approx(0, abs=1e-6) and s["SIM"] == pytest.approx(1, abs=1e-6)


def test_the_two_protocols_and_degenerate_predictions():
    """The published protocol resizes both maps to the crop size; for a peaky prediction
    scored against a larger GT that changes KLD, which is why it is named."""
    yy, xx = np.mgrid[0:480, 0:640]
    gt = np.exp(-((xx - 300) ** 2 + (yy - 200) ** 2) / (2 * 25.0 ** 2))
    pred = np.zeros((32, 32))
    pred[13, 15] = 1.0  # one hot cell of a 32×32 grid
    crop = kld(pred, gt, "crop", 448)
    gt_size = kld(pred, gt, "gt-size")
    assert crop != pytest.approx(gt_size, abs=0.05)
    with pytest.raises(ValueError, match="crop size"):
        kld(pred, gt, "crop")
    s = score_maps([pred, np.ones((32, 32)), np.full((32, 32), np.nan)], [gt, gt, gt],
                   crop_size=448)
    assert s["scored"] == 1 and s["degenerate"] == 2
    assert s["KLD"] == pytest.approx(crop)
    empty = score_maps([np.ones((4, 4))], [gt], protocol="gt-size")
    assert empty["degenerate"] == 1 and np.isnan(empty["KLD"])
