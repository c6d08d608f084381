"""KLD, SIM and NSS as the published LOCATE / GAAF-Dex evaluation computes them, under two
protocols, with degenerate predictions counted rather than scored.

``protocol="crop"`` (the default, the published evaluation): the prediction is resized to
crop × crop (the model's input side) and min–max normalised, and the GT is resized to
crop × crop too. ``protocol="gt-size"`` (ours before issue 11): the prediction is resized to
the GT's size and min–max normalised; the GT is kept. Then per image
P = pred / (Σpred + ε), Q = gt / (Σgt + ε), ε = 1e-12;
KLD = Σ Q · log(Q / (P + ε) + ε); SIM = Σ min(P, Q);
NSS: the prediction z-scored (population std), averaged over pixels where the min–max
normalised GT exceeds 0.1. Scores are averaged over images.

A constant or non-finite prediction is *degenerate*: the published code scores it NaN (NSS)
or as a map of zeros; here it is left out of the means and counted (``degenerate``), so that
it can never pass silently as a score.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

EPS = 1e-12
Protocol = Literal["crop", "gt-size"]
PROTOCOLS: tuple[str, ...] = ("crop", "gt-size")


def is_degenerate(pred: np.ndarray) -> bool:
    """True for a prediction with nothing to rank: non-finite values, or constant."""
    pred = np.asarray(pred, dtype=np.float64)
    return pred.size == 0 or not np.isfinite(pred).all() or float(np.ptp(pred)) <= EPS


def prepare_pair(pred: np.ndarray, gt: np.ndarray, protocol: Protocol = "gt-size",
                 crop_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The two maps as the protocol compares them (prediction min–max normalised)."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if protocol == "crop":
        if not crop_size or crop_size <= 0:
            raise ValueError("the crop protocol needs the crop size (the model's input side)")
        size = (crop_size, crop_size)
        pred = cv2.resize(pred, size, interpolation=cv2.INTER_LINEAR)
        gt = cv2.resize(gt, size, interpolation=cv2.INTER_LINEAR)
    elif protocol == "gt-size":
        if pred.shape != gt.shape:
            pred = cv2.resize(pred, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_LINEAR)
    else:
        raise ValueError(f"protocol: expected one of {PROTOCOLS}, got {protocol!r}")
    lo, hi = pred.min(), pred.max()
    return (pred - lo) / (hi - lo + EPS), gt


def _kld(pred: np.ndarray, gt: np.ndarray) -> float:
    P, Q = pred / (pred.sum() + EPS), gt / (gt.sum() + EPS)
    return float(np.sum(Q * np.log(Q / (P + EPS) + EPS)))


def _sim(pred: np.ndarray, gt: np.ndarray) -> float:
    P, Q = pred / (pred.sum() + EPS), gt / (gt.sum() + EPS)
    return float(np.sum(np.minimum(P, Q)))


def _nss(pred: np.ndarray, gt: np.ndarray) -> float:
    z = (pred - pred.mean()) / (pred.std() + EPS)
    hot = (gt - gt.min()) / (gt.max() - gt.min() + EPS) > 0.1
    return float(z[hot].mean()) if hot.any() else 0.0


def kld(pred: np.ndarray, gt: np.ndarray, protocol: Protocol = "gt-size",
        crop_size: int | None = None) -> float:
    """KL divergence of the GT from the prediction (lower is better)."""
    return _kld(*prepare_pair(pred, gt, protocol, crop_size))


def sim(pred: np.ndarray, gt: np.ndarray, protocol: Protocol = "gt-size",
        crop_size: int | None = None) -> float:
    """Histogram intersection of the two normalised maps (higher is better)."""
    return _sim(*prepare_pair(pred, gt, protocol, crop_size))


def nss(pred: np.ndarray, gt: np.ndarray, protocol: Protocol = "gt-size",
        crop_size: int | None = None) -> float:
    """Normalised scanpath saliency of the prediction on the GT's hot pixels (higher is
    better)."""
    return _nss(*prepare_pair(pred, gt, protocol, crop_size))


def score_maps(preds: list[np.ndarray], gts: list[np.ndarray], *,
               protocol: Protocol = "crop", crop_size: int | None = None
               ) -> dict[str, float]:
    """Mean KLD, SIM and NSS over the non-degenerate image pairs, with ``scored`` and
    ``degenerate`` counts (the means are NaN when nothing could be scored)."""
    if len(preds) != len(gts) or not preds:
        raise ValueError("score_maps needs equal, non-empty lists of maps")
    rows = [(_kld(p, g), _sim(p, g), _nss(p, g))
            for p, g in (prepare_pair(p, g, protocol, crop_size)
                         for p, g in zip(preds, gts, strict=True) if not is_degenerate(p))]
    means = np.mean(rows, axis=0) if rows else [float("nan")] * 3
    return {"KLD": float(means[0]), "SIM": float(means[1]), "NSS": float(means[2]),
            "scored": len(rows), "degenerate": len(preds) - len(rows)}


def centred_gaussian(shape_hw: tuple[int, int], sigma_frac: float = 0.25) -> np.ndarray:
    """The centred-prior baseline: a Gaussian at the image centre, σ = sigma_frac · side."""
    h, w = shape_hw
    yy, xx = np.mgrid[0:h, 0:w]
    return np.exp(-(((xx - (w - 1) / 2) / (sigma_frac * w)) ** 2 +
                    ((yy - (h - 1) / 2) / (sigma_frac * h)) ** 2) / 2)
