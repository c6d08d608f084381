"""The values of object finding: its parameters, the support plane, the candidates and a
capture's scene of them (with a drawing of it)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError

METHODS = ("hybrid", "dbscan", "components")
#: how the support plane is chosen among the planes found (:func:`find_support_plane`)
SUPPORTS = ("standing", "largest")


@dataclass(frozen=True)
class ObjectParams:
    """Settings of :func:`find_objects` (see the module docstring)."""

    method: str = "hybrid"
    voxel_m: float = 0.004
    plane_distance_rel: float = 0.02
    plane_distance_min_m: float = 0.004
    min_plane_fraction: float = 0.15
    max_planes: int = 3
    support: str = "standing"  # "largest": the largest plane (nearest to up with a pose)
    min_support_fraction: float = 0.02  # a smaller plane's share to compete as the support
    contact_m: float = 0.03  # an object stands on a plane: its lowest point this close
    max_height_m: float = 0.4
    object_sigmas: float = 3.0  # 0: objects above the plane's inlier distance; else k × noise
    eps_m: float = 0.012
    min_points: int = 8
    min_pixels: int = 200
    min_solidity: float = 0.8
    edge_rel: float = 0.01
    crease_deg: float = 25.0
    normal_scale_px: int = 3
    max_object_m: float = 0.3
    cut_every_cluster: bool = True  # False: only a cluster wider than max_object_m
    join_low_parts: bool = False  # a candidate takes the low part reaching out of it
    max_candidate_m: float = 0.6
    contained_fraction: float = 0.6
    max_points: int = 200_000  # the plane fit's sample after downsampling
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(None, "method", f"one of {', '.join(METHODS)}", self.method)
        if self.support not in SUPPORTS:
            raise InputError(None, "support", f"one of {', '.join(SUPPORTS)}", self.support)
        for name in ("voxel_m", "plane_distance_rel", "plane_distance_min_m", "max_height_m",
                     "eps_m", "edge_rel", "crease_deg", "min_solidity", "min_support_fraction",
                     "contact_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise InputError(None, name, "a positive number", value)
        sig = self.object_sigmas
        if isinstance(sig, bool) or not (isinstance(sig, int | float) and np.isfinite(sig)
                                         and sig >= 0):
            raise InputError(None, "object_sigmas", "a number ≥ 0 (0: off)", sig)
        for name in ("min_points", "min_pixels", "max_points", "normal_scale_px", "max_planes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise InputError(None, name, "a positive integer", value)


#: the defaults (one frozen value, shared)
DEFAULT_PARAMS = ObjectParams()


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """A non-empty mask's box (u0, v0, u1, v1) in pixels, end exclusive."""
    vs, us = np.nonzero(mask)
    return int(us.min()), int(vs.min()), int(us.max()) + 1, int(vs.max()) + 1


@dataclass(frozen=True, eq=False)
class SupportPlane:
    """The support surface: unit ``normal`` (camera frame, towards the camera) and offset
    ``d`` (n·p + d = 0 on the plane), its inlier pixels and the inlier distance used."""

    normal: np.ndarray
    d: float
    mask: np.ndarray  # H×W bool
    distance_m: float
    noise_m: float = 0.0  # the robust spread (1.4826 × MAD) of its inliers' heights

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height of camera-frame points above the plane (positive towards the
        camera)."""
        return points @ self.normal + self.d


@dataclass(frozen=True, eq=False)
class ObjectCandidate:
    """One object on the support surface: ``box`` (u0, v0, u1, v1) in pixels, end exclusive;
    ``mask`` H×W bool; ``centre`` and ``extent`` of its 3-D points (camera frame, metres; the
    extent along the plane's two in-plane principal axes and its height above the plane, or
    its own principal axes when there is no plane); ``n_points`` valid-depth pixels."""

    id: int
    box: tuple[int, int, int, int]
    mask: np.ndarray
    centre: np.ndarray
    extent: np.ndarray
    n_points: int

    @property
    def pixel_area(self) -> int:
        """Pixels in the mask."""
        return int(self.mask.sum())

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready summary (the mask as its pixel count; :func:`objects_json` adds
        nothing more, the mask is an image)."""
        return {"id": self.id, "box": list(self.box), "pixel_area": self.pixel_area,
                "n_points": self.n_points, "centre": [float(x) for x in self.centre],
                "extent": [float(x) for x in self.extent]}


@dataclass(frozen=True, eq=False)
class SceneObjects:
    """A capture's support plane (None when none was found) and object candidates, ids 0…n−1
    by decreasing pixel area."""

    plane: SupportPlane | None
    objects: list[ObjectCandidate]
    params: ObjectParams = field(default_factory=ObjectParams)

    def get(self, object_id: int, *, source: str | None = None) -> ObjectCandidate:
        """The candidate with this id, else an :class:`InputError` listing the ids."""
        for obj in self.objects:
            if obj.id == object_id:
                return obj
        ids = ", ".join(str(o.id) for o in self.objects) or "none: no object was found"
        raise InputError(source, "object", f"a candidate id ({ids})", object_id)

    def holding_most(self, heat: np.ndarray) -> ObjectCandidate | None:
        """The candidate whose mask holds most of an H×W heatmap (on a synthetic scene, with
        its GT: the tool, as an operator would choose it), None when none holds any (the
        first of equals)."""
        mass = [float(heat[o.mask].sum()) for o in self.objects]
        if not mass or max(mass) <= 0:
            return None
        return self.objects[int(np.argmax(mass))]

    def at_pixel(self, u: int, v: int) -> ObjectCandidate | None:
        """The candidate whose mask holds pixel (u, v), if any."""
        for obj in self.objects:
            h, w = obj.mask.shape
            if 0 <= v < h and 0 <= u < w and obj.mask[v, u]:
                return obj
        return None

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready summary."""
        plane = None if self.plane is None else {
            "normal": [float(x) for x in self.plane.normal], "d": float(self.plane.d),
            "inlier_pixels": int(self.plane.mask.sum()),
            "distance_m": float(self.plane.distance_m),
            "noise_m": float(self.plane.noise_m)}
        return {"plane": plane, "objects": [o.to_json() for o in self.objects],
                "params": asdict(self.params)}


def render_objects(capture: RGBDCapture, scene: SceneObjects) -> np.ndarray:
    """The capture's image with the support plane tinted and each candidate's mask, box and
    id drawn (H×W×3 uint8 RGB)."""
    img = capture.color.astype(np.float32)
    if scene.plane is not None:
        img[scene.plane.mask] = 0.6 * img[scene.plane.mask] + 0.4 * np.array([60, 60, 200])
    rng = np.random.default_rng(1)
    colours = rng.integers(64, 256, size=(max(1, len(scene.objects)), 3))
    for obj, c in zip(scene.objects, colours, strict=False):
        img[obj.mask] = 0.5 * img[obj.mask] + 0.5 * c
    out = np.clip(img, 0, 255).astype(np.uint8)
    scale = max(1, round(max(out.shape[:2]) / 640))
    for obj, c in zip(scene.objects, colours, strict=False):
        col = tuple(int(x) for x in c)
        u0, v0, u1, v1 = obj.box
        cv2.rectangle(out, (u0, v0), (u1 - 1, v1 - 1), col, 2 * scale)
        cv2.putText(out, str(obj.id), (u0 + 3 * scale, v0 + 18 * scale),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, (255, 255, 255), 3 * scale)
        cv2.putText(out, str(obj.id), (u0 + 3 * scale, v0 + 18 * scale),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, col, scale)
    return out
