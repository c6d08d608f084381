"""KLD, SIM and NSS exactly as the published LOCATE / GAAF-Dex evaluation code computes them.

Per image: the prediction is resized to the GT's size and min–max normalised;
P = pred / (Σpred + ε), Q = gt / (Σgt + ε), ε = 1e-12;
KLD = Σ Q · log(Q / (P + ε) + ε); SIM = Σ min(P, Q);
NSS: the prediction z-scored (population std), averaged over pixels where the min–max
normalised GT exceeds 0.1. Scores are then averaged over images.
"""

from __future__ import annotations

import cv2
import numpy as np

EPS = 1e-12


def _prepare(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        pred = cv2.resize(pred, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_LINEAR)
    lo, hi = pred.min(), pred.max()
    pred = (pred - lo) / (hi - lo + EPS)
    return pred, gt


def kld(pred: np.ndarray, gt: np.ndarray) -> float:
    """KL divergence of the GT from the prediction (lower is better)."""
    pred, gt = _prepare(pred, gt)
    P = pred / (pred.sum() + EPS)
    Q = gt / (gt.sum() + EPS)
    return float(np.sum(Q * np.log(Q / (P + EPS) + EPS)))


def sim(pred: np.ndarray, gt: np.ndarray) -> float:
    """Histogram intersection of the two normalised maps (higher is better)."""
    pred, gt = _prepare(pred, gt)
    P = pred / (pred.sum() + EPS)
    Q = gt / (gt.sum() + EPS)
    return float(np.sum(np.minimum(P, Q)))


def nss(pred: np.ndarray, gt: np.ndarray) -> float:
    """Normalised scanpath saliency of the prediction on the GT's hot pixels (higher is
    better)."""
    pred, gt = _prepare(pred, gt)
    z = (pred - pred.mean()) / (pred.std() + EPS)
    g = (gt - gt.min()) / (gt.max() - gt.min() + EPS)
    hot = g > 0.1
    return float(z[hot].mean()) if hot.any() else 0.0


def score_maps(preds: list[np.ndarray], gts: list[np.ndarray]) -> dict[str, float]:
    """Mean KLD, SIM and NSS over image pairs."""
    assert len(preds) == len(gts) and preds, "score_maps needs equal, non-empty lists"
    return {name: float(np.mean([fn(p, g) for p, g in zip(preds, gts, strict=True)]))
            for name, fn in (("KLD", kld), ("SIM", sim), ("NSS", nss))}


def centred_gaussian(shape_hw: tuple[int, int], sigma_frac: float = 0.25) -> np.ndarray:
    """The centred-prior baseline: a Gaussian at the image centre, σ = sigma_frac · side."""
    h, w = shape_hw
    yy, xx = np.mgrid[0:h, 0:w]
    return np.exp(-(((xx - (w - 1) / 2) / (sigma_frac * w)) ** 2 +
                    ((yy - (h - 1) / 2) / (sigma_frac * h)) ** 2) / 2)
