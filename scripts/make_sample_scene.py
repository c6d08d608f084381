"""Render the bundled demo capture: a cup on a table before a far wall, with a hold heatmap.

Run from the repository root: ``python scripts/make_sample_scene.py``; it rewrites
``sample_scenes/cup_table/`` byte for byte (the render is deterministic).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture, save_capture, write_png
from gaafdex_core.render import MeshPart, look_at, primitive_mesh, render

OUT = Path(__file__).resolve().parents[1] / "sample_scenes" / "cup_table"


def part(name: str, kind: str, size: tuple[float, ...], xyz: tuple[float, float, float],
         rgb: tuple[float, float, float], R: np.ndarray | None = None) -> MeshPart:
    v, f = primitive_mesh(kind, size, resolution=48)
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if R is None else R
    T[:3, 3] = xyz
    return MeshPart(name, v, f, rgb).transformed(T)


def main() -> None:
    intr = CameraIntrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
    # World: z up, table top at z = 0, cup at the origin; a wall 1.2 m behind it.
    parts = [
        part("table", "box", (1.2, 0.8, 0.04), (0.0, 0.1, -0.02), (0.62, 0.47, 0.33)),
        part("wall", "box", (3.0, 0.05, 2.0), (0.0, 1.3, 0.6), (0.78, 0.80, 0.84)),
        part("cup_body", "cylinder", (0.04, 0.10), (0.0, 0.0, 0.05), (0.15, 0.35, 0.75)),
        part("cup_handle", "box", (0.012, 0.014, 0.06), (0.058, 0.0, 0.055),
             (0.15, 0.35, 0.75)),
        part("handle_top", "box", (0.024, 0.014, 0.012), (0.047, 0.0, 0.082),
             (0.15, 0.35, 0.75)),
        part("handle_bottom", "box", (0.024, 0.014, 0.012), (0.047, 0.0, 0.028),
             (0.15, 0.35, 0.75)),
    ]
    T_world_camera = look_at((0.12, -0.42, 0.30), (0.0, 0.0, 0.05))
    r = render(parts, intr, T_world_camera, light_dir_world=(0.4, 0.5, -1.0))
    # The functional region for "hold": the side of the cup body facing the camera.
    heat = np.zeros((intr.height, intr.width), np.float32)
    body = r.part == 2
    ys, xs = np.nonzero(body)
    cx, cy = xs.mean() - 6, ys.mean()
    yy, xx = np.mgrid[0:intr.height, 0:intr.width]
    heat = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * 14.0**2)).astype(np.float32)
    heat = cv2.GaussianBlur(heat * (body | (r.part == 1)), (0, 0), 3)
    heat /= heat.max()
    capture = RGBDCapture(r.color, r.depth_m, intr, T_world_camera, tool="cup",
                          tasks=("hold",), capture_id="cup_table")
    save_capture(capture, OUT)
    write_png(OUT / "heatmap_hold.png", np.round(heat * 255).astype(np.uint8))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
