"""Registering a known tool's mesh to an object candidate's points (issue 34), and the
task's functional region projected from the registered pose into the image.

The fit (Open3D): the candidate's points (its valid depth, camera frame) and points sampled
on the mesh, both voxel-downsampled to :data:`VOXEL_M` with normals; FPFH features; a
global fit by RANSAC over feature matches (:func:`global_fit`) from :data:`STARTS` seeds (and
up to :data:`EXTRA_STARTS` more, without the mutual filter, while the best matches well but
is not trusted), each refined
by point-to-plane ICP, the best kept (fitness minus free-space violation).
Neither sees all of the tool (the camera sees one side; the sensor has holes), so the fit is
scored from the candidate's side: ``fitness`` the share of its points within
:data:`INLIER_M` of the fitted mesh, ``rmse`` their distance. A fit is trusted at
``fitness ≥ TRUST_FITNESS`` (or, for a candidate that holds the tool and a neighbour, the
mesh's seen surface covered: :func:`mesh_coverage`), ``rmse ≤ TRUST_RMSE_M`` and, seen
from the camera, at most
``TRUST_FREE_SPACE`` of the mesh's facing surface in front of what the depth sees there
(the nearest surface within :data:`FREE_SPACE_WINDOW_PX` pixels: a real sensor's depth
edges are a pixel or two off; :func:`free_space_violation`), and, with the support plane,
at most ``TRUST_BELOW_PLANE`` of it sunk under the plane, and only when no turned pose
fits as well (:data:`AMBIGUITY_STEPS`: the camera sees what tells the poses apart; measured
on synthetic scenes
and on the one real capture of a meshed object that the project may tune on, real_adapt's
LM-O desk: ``benchmarks/registration.py``, docs/registration.md).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.geometry import transform_points
from gaafdex_core.objects.scene import SupportPlane

if TYPE_CHECKING:
    from gaafdex_core.known_tools import KnownTool

VOXEL_M = 0.005
INLIER_M = 0.008
TRUST_FITNESS = 0.6
TRUST_RMSE_M = 0.004
#: … or, below TRUST_FITNESS, when the mesh's seen surface is covered (a candidate that holds
#: the tool and a neighbour: the fit is right, the fitness low; :func:`mesh_coverage`)
TRUST_COVERAGE = 0.9
TRUST_SEEN = 0.5
TRUST_FREE_SPACE = 0.06
FREE_SPACE_M = 0.015
#: … what the depth sees at a mesh point: the nearest surface within this many pixels of it
FREE_SPACE_WINDOW_PX = 2
#: a fit with more than this share of the mesh under the support plane by PLANE_M …
TRUST_BELOW_PLANE = 0.05
PLANE_M = 0.015
RANSAC_ITERATIONS = 60_000
#: global fits from this many seeds, each refined, the best (fitness − free space) kept
STARTS = 3
#: … and up to this many more while the best matches well (fitness ≥ TRUST_FITNESS) but is
#: not trusted: on a partial view RANSAC often lands on the tool turned over
EXTRA_STARTS = 3
#: the extra starts match features without RANSAC's mutual filter (every nearest match, not
#: only the mutual ones): on a partial view the mutual matches of the right pose are few,
#: and the search that keeps only them lands on the tool turned over (docs/registration.md)
EXTRA_MUTUAL = False
MODEL_POINTS = 6000
#: a mesh's symmetries (:func:`symmetries`): turns by k × 360° / SYMMETRY_STEPS about its
#: principal axes that move its surface no farther than SYMMETRY_FACTOR × its sampling's own
#: spread (the YCB mustard bottle's half turn about its long axis: 1.5 against 1.3 mm; the
#: scissors' flip 2.3 against 0.8 mm, the mug's handle, the drill: none)
SYMMETRY_STEPS = 12
SYMMETRY_FACTOR = 2.0
#: a trusted fit is **ambiguous** when the mesh turned by k × 360° / AMBIGUITY_STEPS about
#: one of its principal axes (not a symmetry), refined by ICP, lands more than AMBIGUITY_DEG
#: from the fit (and its symmetric poses), passes the RMSE, free-space and plane checks and
#: matches within AMBIGUITY_MARGIN of its fitness: the camera does not see what tells the
#: poses apart (a mug's handle behind it, or a can taken for a mug), so the fit is not
#: trusted (``register_tool(ambiguity=False)``: the check off, as before 2026-12-25)
AMBIGUITY_STEPS = 6
AMBIGUITY_DEG = 20.0
AMBIGUITY_MARGIN = 0.05


@dataclass(frozen=True)
class Registration:
    """A known tool's fitted pose on a candidate and how well it fits."""

    tool: str  # the known tool's name
    T_camera_tool: np.ndarray  # 4×4
    fitness: float  # share of the candidate's points within INLIER_M of the mesh
    rmse_m: float  # their RMS distance
    free_space: float  # share of the mesh's camera-facing points the depth sees behind them
    below_plane: float  # share of the mesh's points under the support plane (0: no plane)
    trusted: bool
    seconds: float
    coverage: float  # share of the mesh's seen surface the candidate covers
    seen: float  # share of the mesh's facing surface the camera sees
    ambiguous: bool = False  # another pose fits as well (AMBIGUITY_STEPS): not trusted

    def to_json(self) -> dict[str, Any]:
        return {"tool": self.tool, "T_camera_tool": self.T_camera_tool.tolist(),
                "fitness": self.fitness, "rmse_m": self.rmse_m,
                "free_space_violation": self.free_space, "below_plane": self.below_plane,
                "coverage": self.coverage, "seen": self.seen, "ambiguous": self.ambiguous,
                "trusted": self.trusted}


