"""A library of known tools (issue 34): the lab's own meshes — a scan, a CAD model, the YCB
models — each with a YAML naming the FAH tool and, per task, where on the mesh the
functional finger goes; ``--tools DIR [DIR …]`` reads every ``*.yaml`` of the folders,
``gaafdex tools check DIR [DIR …]`` checks them. ``benchmarks/scans/`` holds the scanned YCB
drill, ``data/tools/`` the light YCB mustard bottle, mug and scissors.

A tool's YAML (paths relative to it; the format of the scanned tools the generator renders,
:mod:`gaafdex_core.data.synth.scanned`, with the texture optional and the units named)::

    tool: drill                    # the FAH tool name
    mesh: drill.obj                # OBJ, PLY or STL (a texture is not needed)
    units: m                       # m, cm or mm (default m)
    colour: [0.9, 0.7, 0.1]        # optional: how the generator draws a mesh without texture
    regions:                       # one per task of the tool, in the mesh's own frame
      press: {anchor: [x, y, z], normal: [nx, ny, nz], radius: 0.012, finger: index}
      hold:  {anchor: [...], normal: [...], radius: 0.03, finger: index}

A region must touch the mesh: its anchor within its radius of the surface. The tool frame is
the mesh's, shifted to rest on z = 0 centred on the z axis, as the generator's
(:func:`~gaafdex_core.data.synth.scanned.tool_frame`), so a registered pose and a rendered
one are comparable.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.data.synth.scanned import UNITS, parse_region, tool_frame
from gaafdex_core.data.synth.shapes import FunctionalRegion
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import transform_points
from gaafdex_core.taxonomy import check_tool, tasks_for_tool

MESH_SUFFIXES = (".obj", ".ply", ".stl")
#: a mesh larger than this (its longest side, metres) is taken for wrong units
MAX_TOOL_M = 1.5
#: … and smaller than this
MIN_TOOL_M = 0.01


@dataclass(frozen=True, eq=False)
class KnownTool:
    """One known tool: its mesh in the tool frame (metres), its regions, where it was read."""

    name: str  # the YAML's stem: what the proposal names
    tool: str
    vertices: np.ndarray  # V×3
    triangles: np.ndarray  # F×3
    regions: dict[str, FunctionalRegion]
    source: Path

    @functools.lru_cache(maxsize=8)  # noqa: B019 (a tool lives as long as its library)
    def surface(self, count: int, *, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``count`` points uniformly on the surface and their outward normals (tool frame;
        computed once per count and seed: every candidate's fit reads the same)."""
        import open3d as o3d

        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(self.vertices),
                                      o3d.utility.Vector3iVector(self.triangles))
        m.compute_triangle_normals()
        o3d.utility.random.seed(seed)
        pcd = m.sample_points_uniformly(number_of_points=count, use_triangle_normal=True)
        return np.asarray(pcd.points), np.asarray(pcd.normals)


def read_mesh(path: Path, source: Path) -> tuple[np.ndarray, np.ndarray]:
    """A mesh file's vertices (its own units) and triangles; an :class:`InputError` naming
    ``source`` (the YAML that names it) for a wrong suffix, the file for an empty mesh."""
    import open3d as o3d

    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(source, "mesh", f"an {', '.join(MESH_SUFFIXES)} file", path.name)
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)  # a missing texture
    m = o3d.io.read_triangle_mesh(str(path))  # type: ignore[arg-type]
    v = np.asarray(m.vertices, dtype=np.float64)
    tri = np.asarray(m.triangles, dtype=np.int64)
    if len(tri) == 0 or len(v) < 3 or not np.isfinite(v).all():
        raise InputError(path, None, "a mesh with triangles and finite vertices",
                         f"{len(v)} vertices, {len(tri)} triangles")
    return v, tri


@lru_cache(maxsize=32)
def load_known_tool(yaml_path: str | Path) -> KnownTool:
    """Read one known tool's YAML and its mesh (module docstring); an :class:`InputError`
    names the file and the field of anything wrong."""
    import yaml

    source = Path(yaml_path)
    try:
        spec = yaml.safe_load(source.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise InputError(source, None, "a known tool's YAML", str(err).splitlines()[0]) \
            from None
    if not isinstance(spec, dict):
        raise InputError(source, None, "a YAML mapping", type(spec).__name__)
    tool = check_tool(str(spec.get("tool")), source=str(source))
    units = spec.get("units", "m")
    if not isinstance(units, str) or units not in UNITS:
        raise InputError(source, "units", f"one of {', '.join(UNITS)}", units)
    mesh_path = source.parent / str(spec.get("mesh", ""))
    if not spec.get("mesh") or not mesh_path.is_file():
        raise InputError(source, "mesh", "a mesh file beside the YAML", spec.get("mesh"))
    v, tri = read_mesh(mesh_path, source)
    scale = UNITS[units]
    side = float((v.max(0) - v.min(0)).max()) * scale
    if not MIN_TOOL_M <= side <= MAX_TOOL_M:
        raise InputError(source, "units", f"units that make the mesh a tool's size "
                         f"({MIN_TOOL_M}–{MAX_TOOL_M} m)", f"{units}: {side:.3g} m long")
    T_tool_mesh = tool_frame(v * scale)
    verts = transform_points(T_tool_mesh, v * scale)
    tasks = sorted(tasks_for_tool(tool))
    regions_in: Any = spec.get("regions")
    if not isinstance(regions_in, dict) or sorted(regions_in) != tasks:
        raise InputError(source, "regions", f"one region for each task of the {tool}: "
                         f"{', '.join(tasks)}", sorted(regions_in or {}))
    regions = {task: parse_region(r, task, source, T_tool_mesh, scale, "mesh")
               for task, r in regions_in.items()}
    out = KnownTool(source.stem, tool, verts, tri, regions, source)
    pts, _ = out.surface(4000)
    for task, r in regions.items():
        gap = float(np.linalg.norm(pts - r.anchor, axis=1).min())
        if gap > r.radius:
            raise InputError(source, f"regions.{task}.anchor", "a point within its radius of "
                             "the mesh's surface (mesh frame, the YAML's units)",
                             f"{gap / scale:.3g} {units} from it, radius "
                             f"{r.radius / scale:.3g}")
    return out


def load_tool_library(folders: str | Path | Sequence[str | Path]) -> list[KnownTool]:
    """Every ``*.yaml`` of one or more folders as a known tool (sorted by name within each
    folder; a folder without one, or two tools of one name, is an error)."""
    out: list[KnownTool] = []
    for folder in [folders] if isinstance(folders, str | Path) else list(folders):
        folder = Path(folder)
        if not folder.is_dir():
            raise InputError(folder, "--tools", "a folder of known tools (YAML + mesh)",
                             "no such folder")
        tools = [load_known_tool(p) for p in sorted(folder.glob("*.yaml"))]
        if not tools:
            raise InputError(folder, "--tools", "a folder with at least one <tool>.yaml",
                             "none")
        for t in tools:
            if any(o.name == t.name for o in out):
                raise InputError(t.source, "--tools", "one known tool of each name", t.name)
        out += tools
    return out
