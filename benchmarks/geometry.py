"""Benchmark: capture load, back-projection (numpy vs Open3D) and one propose call.

Run ``python benchmarks/geometry.py`` from the repository root; it prints a table of median
times over repeated runs (other processes share the cores, so medians, not means).
Targets on the 2-core dev machine: back-projection at 640×480 within 10 ms, propose within
5 ms (process start excluded).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import open3d as o3d
from timing import median_ms  # benchmarks/timing.py

from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.capture import CameraIntrinsics, RGBDCapture, load_capture_folder, save_capture
from gaafdex_core.geometry import point_cloud
from gaafdex_core.grasp import propose_grasp
from gaafdex_core.hand import load_hand
from gaafdex_core.io import read_heatmap


def synthetic(width: int, height: int) -> RGBDCapture:
    rng = np.random.default_rng(0)
    fx = 615.0 * width / 640
    depth = rng.uniform(0.3, 1.5, (height, width)).astype(np.float32)
    depth[rng.random((height, width)) < 0.1] = np.nan  # 90 % valid, like a D435
    color = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    return RGBDCapture(color, depth, CameraIntrinsics(width, height, fx, fx, width / 2,
                                                      height / 2))


def open3d_backprojection(capture: RGBDCapture) -> Callable[[], object]:
    depth = o3d.t.geometry.Image(np.nan_to_num(capture.depth_m, nan=0.0))
    color = o3d.t.geometry.Image(capture.color)
    rgbd = o3d.t.geometry.RGBDImage(color, depth)
    K = o3d.core.Tensor(capture.intrinsics.K)

    def run() -> object:
        return o3d.t.geometry.PointCloud.create_from_rgbd_image(
            rgbd, K, depth_scale=1.0, depth_max=100.0)

    return run


def open3d_voxel(capture: RGBDCapture) -> Callable[[], object]:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
        point_cloud(capture).points.astype(np.float64)))
    return lambda: pcd.voxel_down_sample(0.005)


def main() -> None:
    rows: list[tuple[str, str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for w, h in ((640, 480), (1280, 720)):
            cap = synthetic(w, h)
            folder = save_capture(cap, Path(tmp) / f"c{w}")
            size = f"{w}×{h}"
            rows.append(("capture load (PNG + JSON)", size,
                         median_ms(lambda f=folder: load_capture_folder(f), 10)))
            rows.append(("back-projection, numpy", size, median_ms(lambda c=cap: point_cloud(c))))
            rows.append(("back-projection, Open3D (tensor)", size,
                         median_ms(open3d_backprojection(cap))))
            rows.append(("back-projection, numpy, stride 2", size,
                         median_ms(lambda c=cap: point_cloud(c, stride=2))))
            rows.append(("back-projection + 5 mm voxel, numpy", size,
                         median_ms(lambda c=cap: point_cloud(c, voxel_m=0.005), 10)))
            rows.append(("5 mm voxel alone, Open3D", size, median_ms(open3d_voxel(cap), 10)))
    scene = sample_scenes_dir() / "drill_press_hold"
    cap = load_capture_folder(scene)
    heat = read_heatmap(scene / "gt_press.png", size=(cap.width, cap.height))
    hand = load_hand()
    rows.append(("propose (contact, normal, orientation, wrist)", "640×480",
                 median_ms(lambda: propose_grasp(cap, heat, "press", hand=hand), 50)))
    print(f"{'operation':46s} {'size':>9s} {'median ms':>10s}")
    print("-" * 67)
    for name, size, ms in rows:
        print(f"{name:46s} {size:>9s} {ms:10.2f}")


if __name__ == "__main__":
    main()
