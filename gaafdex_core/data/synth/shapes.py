"""Tools as assemblies of primitives: named parts with analytic signed distances, and the
functional regions where a task's functional fingertip goes.

A tool's frame has z up with the table top at z = 0. Each part is a box, cylinder (axis z),
sphere or torus (axis z) with its pose ``T_tool_part``; the tool's signed distance is the
minimum over its parts (negative inside), which the data generator uses to keep the hand out
of the tool.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gaafdex_core.geometry import take_rows, transform_point, transform_points
from gaafdex_core.meshes import MeshPart, Texture, primitive_mesh


def rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """A rotation taking +z onto ``direction``."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, d)
    s, c = np.linalg.norm(v), float(np.dot(z, d))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * ((1 - c) / s**2)


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) · Ry(pitch) · Rx(roll), as in URDF."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass
class Part:
    """One primitive of a tool: ``size`` is box (sx, sy, sz), cylinder (radius, length),
    sphere (radius,) or torus (major radius, tube radius); ``T`` is ``T_tool_part``.
    """

    name: str
    kind: str
    size: tuple[float, ...]
    T: np.ndarray
    rgb: tuple[float, ...]  # albedo r, g, b in [0, 1]
    texture: str = "plain"
    texture_scale: float = 0.01
    texture_strength: float = 0.3

    def sdf(self, points_tool: np.ndarray) -> np.ndarray:
        """Signed distance (metres, negative inside) of N×3 tool-frame points."""
        T_inv = np.linalg.inv(self.T)
        p = transform_points(T_inv, points_tool)
        if self.kind == "box":
            q = np.abs(p) - np.asarray(self.size) / 2
            return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
        if self.kind == "cylinder":
            radius, length = self.size
            d = np.stack([np.linalg.norm(p[:, :2], axis=1) - radius,
                          np.abs(p[:, 2]) - length / 2], axis=1)
            return np.minimum(d.max(axis=1), 0) + np.linalg.norm(np.maximum(d, 0), axis=1)
        if self.kind == "sphere":
            return np.linalg.norm(p, axis=1) - self.size[0]
        if self.kind == "torus":
            major, minor = self.size
            q = np.stack([np.linalg.norm(p[:, :2], axis=1) - major, p[:, 2]], axis=1)
            return np.linalg.norm(q, axis=1) - minor
        raise ValueError(f"unknown part kind {self.kind!r}")

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Centre (tool frame) and radius of a sphere that holds the part."""
        if self.kind == "box":
            radius = float(np.linalg.norm(self.size) / 2)
        elif self.kind == "cylinder":
            radius = float(np.hypot(self.size[0], self.size[1] / 2))
        elif self.kind == "torus":
            radius = float(self.size[0] + self.size[1])
        else:
            radius = float(self.size[0])
        return self.T[:3, 3], radius

    def mesh(self) -> MeshPart:
        """The part as a triangle mesh in the tool frame, with its texture."""
        v, f = primitive_mesh(self.kind, self.size, resolution=40)
        tex = Texture(self.texture, self.texture_scale, self.texture_strength)
        return MeshPart(self.name, v, f, self.rgb, tex).transformed(self.T)

    def surface_point(self, local: tuple[float, float, float]) -> np.ndarray:
        """A point given in the part's own frame, in the tool frame."""
        return transform_point(self.T, np.asarray(local, dtype=np.float64))

    def direction(self, local: tuple[float, float, float]) -> np.ndarray:
        """A unit direction given in the part's own frame, in the tool frame."""
        d = self.T[:3, :3] @ np.asarray(local, dtype=np.float64)
        return d / np.linalg.norm(d)


@dataclass
class FunctionalRegion:
    """Where a task's functional fingertip goes: points of ``part`` within ``radius`` of
    ``anchor`` (tool frame), whose outward normal there is ``normal``; and which finger.
    """

    part: str
    anchor: np.ndarray
    normal: np.ndarray
    radius: float
    finger: str


@dataclass
class Tool:
    """A procedural tool: its FAH name, parts, and a functional region per task."""

    name: str
    parts: list[Part]
    regions: dict[str, FunctionalRegion]
    meta: dict[str, float] = field(default_factory=dict)

    def part_index(self, name: str) -> int:
        """Index of a part by name."""
        return [p.name for p in self.parts].index(name)

    def sdf(self, points_tool: np.ndarray) -> np.ndarray:
        """Signed distance to the whole tool (the union of its parts)."""
        return np.min(np.stack([p.sdf(points_tool) for p in self.parts]), axis=0)

    def penetration(self, points_tool: np.ndarray) -> np.ndarray:
        """How deep each of N×3 points lies inside the tool (metres, 0 outside).

        Parts are skipped for points outside their bounding spheres, which keeps this fast
        for the many hand points that are nowhere near a small part.
        """
        depth = np.zeros(len(points_tool))
        for part in self.parts:
            centre, radius = part.bounding_sphere()
            diff = points_tool - centre
            near = np.flatnonzero(np.einsum("ij,ij->i", diff, diff) < radius * radius)
            if near.size:
                depth[near] = np.maximum(depth[near],
                                         -part.sdf(np.take(points_tool, near, axis=0)))
        return depth

    def meshes(self, T_world_tool: np.ndarray) -> list[MeshPart]:
        """Every part as a mesh in the world frame."""
        return [p.mesh().transformed(T_world_tool) for p in self.parts]

    def region_mask(self, task: str, part_ids: np.ndarray, points_world: np.ndarray,
                    T_world_tool: np.ndarray, first_part: int = 0) -> np.ndarray:
        """H×W bool: rendered pixels on ``task``'s functional region.

        ``part_ids`` and ``points_world`` come from a render in which this tool's parts start
        at index ``first_part``.
        """
        region = self.regions[task]
        on_part = part_ids == first_part + self.part_index(region.part)
        anchor_world = transform_point(T_world_tool, region.anchor)
        points = np.nan_to_num(take_rows(points_world, on_part), nan=1e3)
        dist = np.linalg.norm(points - anchor_world, axis=-1)
        on_part[on_part] = dist <= region.radius
        return on_part

    def bounding_radius(self) -> tuple[np.ndarray, float]:
        """Centre (tool frame) and radius of a sphere holding every part's vertices."""
        v = np.concatenate([p.mesh().vertices for p in self.parts])
        lo, hi = v.min(axis=0), v.max(axis=0)
        centre = (lo + hi) / 2
        return centre, float(np.linalg.norm(v - centre, axis=1).max())
