"""Checked reads of the fields of a capture's metadata (numbers, sizes, matrices, image sizes):
each bad value is an :class:`InputError` naming the file and the field."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.errors import InputError


def number_field(obj: dict, key: str, source: Path, *, positive: bool = False) -> float:
    """``obj[key]`` as a finite float (positive if asked)."""
    if key not in obj:
        raise InputError(source, key, "a number", "the field is missing")
    value = obj[key]
    try:
        finite = not isinstance(value, bool) and isinstance(value, int | float) and \
            math.isfinite(value)
    except OverflowError:  # an integer of hundreds of digits
        finite = False
    if not finite:
        raise InputError(source, key, "a finite number", value)
    if positive and value <= 0:
        raise InputError(source, key, "a positive number", value)
    return float(value)


def integer_field(obj: dict, key: str, source: Path) -> int:
    """``obj[key]`` as a positive integer."""
    value = number_field(obj, key, source, positive=True)
    if value != int(value):
        raise InputError(source, key, "a positive integer", obj[key])
    return int(value)


def matrix_field(value: Any, shape: tuple[int, int], source: Path, key: str) -> np.ndarray:
    """A finite matrix of ``shape`` from nested or flat (row-major) numbers."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(source, key, f"a {shape[0]}×{shape[1]} numeric matrix", value) from None
    if array.size == shape[0] * shape[1]:
        array = array.reshape(shape)
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise InputError(source, key, f"a finite {shape[0]}×{shape[1]} matrix (row-major)", value)
    return array


def check_same_size(depth_path: Path, depth: np.ndarray, color: np.ndarray) -> None:
    """A depth map read from ``depth_path`` must have the colour image's size."""
    if depth.shape != color.shape[:2]:
        raise InputError(depth_path, "depth",
                         f"the colour image's size {color.shape[1]}×{color.shape[0]} (W×H)",
                         f"{depth.shape[1]}×{depth.shape[0]}")
