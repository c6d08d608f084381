"""Scanned tools: a textured OBJ (its MTL and texture image beside it) and a small YAML that
names the FAH tool and its functional region per task become a tool the generator renders.

The YAML (paths relative to it)::

    tool: drill                     # the FAH tool name
    mesh: drill.obj                 # a textured OBJ, metres (``scale`` otherwise)
    scale: 1.0                      # optional (or ``units``: m, cm or mm)
    colour: [0.9, 0.7, 0.1]         # optional: the albedo of a mesh without a texture
    fraction: 0.5                   # optional: the share of this tool's images drawn from it
    regions:                        # one per task of the tool, in the mesh's own frame
      press: {anchor: [x, y, z], normal: [nx, ny, nz], radius: 0.012, finger: index}
      hold:  {anchor: [...], normal: [...], radius: 0.03, finger: index}

A mesh without a texture (the light YCB meshes of the tool library, ``data/tools/``) is drawn
in its ``colour`` (default a mid grey). The tool frame is the mesh's, shifted so that the
mesh rests on z = 0 centred on the z axis (so the mesh's z must be up). The hand is kept
out of it by its signed distance (Open3D's ``RaycastingScene`` on the mesh with coincident
vertices merged).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.data.synth.shapes import FunctionalRegion, Part, Tool
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import pose, transform_points
from gaafdex_core.hand.model import FINGERS
from gaafdex_core.meshes import MeshPart
from gaafdex_core.taxonomy import check_tool, tasks_for_tool

#: a mesh's units (``units:``), metres per unit
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: the albedo of a mesh without a texture when its YAML names no ``colour``
UNTEXTURED_RGB = (0.64, 0.64, 0.64)


@dataclass(eq=False)
class ScannedPart(Part):
    """A tool part that is a scanned mesh (tool frame), with its signed distance."""

    scan: MeshPart | None = None
    _scene: Any = field(default=None, repr=False)

    def mesh(self) -> MeshPart:
        assert self.scan is not None
        return self.scan

    def sdf(self, points_tool: np.ndarray) -> np.ndarray:
        import open3d as o3d

        if self._scene is None:
            assert self.scan is not None
            m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(self.scan.vertices),
                                          o3d.utility.Vector3iVector(self.scan.triangles))
            m = m.merge_close_vertices(1e-6)
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
            self._scene = scene
        q = o3d.core.Tensor.from_numpy(np.ascontiguousarray(points_tool, np.float32)
                                       .reshape(-1, 3))
        return self._scene.compute_signed_distance(q).numpy().astype(np.float64)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        assert self.scan is not None
        v = self.scan.vertices
        centre = (v.min(0) + v.max(0)) / 2
        return centre, float(np.linalg.norm(v - centre, axis=1).max())


@dataclass(frozen=True, eq=False)
class ScanSpec:
    """A scanned tool as read from its YAML: the mesh in the tool frame, the regions."""

    tool: str
    mesh: MeshPart
    regions: dict[str, FunctionalRegion]
    fraction: float
    source: Path

    def make(self) -> Tool:
        """The scanned tool (every sample is the same instance)."""
        part = ScannedPart("scan", "mesh", (), np.eye(4), self.mesh.rgb, scan=self.mesh)
        return Tool(self.tool, [part], dict(self.regions), {"scanned": 1.0})


def _vector(obj: Any, key: str, source: Path, where: str) -> np.ndarray:
    try:
        v = np.asarray(obj[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise InputError(source, f"{where}.{key}", "three numbers",
                         obj.get(key) if isinstance(obj, dict) else obj) from None
    if v.shape != (3,) or not np.isfinite(v).all():
        raise InputError(source, f"{where}.{key}", "three finite numbers", obj[key])
    return v


def tool_frame(vertices: np.ndarray) -> np.ndarray:
    """T_tool_mesh: the mesh (metres) shifted to rest on z = 0, centred on the z axis."""
    lo, hi = vertices.min(0), vertices.max(0)
    return pose(None, (-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]))


def parse_region(r: Any, task: str, source: Path, T_tool_mesh: np.ndarray, scale: float,
                 part: str) -> FunctionalRegion:
    """One task's region of a tool YAML (anchor and radius in the mesh's units, the anchor
    in its frame) as a :class:`FunctionalRegion` of ``part`` in the tool frame, metres."""
    where = f"regions.{task}"
    if not isinstance(r, dict):
        raise InputError(source, where, "a mapping", r)
    anchor = transform_points(T_tool_mesh, _vector(r, "anchor", source, where)[None] *
                              scale)[0]
    normal = _vector(r, "normal", source, where)
    if not np.linalg.norm(normal) > 0:
        raise InputError(source, f"{where}.normal", "a non-zero vector", r["normal"])
    radius = r.get("radius")
    if isinstance(radius, bool) or not isinstance(radius, int | float) or not radius > 0:
        raise InputError(source, f"{where}.radius", "a positive number (the mesh's units)",
                         radius)
    finger = r.get("finger")
    if finger not in FINGERS:
        raise InputError(source, f"{where}.finger", f"one of {', '.join(FINGERS)}", finger)
    return FunctionalRegion(part, anchor, normal / np.linalg.norm(normal),
                            float(radius) * scale, str(finger))


@lru_cache(maxsize=8)
def load_scan(yaml_path: str | Path) -> ScanSpec:
    """Read a scanned tool's YAML and its textured OBJ (module docstring)."""
    import open3d as o3d
    import yaml

    source = Path(yaml_path)
    try:
        spec = yaml.safe_load(source.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise InputError(source, None, "a scanned tool's YAML", str(err).splitlines()[0]) \
            from None
    if not isinstance(spec, dict):
        raise InputError(source, None, "a YAML mapping", type(spec).__name__)
    tool = check_tool(str(spec.get("tool")), source=str(source))
    tasks = sorted(tasks_for_tool(tool))
    mesh_path = source.parent / str(spec.get("mesh", ""))
    if not spec.get("mesh") or not mesh_path.is_file():
        raise InputError(source, "mesh", "a textured OBJ file beside the YAML",
                         spec.get("mesh"))
    units = spec.get("units")
    if units is not None and (not isinstance(units, str) or units not in UNITS):
        raise InputError(source, "units", f"one of {', '.join(UNITS)}", units)
    scale = UNITS[units] if units is not None else float(spec.get("scale", 1.0))
    fraction = float(spec.get("fraction", 0.5))
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(source, "scale", "a positive number", spec.get("scale"))
    if not 0 < fraction <= 1:
        raise InputError(source, "fraction", "a share in (0, 1]", spec.get("fraction"))
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)  # a missing texture
    m = o3d.io.read_triangle_mesh(str(mesh_path), True)  # type: ignore[arg-type]
    uv = np.asarray(m.triangle_uvs, dtype=np.float64)
    tri = np.asarray(m.triangles, dtype=np.int64)
    if len(tri) == 0:
        raise InputError(mesh_path, None, "an OBJ with triangles", "none read")
    v = np.asarray(m.vertices, dtype=np.float64) * scale
    T_tool_mesh = tool_frame(v)
    textures = [t for t in (np.asarray(t) for t in m.textures) if t.ndim == 3]
    if not textures:  # none, or its image missing: drawn in one colour
        colour = spec.get("colour", UNTEXTURED_RGB)
        try:
            rgb = tuple(float(c) for c in colour)
        except (TypeError, ValueError):
            rgb = ()
        if len(rgb) != 3 or not all(0 <= c <= 1 for c in rgb):
            raise InputError(source, "colour", "three numbers in [0, 1]", colour)
        mesh = MeshPart("scan", transform_points(T_tool_mesh, v), tri, rgb)
    elif len(textures) != 1 or uv.shape != (3 * len(tri), 2):
        raise InputError(mesh_path, "map_Kd", "one texture image and texture coordinates "
                         "for every triangle corner", f"{len(textures)} textures")
    else:
        mesh = MeshPart("scan", transform_points(T_tool_mesh, v), tri, (1.0, 1.0, 1.0),
                        uv=uv.reshape(-1, 3, 2),
                        image=textures[0][..., :3].copy())
    regions_in = spec.get("regions")
    if not isinstance(regions_in, dict) or sorted(regions_in) != tasks:
        raise InputError(source, "regions", f"one region for each task of the {tool}: "
                         f"{', '.join(tasks)}", sorted(regions_in or {}))
    regions = {task: parse_region(r, task, source, T_tool_mesh, scale, "scan")
               for task, r in regions_in.items()}
    return ScanSpec(tool, mesh, regions, fraction, source)