def _cloud(points: np.ndarray, normals: np.ndarray | None = None) -> Any:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(normals)
    return pcd


def _prepared(pcd: Any, voxel: float) -> tuple[Any, Any]:
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    down = pcd.voxel_down_sample(voxel)
    if not down.has_normals():
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel,
                                                                   max_nn=30))
        down.orient_normals_towards_camera_location(np.zeros(3))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(  # type: ignore[call-arg]
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
    return down, fpfh


@functools.lru_cache(maxsize=16)
def _prepared_model(tool: KnownTool, seed: int) -> tuple[Any, Any]:
    """The mesh's sampled, downsampled cloud and its FPFH features, once per tool and seed
    (every candidate of every capture is fitted against the same)."""
    mp, mn = tool.surface(MODEL_POINTS, seed=seed)
    return _prepared(_cloud(mp, mn), VOXEL_M)


def candidate_points(capture: RGBDCapture, mask: np.ndarray) -> np.ndarray:
    """The candidate's valid-depth pixels back-projected (camera frame, metres)."""
    v, u = np.nonzero(mask & capture.valid_depth)
    z = capture.depth_m[v, u].astype(np.float64)
    k = capture.intrinsics
    return np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=1)


def global_fit(model: tuple[Any, Any], scene: tuple[Any, Any], voxel: float, seed: int,
               mutual: bool = True) -> np.ndarray:
    """RANSAC over FPFH matches (the mutual ones only, unless ``mutual`` is false; edge-length
    and distance checks): T_scene_model."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    dist = 1.5 * voxel
    result = reg.registration_ransac_based_on_feature_matching(
        model[0], scene[0], model[1], scene[1], mutual, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(RANSAC_ITERATIONS, 0.999))
    return np.asarray(result.transformation)


def score_fit(scene_pts: np.ndarray, model_pts: np.ndarray, T: np.ndarray
              ) -> tuple[float, float]:
    """(fitness, rmse) of the scene's points against the model moved by T."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(transform_points(T, model_pts)).query(scene_pts)
    inl = d <= INLIER_M
    return float(inl.mean()), float(np.sqrt((d[inl] ** 2).mean())) if inl.any() else np.inf


