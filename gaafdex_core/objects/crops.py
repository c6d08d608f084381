"""The crops around an object that the model sees, and its maps pasted back into the image."""

from __future__ import annotations

import cv2
import numpy as np

from gaafdex_core.errors import InputError

#: How much of an object's size its crop adds on each side (:func:`crop_box`).
CROP_MARGIN = 0.15
#: The crops' width : height (:func:`crop_box`): square. 4 / 3 (the training images' 640 ×
#: 480, squashed to the square input as an object in such a crop would be) measured worse on
#: synthetic scenes (``benchmarks/crops.py``, docs/objects.md).
CROP_ASPECT = 1.0


def crop_box(box: tuple[int, int, int, int], margin: float = CROP_MARGIN,
             aspect: float = CROP_ASPECT) -> tuple[int, int, int, int]:
    """The crop (u0, v0, u1, v1; it may reach outside the image) centred on a box, of width :
    height ``aspect``, the smallest that holds the box with ``margin`` of the box's larger
    side (in the crop's aspect) added on each side."""
    if not (np.isfinite(aspect) and aspect > 0):
        raise InputError(None, "aspect", "a positive width : height", aspect)
    if not (np.isfinite(margin) and margin >= 0):
        raise InputError(None, "margin", "a non-negative fraction of the box", margin)
    u0, v0, u1, v1 = box
    h = round(max(v1 - v0, (u1 - u0) / aspect) * (1 + 2 * margin))
    w = round(h * aspect)
    cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
    a, b = round(cu - w / 2), round(cv - h / 2)
    return a, b, a + w, b + h


def crop_image(rgb: np.ndarray, crop: tuple[int, int, int, int]) -> np.ndarray:
    """The crop of an image; outside the image filled with the image's median colour."""
    u0, v0, u1, v1 = crop
    h, w = rgb.shape[:2]
    out = np.empty((v1 - v0, u1 - u0, 3), dtype=np.uint8)
    if u0 < 0 or v0 < 0 or u1 > w or v1 > h:  # the median only where it shows
        out[:] = np.median(rgb.reshape(-1, 3), axis=0).astype(np.uint8)
    a, b, c, d = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    out[b - v0:d - v0, a - u0:c - u0] = rgb[b:d, a:c]
    return out


def crop_map(heat: np.ndarray, crop: tuple[int, int, int, int]) -> np.ndarray:
    """The crop of an H×W map; outside the map zero (:func:`crop_image` for maps)."""
    u0, v0, u1, v1 = crop
    h, w = heat.shape
    out = np.zeros((v1 - v0, u1 - u0), dtype=np.float32)
    a, b, c, d = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    out[b - v0:d - v0, a - u0:c - u0] = heat[b:d, a:c]
    return out


def paste_map(crop_map: np.ndarray, crop: tuple[int, int, int, int], shape_hw: tuple[int, int]
              ) -> np.ndarray:
    """A map over a crop (any size) placed back into an H×W image of zeros."""
    u0, v0, u1, v1 = crop
    up = cv2.resize(crop_map.astype(np.float32), (u1 - u0, v1 - v0),
                    interpolation=cv2.INTER_LINEAR)
    h, w = shape_hw
    out = np.zeros((h, w), dtype=np.float32)
    a, b, c, d = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    out[b:d, a:c] = up[b - v0:d - v0, a - u0:c - u0]
    return out


def masked_heat(heat: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The heat inside ``mask``, renormalised to a maximum of 1 (the unmasked heat when the
    mask holds none of it)."""
    out = np.where(mask, heat, 0.0).astype(np.float32)
    peak = float(out.max())
    return out / peak if peak > 0 else heat
