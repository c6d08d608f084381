"""Triangle meshes with one albedo and an optional procedural texture, primitive shapes as
meshes (Open3D's constructors), and area-weighted samples of a mesh surface."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gaafdex_core.geometry import transform_points

TEXTURES = ("plain", "stripes", "checker", "speckle")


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
    photo: np.ndarray | None = None  # kind "photo": a grayscale photograph (H×W, 0…1)

    def pattern(self, p_frame: np.ndarray) -> np.ndarray:
        """Pattern values in [0, 1] at N×3 points given in the mesh's frame (a photograph:
        tiled over the frame's x–y plane, ``scale`` metres a pixel, darker is more)."""
        if self.kind == "photo" and self.photo is not None:
            # only x + z and y of the part-frame point are needed: two rows of the transform
            T = self.T_part_frame
            A = np.stack([T[0, :3] + T[2, :3], T[1, :3]]) / self.scale
            b = np.array([T[0, 3] + T[2, 3], T[1, 3]]) / self.scale
            xy = p_frame @ A.T
            xy += b
            xy = np.floor(xy, out=xy).astype(np.int64)
            h, w = self.photo.shape
            return 1.0 - np.take(self.photo, (xy[:, 1] % h) * w + xy[:, 0] % w)
        p = transform_points(self.T_part_frame, p_frame) / self.scale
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
    """A triangle mesh with one albedo: ``vertices`` V×3 metres, ``triangles`` F×3 int; a
    scanned mesh also has an ``image`` texture (H×W×3 uint8 RGB) and each triangle corner's
    texture coordinates ``uv`` (F×3×2, OBJ convention: v up), which multiply the albedo."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    rgb: tuple[float, ...]  # albedo r, g, b in [0, 1]
    texture: Texture | None = None
    uv: np.ndarray | None = None
    image: np.ndarray | None = None
    specular: tuple[float, float] = (0.0, 1.0)  # Blinn–Phong (strength, shininess)

    def transformed(self, T: np.ndarray) -> MeshPart:
        """The same part with its vertices mapped through the 4×4 transform ``T``."""
        v = transform_points(T, self.vertices)
        tex = self.texture
        if tex is not None:
            tex = Texture(tex.kind, tex.scale, tex.strength, tex.T_part_frame @ np.linalg.inv(T),
                          tex.photo)
        return MeshPart(self.name, v, self.triangles, self.rgb, tex, self.uv, self.image,
                        self.specular)

    def texels(self, triangle: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """The image texture's colours (N×3 in [0, 1]) at points given by their triangle
        and barycentric coordinates (N×2: the weights of the triangle's second and third
        corners), nearest texel."""
        assert self.uv is not None and self.image is not None
        uv = self.uv[triangle]
        w = np.stack([1.0 - bary[:, 0] - bary[:, 1], bary[:, 0], bary[:, 1]], axis=1)
        tc = np.einsum("nk,nkc->nc", w, uv)
        h, wid = self.image.shape[:2]
        x = np.clip(np.round(tc[:, 0] % 1.0 * (wid - 1)), 0, wid - 1).astype(np.int64)
        y = np.clip(np.round((1.0 - tc[:, 1] % 1.0) * (h - 1)), 0, h - 1).astype(np.int64)
        return self.image[y, x].astype(np.float64) / 255.0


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