def _projected(capture: RGBDCapture, p: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame points (z > 0) projected: the pixels (u, v) inside the image, the points
    that fall there and the capture's measured depth there (NaN: none)."""
    k = capture.intrinsics
    u = np.round(p[:, 0] * k.fx / p[:, 2] + k.cx).astype(int)
    v = np.round(p[:, 1] * k.fy / p[:, 2] + k.cy).astype(int)
    ok = (u >= 0) & (u < capture.width) & (v >= 0) & (v < capture.height)
    u, v = u[ok], v[ok]
    return u, v, p[ok], capture.depth_m[v, u]


def nearest_depth(depth_m: np.ndarray, window_px: int) -> np.ndarray:
    """Per pixel, the nearest valid depth within ``window_px`` pixels (a square window); NaN
    where the pixel's own depth is invalid (a hole stays a hole)."""
    if window_px <= 0:
        return depth_m
    import cv2

    far = np.where(np.isfinite(depth_m), depth_m, np.inf).astype(np.float32)
    near = cv2.erode(far, np.ones((2 * window_px + 1,) * 2, np.uint8))
    return np.where(np.isfinite(depth_m), near, np.nan)


def free_space_violation(capture: RGBDCapture, T: np.ndarray, points: np.ndarray,
                         normals: np.ndarray, *, window_px: int = FREE_SPACE_WINDOW_PX,
                         nearest: np.ndarray | None = None) -> float:
    """The share of the moved mesh's camera-facing points (in the image, over valid depth)
    that lie in front of the measured surface by more than :data:`FREE_SPACE_M`: where the
    camera sees through the fitted tool, the fit is wrong (a small object matched to a part
    of the tool leaves the rest of the tool floating over the table). The measured surface
    at a point is the nearest within ``window_px`` pixels (:func:`nearest_depth`; 0: the
    pixel's own), so that a real sensor's edges — the depth a pixel or two off the colour's
    silhouette, mixed with the background's — do not count as seeing through the tool;
    ``nearest``, that map computed once for several fits."""
    p = transform_points(T, points)
    n = normals @ T[:3, :3].T
    facing = (np.einsum("ij,ij->i", n, -p) > 0) & (p[:, 2] > 0)
    u, v, kept, _ = _projected(capture, p[facing])
    z = kept[:, 2]
    if nearest is None:
        nearest = nearest_depth(capture.depth_m, window_px)
    d = nearest[v, u]
    seen = np.isfinite(d)
    if not seen.any():
        return 1.0
    return float((z[seen] < d[seen] - FREE_SPACE_M).mean())


def mesh_coverage(capture: RGBDCapture, T: np.ndarray, points: np.ndarray,
                  normals: np.ndarray, scene_pts: np.ndarray, *,
                  nearest: np.ndarray | None = None) -> tuple[float, float]:
    """The fit seen from the mesh's side: (coverage, seen). Of the moved mesh's camera-facing
    points in the image over valid depth, ``seen`` is the share not hidden more than
    :data:`FREE_SPACE_M` behind what the depth sees (``nearest``: :func:`nearest_depth`'s
    map) and ``coverage`` the share of those that have a candidate point within
    :data:`INLIER_M` — near 1 where the tool is fitted right even when the candidate holds
    another object too (its fitness, from the candidate's side, is then low)."""
    from scipy.spatial import cKDTree

    p = transform_points(T, points)
    n = normals @ T[:3, :3].T
    facing = (np.einsum("ij,ij->i", n, -p) > 0) & (p[:, 2] > 0)
    u, v, q, d = _projected(capture, p[facing])
    if nearest is not None:
        d = nearest[v, u]
    valid = np.isfinite(d)
    if not valid.any():
        return 0.0, 0.0
    shown = valid & (q[:, 2] <= d + FREE_SPACE_M)
    if not shown.any():
        return 0.0, 0.0
    dist, _ = cKDTree(scene_pts).query(q[shown])
    return float((dist <= INLIER_M).mean()), float(shown.sum() / valid.sum())


def register_tool(capture: RGBDCapture, mask: np.ndarray, tool: KnownTool, *,
                  plane: SupportPlane | None = None, seed: int = 0,
                  window_px: int = FREE_SPACE_WINDOW_PX,
                  free_space_max: float = TRUST_FREE_SPACE,
                  extra_starts: int = EXTRA_STARTS,
                  extra_mutual: bool = EXTRA_MUTUAL,
                  coverage_trust: bool = True, ambiguity: bool = True
                  ) -> Registration | None:
    """Fit ``tool``'s mesh to the candidate ``mask``'s points (module docstring; with the
    support ``plane``, a fit that sinks into it is not trusted; ``window_px``, the free-space
    check's window, :func:`free_space_violation`, and ``free_space_max`` its trust
    threshold; ``extra_starts``, :data:`EXTRA_STARTS`, and ``extra_mutual``,
    :data:`EXTRA_MUTUAL`; ``coverage_trust`` false: a fit below ``TRUST_FITNESS`` is never
    trusted, whatever its :func:`mesh_coverage`; ``ambiguity`` false: no check that another
    pose fits as well, :data:`AMBIGUITY_STEPS`); None where the candidate has too few points
    to fit."""
    import open3d as o3d

    t0 = time.perf_counter()
    pts = candidate_points(capture, mask)
    if len(pts) < 50:
        return None
    scene = _prepared(_cloud(pts), VOXEL_M)
    mp, mn = tool.surface(MODEL_POINTS, seed=seed)
    model = _prepared_model(tool, seed)
    if len(scene[0].points) < 10:
        return None
    scene_pts = np.asarray(scene[0].points)
    near = nearest_depth(capture.depth_m, window_px)

    def trusted(fitness: float, rmse: float, free: float, below: float) -> bool:
        return (fitness >= TRUST_FITNESS and rmse <= TRUST_RMSE_M and free <= free_space_max
                and below <= TRUST_BELOW_PLANE)

    def refined(T: np.ndarray) -> tuple[np.ndarray, float, float, float, float]:
        """ICP from T, and the fit's (fitness, rmse, free space, below the plane)."""
        icp = o3d.pipelines.registration.registration_icp(
            model[0], scene[0], 2 * VOXEL_M, T,
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=40))
        T = np.asarray(icp.transformation)
        fitness, rmse = score_fit(scene_pts, mp, T)
        free = free_space_violation(capture, T, mp, mn, nearest=near)
        below = 0.0 if plane is None else float(
            (plane.height(transform_points(T, mp)) < -PLANE_M).mean())
        return T, fitness, rmse, free, below

    best: tuple[float, np.ndarray, float, float, float, float] | None = None
    for start in range(STARTS + extra_starts):  # RANSAC from several seeds, ICP each
        if start >= STARTS and (best is None or best[2] < TRUST_FITNESS
                                or trusted(*best[2:])):
            break  # the extra starts only while a fit that matches well is not trusted
        T, fitness, rmse, free, below = refined(global_fit(
            model, scene, VOXEL_M, seed * (STARTS + extra_starts) + start,
            mutual=start < STARTS or extra_mutual))
        if best is None or fitness - free - below > best[0]:
            best = (fitness - free - below, T, fitness, rmse, free, below)
    assert best is not None
    _, T, fitness, rmse, free, below = best
    cover, seen = mesh_coverage(capture, T, mp, mn, pts, nearest=near)
    covered = (coverage_trust and cover >= TRUST_COVERAGE and seen >= TRUST_SEEN
               and trusted(TRUST_FITNESS, rmse, free, below))  # the other checks, passed
    ok = trusted(fitness, rmse, free, below) or covered
    ambiguous = ambiguity and ok and any(
        g >= fitness - AMBIGUITY_MARGIN and trusted(TRUST_FITNESS, *rest)
        for g, *rest in _turned_fits(tool, T, refined))
    return Registration(tool.name, T, fitness, rmse, free, below, ok and not ambiguous,
                        time.perf_counter() - t0, cover, seen, ambiguous)


