"""A CPU renderer for triangle meshes: Open3D's RaycastingScene, Lambert + ambient shading.

No GPU and no Vulkan: one ray per pixel through an OpenCV pinhole camera gives colour (per-part
albedo, shaded), depth in metres (NaN where nothing is hit) and a part-index mask. Also the
hand's URDF primitives as triangle meshes, posed by forward kinematics, and the one way this
project draws a heatmap over colours (:func:`blend_heat`: images, previews, point clouds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from gaafdex_core.capture import CameraIntrinsics
from gaafdex_core.errors import InputError
from gaafdex_core.hand.model import InspireHand

TEXTURES = ("plain", "stripes", "checker", "speckle")


COLOR_MODES = ("RGB", "Heatmap over RGB", "Heatmap only")


def heat_colormap(values: np.ndarray) -> np.ndarray:
    """Heat values in [0, 1] (any shape) as uint8 RGB (OpenCV's JET: blue → red)."""
    import cv2

    v = np.round(np.clip(np.nan_to_num(values), 0, 1) * 255).astype(np.uint8)
    return cv2.applyColorMap(v.reshape(-1, 1), cv2.COLORMAP_JET)[:, 0, ::-1].reshape(
        (*np.shape(values), 3))


def blend_heat(rgb: np.ndarray, heat: np.ndarray, mode: str, opacity: float) -> np.ndarray:
    """Colours (N×3 or H×W×3 uint8) in a colour mode of :data:`COLOR_MODES`; ``heat`` has
    the leading shape of ``rgb``. Over RGB, each colour mixes in the heat colour by
    ``opacity × heat`` so cold regions keep their own colour."""
    if mode not in COLOR_MODES:
        raise InputError(None, "colour mode", f"one of {', '.join(COLOR_MODES)}", mode)
    if mode == "RGB":
        return rgb
    hc = heat_colormap(heat).astype(np.float32)
    if mode == "Heatmap only":
        return hc.astype(np.uint8)
    a = (float(np.clip(opacity, 0, 1)) * np.clip(heat, 0, 1))[..., None]
    return np.round(rgb.astype(np.float32) * (1 - a) + hc * a).astype(np.uint8)


@dataclass(frozen=True)
class Texture:
    """A procedural texture: albedo × (1 − strength · pattern(p / scale)), where p is the hit
    point in the part's own frame (``T_part_frame`` maps the mesh's frame into it), so the
    pattern sticks to the part as it moves.
    """

    kind: str = "plain"
    scale: float = 0.01
    strength: float = 0.3
    T_part_frame: np.ndarray = field(default_factory=lambda: np.eye(4))

    def pattern(self, p_frame: np.ndarray) -> np.ndarray:
        """Pattern values in [0, 1] at N×3 points given in the mesh's frame."""
        p = (p_frame @ self.T_part_frame[:3, :3].T + self.T_part_frame[:3, 3]) / self.scale
        if self.kind == "stripes":
            return 0.5 + 0.5 * np.sin(2 * np.pi * p[:, 0])
        if self.kind == "checker":
            return (np.floor(p).astype(np.int64).sum(axis=1) % 2).astype(np.float64)
        if self.kind == "speckle":
            cell = np.floor(p * 2).astype(np.int64)
            h = (cell[:, 0] * 73856093) ^ (cell[:, 1] * 19349663) ^ (cell[:, 2] * 83492791)
            return ((h % 1009) / 1008.0) ** 2
        return np.zeros(len(p))


@dataclass
class MeshPart:
    """A triangle mesh with one albedo: ``vertices`` V×3 metres, ``triangles`` F×3 int."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    rgb: tuple[float, float, float]
    texture: Texture | None = None

    def transformed(self, T: np.ndarray) -> MeshPart:
        """The same part with its vertices mapped through the 4×4 transform ``T``."""
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        tex = self.texture
        if tex is not None:
            tex = Texture(tex.kind, tex.scale, tex.strength, tex.T_part_frame @ np.linalg.inv(T))
        return MeshPart(self.name, v, self.triangles, self.rgb, tex)


@dataclass
class Render:
    """What one render returns: ``color`` H×W×3 uint8, ``depth_m`` H×W float32 (NaN = miss),
    ``part`` H×W int32 (index into the parts, −1 = background), ``normal`` H×W×3 (camera),
    ``points_world`` H×W×3 hit points (NaN = miss).
    """

    color: np.ndarray
    depth_m: np.ndarray
    part: np.ndarray
    normal: np.ndarray
    points_world: np.ndarray


def primitive_mesh(kind: str, size: Sequence[float], *, resolution: int = 20
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a primitive centred at its origin (cylinder, torus along z)."""
    import open3d as o3d

    if kind == "box":
        sx, sy, sz = size
        mesh = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
        mesh.translate((-sx / 2, -sy / 2, -sz / 2))
    elif kind == "cylinder":
        radius, length = size
        mesh = o3d.geometry.TriangleMesh.create_cylinder(radius, length, resolution=resolution)
    elif kind == "sphere":
        mesh = o3d.geometry.TriangleMesh.create_sphere(size[0], resolution=resolution // 2)
    elif kind == "torus":
        major, minor = size
        mesh = o3d.geometry.TriangleMesh.create_torus(major, minor, radial_resolution=2 *
                                                      resolution, tubular_resolution=resolution
                                                      // 2)
    else:
        raise ValueError(f"primitive kind should be box, cylinder, sphere or torus, got {kind!r}")
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def hand_parts(hand: InspireHand, joints: Mapping[str, float],
               T_frame_hand: np.ndarray | None = None) -> list[MeshPart]:
    """The hand's primitive visuals as meshes posed at ``joints`` (mesh visuals are skipped)."""
    poses = hand.link_poses(joints)
    T0 = np.eye(4) if T_frame_hand is None else T_frame_hand
    parts = []
    for vis in hand.visuals():
        if vis.kind == "mesh":
            continue
        v, f = primitive_mesh(vis.kind, vis.size)
        T = T0 @ poses[vis.link] @ vis.origin
        parts.append(MeshPart(vis.link, v, f, vis.rgba[:3]).transformed(T))
    return parts


def surface_samples(parts: Sequence[MeshPart], count: int, *, seed: int = 0) -> np.ndarray:
    """About ``count`` points spread over the parts' surfaces by area (deterministic)."""
    tris = np.concatenate([p.vertices[p.triangles] for p in parts])  # F×3×3
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]),
                                axis=1)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(tris), size=count, p=area / area.sum())
    a, b = rng.uniform(size=(2, count))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tris[pick]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def look_at(eye: Sequence[float], target: Sequence[float],
            up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_camera`` of an OpenCV camera at ``eye`` looking at ``target`` (z forward,
    y down, with ``up`` pointing up in the image).
    """
    eye, target, up = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


@lru_cache(maxsize=8)
def _unit_rays_camera(intrinsics: CameraIntrinsics) -> np.ndarray:
    u, v = np.meshgrid(np.arange(intrinsics.width, dtype=np.float64),
                       np.arange(intrinsics.height, dtype=np.float64))
    d = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                  np.ones_like(u)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d.flags.writeable = False
    return d


def camera_rays(intrinsics: CameraIntrinsics, T_world_camera: np.ndarray) -> np.ndarray:
    """H×W×6 float32 rays (origin, unit direction) in the world frame, one per pixel centre."""
    d = _unit_rays_camera(intrinsics)
    d_world = d @ T_world_camera[:3, :3].T
    origin = np.broadcast_to(T_world_camera[:3, 3], d_world.shape)
    return np.concatenate([origin, d_world], axis=-1).astype(np.float32)


def render(parts: Sequence[MeshPart], intrinsics: CameraIntrinsics, T_world_camera: np.ndarray,
           *, light_dir_world: Sequence[float] | None = None, ambient: float = 0.35,
           background: Sequence[int] = (255, 255, 255)) -> Render:
    """Ray-cast ``parts`` (world frame) through the camera and shade them.

    Lambert shading with a directional light (default: from the camera, a little above) plus
    ``ambient``; both faces of a triangle are lit.
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for p in parts:
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(p.vertices, np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(p.triangles, np.uint32)))
    rays = camera_rays(intrinsics, T_world_camera)
    hits = scene.cast_rays(o3d.core.Tensor(rays))
    t_hit = hits["t_hit"].numpy()
    geom = hits["geometry_ids"].numpy().astype(np.int64)
    hit = np.isfinite(t_hit)
    part = np.where(hit, geom, -1).astype(np.int32)
    normal_world = hits["primitive_normals"].numpy()
    R_cw = T_world_camera[:3, :3].T
    normal_cam = normal_world @ R_cw.T
    # depth along the optical axis, not along the ray
    z_dir = rays[..., 3:] @ T_world_camera[:3, 2]
    depth = np.where(hit, t_hit * z_dir, np.nan).astype(np.float32)
    if light_dir_world is None:
        light = T_world_camera[:3, :3] @ np.array([0.3, -0.6, -1.0])  # towards the light
    else:
        light = -np.asarray(light_dir_world, dtype=np.float64)
    light = light / np.linalg.norm(light)
    lambert = np.abs(normal_world @ light)
    albedo = np.array([p.rgb for p in parts] + [(0.0, 0.0, 0.0)], dtype=np.float64)
    shade = np.clip(ambient + (1.0 - ambient) * lambert, 0.0, 1.0)[..., None]
    rgb = albedo[np.where(hit, geom, len(parts))] * shade * 255.0
    points = np.where(hit[..., None], rays[..., :3] + rays[..., 3:] * t_hit[..., None], np.nan)
    for i, p in enumerate(parts):
        if p.texture is None or p.texture.kind == "plain":
            continue
        sel = part == i
        if sel.any():
            rgb[sel] *= (1.0 - p.texture.strength * p.texture.pattern(points[sel]))[:, None]
    color = np.where(hit[..., None], rgb, np.asarray(background, dtype=np.float64))
    return Render(np.clip(np.round(color), 0, 255).astype(np.uint8), depth, part,
                  np.where(hit[..., None], normal_cam, 0.0).astype(np.float32),
                  points.astype(np.float32))