Refined = Callable[[np.ndarray], tuple[np.ndarray, float, float, float, float]]


def _turned_fits(tool: KnownTool, T: np.ndarray, refined: Refined
                 ) -> Iterator[tuple[float, float, float, float]]:
    """The fits (fitness, rmse, free space, below the plane) refined from the mesh turned
    by k × 360° / :data:`AMBIGUITY_STEPS` about each principal axis, that end more than
    :data:`AMBIGUITY_DEG` from ``T`` at each of the mesh's symmetric poses."""
    centre, axes = principal_axes(tool)
    poses = [T @ S for S in symmetries(tool)]
    for axis in axes:
        for k in range(1, AMBIGUITY_STEPS):
            S = _turn(axis, 2 * np.pi * k / AMBIGUITY_STEPS, centre)
            if any(rotation_error_deg(T @ S, P) < AMBIGUITY_DEG for P in poses):
                continue  # a symmetry's turn: the same shape, the same fit
            T2, fitness, rmse, free, below = refined(T @ S)
            if all(rotation_error_deg(T2, P) > AMBIGUITY_DEG for P in poses):
                yield fitness, rmse, free, below


def rotation_error_deg(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """The angle of the rotation between two poses, degrees."""
    R = T_a[:3, :3].T @ T_b[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def _turn(axis: np.ndarray, angle: float, centre: np.ndarray) -> np.ndarray:
    """A 4×4 turn by ``angle`` about the unit ``axis`` through ``centre`` (Rodrigues)."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, centre - R @ centre
    return T


@functools.lru_cache(maxsize=16)
def principal_axes(tool: KnownTool) -> tuple[np.ndarray, np.ndarray]:
    """The centroid of the mesh's surface samples and its principal axes (3×3, one a row),
    tool frame."""
    pts, _ = tool.surface(MODEL_POINTS)
    centre = pts.mean(0)
    return centre, np.linalg.svd(pts - centre, full_matrices=False)[2]


@functools.lru_cache(maxsize=16)
def symmetries(tool: KnownTool) -> tuple[np.ndarray, ...]:
    """The identity and the turns (4×4, tool frame) by a multiple of 360° / SYMMETRY_STEPS
    about a principal axis of the mesh, through its centroid, that map its surface onto
    itself: the moved surface points lie on average within SYMMETRY_FACTOR × the distance
    between two samplings of the same surface. Where the shape cannot tell the poses apart
    (a squeeze bottle's front from its back), a fit lands on either, so the region is drawn
    at every one of them (:func:`region_heatmap`)."""
    from scipy.spatial import cKDTree

    pts, _ = tool.surface(MODEL_POINTS)
    tree = cKDTree(pts)
    noise = float(tree.query(tool.surface(MODEL_POINTS, seed=1)[0])[0].mean())
    centre, axes = principal_axes(tool)
    out = [np.eye(4)]
    for axis in axes:
        for k in range(1, SYMMETRY_STEPS):
            S = _turn(axis, 2 * np.pi * k / SYMMETRY_STEPS, centre)
            if tree.query(transform_points(S, pts))[0].mean() <= SYMMETRY_FACTOR * noise:
                out.append(S)
    return tuple(out)


def region_heatmap(capture: RGBDCapture, tool: KnownTool, task: str, T_camera_tool: np.ndarray,
                   *, tolerance_m: float = 0.01, seed: int = 0) -> np.ndarray:
    """The task's functional region of the registered mesh as an H×W heatmap in [0, 1]: the
    mesh's surface points within the region's radius of its anchor, moved by the pose (and
    by the pose after each of the mesh's :func:`symmetries`) and projected, kept where the
    capture's depth does not lie in front of them by more than ``tolerance_m`` (the visible
    surface), blurred; zeros where none is visible."""
    import cv2

    r = tool.regions[task]
    pts, _ = tool.surface(20_000, seed=seed)
    near = pts[np.linalg.norm(pts - r.anchor, axis=1) <= r.radius]
    cam = np.concatenate([transform_points(T_camera_tool @ S, near) for S in symmetries(tool)])
    u, v, kept, d = _projected(capture, cam[cam[:, 2] > 0])
    z = kept[:, 2]
    visible = ~np.isfinite(d) | (d >= z - tolerance_m)
    heat = np.zeros((capture.height, capture.width), np.float32)
    heat[v[visible], u[visible]] = 1.0
    if not heat.any():
        return heat
    blurred = cv2.GaussianBlur(heat, (0, 0), max(2.0, 0.004 * capture.width))
    return (blurred / blurred.max()).astype(np.float32)


def registered_labels(capture: RGBDCapture, tools: list[KnownTool]) -> list[Any]:
    """Labels for free: for each candidate of the capture with a trusted fit of a known tool
    (the best one), each of the tool's tasks as a :class:`~gaafdex_core.export.LabelledCrop`
    (the candidate's crop, the registered region's heatmap cut to it, the pair's gesture) —
    what ``gaafdex tools label`` exports for ``gaafdex train --corrections``. Tasks whose
    region is out of sight are left out."""
    from gaafdex_core.export import LabelledCrop
    from gaafdex_core.objects import crop_box, crop_image, crop_map, find_objects
    from gaafdex_core.taxonomy import gesture_for

    scene = find_objects(capture)
    out = []
    for obj in scene.objects:
        fits = [(k, f) for k in tools
                if (f := register_tool(capture, obj.mask, k, plane=scene.plane)) is not None
                and f.trusted]
        if not fits:
            continue
        known, fit = max(fits, key=lambda kf: kf[1].fitness)
        crop = crop_box(obj.box)
        image = crop_image(capture.color, crop)
        u0, v0, u1, v1 = obj.box
        for task in sorted(known.regions):
            heat = np.where(obj.mask, region_heatmap(capture, known, task, fit.T_camera_tool), 0)
            gesture = gesture_for(task, known.tool)
            if not heat.any() or gesture is None:
                continue
            out.append(LabelledCrop(
                f"{capture.capture_id}_{obj.id}", task, known.tool, gesture, image,
                crop_map(heat.astype(np.float32), crop), crop,
                (u0 - crop[0], v0 - crop[1], u1 - crop[0], v1 - crop[1]),
                source=f"{capture.source} (registered {known.name}, fitness "
                       f"{fit.fitness:.2f})", labelled_by="registration"))
    return out