def gesture_contact_sheet(hand: InspireHand, gestures: Sequence, *, tile: int = 240,
                          columns: int = 5) -> np.ndarray:
    """One image of every gesture (id, name, functional finger), each seen from two sides.

    ``gestures`` are :class:`gaafdex_core.hand.Gesture` values. Returns H×W×3 uint8 RGB.
    """
    import cv2

    intr = CameraIntrinsics(tile, tile, tile * 1.55, tile * 1.55, tile / 2, tile / 2)
    target = np.array([-0.03, -0.105, -0.005])
    views = [look_at(target + np.array([-0.34, 0.10, -0.20]), target, up=(0, -1, 0)),
             look_at(target + np.array([0.05, 0.16, -0.34]), target, up=(-1, 0, 0))]
    rows = (len(gestures) + columns - 1) // columns
    label_h = 34
    sheet = np.full((rows * (tile + label_h), columns * 2 * tile // 1, 3), 255, np.uint8)
    tip_rgb = {"thumb": (230, 51, 51), "index": (51, 191, 77), "middle": (51, 102, 230),
               "ring": (26, 204, 217), "pinky": (242, 191, 51)}
    for k, g in enumerate(gestures):
        r, c = divmod(k, columns)
        y0, x0 = r * (tile + label_h), c * 2 * tile
        parts = hand_parts(hand, g.joints)
        for j, view in enumerate(views):
            img = render(parts, intr, view, background=(246, 246, 248)).color
            sheet[y0 + label_h:y0 + label_h + tile, x0 + j * tile:x0 + (j + 1) * tile] = img
        cv2.rectangle(sheet, (x0, y0), (x0 + 2 * tile - 1, y0 + label_h + tile - 1),
                      (200, 200, 205), 1)
        cv2.putText(sheet, f"{g.id}: {g.name}", (x0 + 6, y0 + 15), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (20, 20, 20), 1, cv2.LINE_AA)
        cv2.putText(sheet, f"functional: {g.functional_finger}", (x0 + 6, y0 + 30),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, tip_rgb[g.functional_finger], 1, cv2.LINE_AA)
    return sheet


def proposal_overlay(capture, heatmap: np.ndarray, proposal, hand: InspireHand,
                     *, alpha: float = 0.45) -> np.ndarray:
    """The capture's image with the heatmap, the contact and the posed hand drawn over it.

    The hand is rendered from the capture's camera and kept only where it is nearer than the
    measured depth, so the tool hides the parts of the hand behind it.
    """
    import cv2

    out = blend_heat(capture.color, heatmap, "Heatmap over RGB", alpha).copy()
    T_world_hand = np.asarray(proposal.T_world_hand)
    parts = hand_parts(hand, proposal.joints, T_world_hand)
    r = render(parts, capture.intrinsics, capture.T_world_camera)
    scene_depth = np.nan_to_num(capture.depth_m, nan=np.inf)
    visible = np.isfinite(r.depth_m) & (r.depth_m < scene_depth + 0.003)
    out[visible] = (0.25 * out[visible] + 0.75 * r.color[visible]).astype(np.uint8)
    u, v = proposal.contact_pixel
    cv2.circle(out, (int(u), int(v)), 6, (255, 255, 255), 2, cv2.LINE_AA)
    cv2.circle(out, (int(u), int(v)), 2, (255, 0, 255), -1, cv2.LINE_AA)
    return out
