import json

import cv2
import numpy as np
import pytest

from gaafdex_core.capture import (
    capture_info,
    import_capture,
    load_capture_folder,
    save_capture,
)
from gaafdex_core.capture.formats import TUM_DEFAULT_INTRINSICS
from gaafdex_core.cli import main
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import point_cloud, project_points

REFERENCE_CAPTURES = {
    # name: (width, height, fx, fy, cx, cy)
    "graspnet_scene": (1280, 720, 631.549, 631.208, 638.435, 366.499),
    "6dofgraspnet/blue_mug.npz": (640, 480, 616.365, 616.203, 310.259, 236.600),
    "6dofgraspnet/red_mug.npz": (640, 480, 616.365, 616.203, 310.259, 236.600),
    "6dofgraspnet/white_mug.npz": (640, 480, 616.365, 616.203, 310.259, 236.600),
    "6dofgraspnet/mustard.npz": (640, 480, 616.365, 616.203, 310.259, 236.600),
}


def _true_valid_fraction(src):
    if src.suffix == ".npz":
        d = np.load(src)["depth"]
        return float(np.mean(np.isfinite(d) & (d > 0)))
    raw = cv2.imread(str(src / "depth.png"), cv2.IMREAD_UNCHANGED)
    return float(np.mean(raw > 0))


@pytest.mark.parametrize("name", sorted(REFERENCE_CAPTURES))
def test_import_and_info_on_reference_captures(shared, tmp_path, name, capsys):
    src = shared / "reference" / "rgbd" / name
    out = tmp_path / "cap"
    assert main(["capture", "import", str(src), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["capture", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    w, h, fx, fy, cx, cy = REFERENCE_CAPTURES[name]
    assert (info["width"], info["height"]) == (w, h)
    for key, want in zip(("fx", "fy", "cx", "cy"), (fx, fy, cx, cy), strict=True):
        assert info[key] == pytest.approx(want, abs=1e-3)
    assert info["valid_depth_fraction"] == pytest.approx(_true_valid_fraction(src), abs=1e-4)
    # the written folder holds the same depth as the source, to the millimetre
    direct = import_capture(src)
    again = load_capture_folder(out)
    both = direct.valid_depth & again.valid_depth
    assert np.array_equal(direct.valid_depth, again.valid_depth)
    assert np.max(np.abs(direct.depth_m[both] - again.depth_m[both])) <= 0.0005 + 1e-6
    assert np.array_equal(direct.color, again.color)


def test_graspnet_median_depth(shared):
    cap = import_capture(shared / "reference" / "rgbd" / "graspnet_scene")
    info = capture_info(cap)
    assert info["depth_median_m"] == pytest.approx(0.45, abs=0.02)
    assert 0.85 < info["valid_depth_fraction"] < 0.95


def test_capture_folder_round_trip(tmp_path, capture_factory):
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 0.3]
    depth = np.linspace(0.3, 1.2, 64 * 48, dtype=np.float32).reshape(48, 64)
    depth[5, 7] = np.nan
    cap = capture_factory(depth=depth, T_world_camera=T, tool="drill", tasks=("press", "hold"))
    save_capture(cap, tmp_path / "c")
    back = load_capture_folder(tmp_path / "c")
    assert np.array_equal(back.color, cap.color)
    assert np.isnan(back.depth_m[5, 7])
    assert np.nanmax(np.abs(back.depth_m - cap.depth_m)) <= 0.0005 + 1e-6
    assert np.allclose(back.T_world_camera, T)
    assert back.tool == "drill" and back.tasks == ("press", "hold")
    assert back.intrinsics == cap.intrinsics


def test_realsense_recorder_layout(tmp_path, capture_factory):
    cap = capture_factory(depth=np.full((48, 64), 0.8, np.float32))
    root = tmp_path / "rs"
    (root / "color").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(3):
        cv2.imwrite(str(root / "color" / f"{i:06d}.jpg"), cap.color[:, :, ::-1] * 0 + 10 * i)
        cv2.imwrite(str(root / "depth" / f"{i:06d}.png"),
                    np.full((48, 64), 800 + 100 * i, np.uint16))
    K = cap.intrinsics.K
    (root / "camera_intrinsic.json").write_text(json.dumps({
        "width": 64, "height": 48, "intrinsic_matrix": K.T.ravel().tolist()}))
    got = import_capture(root, frame=2)
    assert got.intrinsics == cap.intrinsics
    assert np.allclose(got.depth_m, 1.0)
    assert abs(int(got.color.mean()) - 20) <= 1
    with pytest.raises(InputError, match="frame index 0…2"):
        import_capture(root, frame=3)


def test_tum_association_and_pose(tmp_path):
    root = tmp_path / "tum"
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb_lines, depth_lines = [], []
    for i, t in enumerate((1.00, 1.033, 1.066)):
        img = np.full((480, 640, 3), 30 * (i + 1), np.uint8)
        cv2.imwrite(str(root / "rgb" / f"{t:.6f}.png"), img)
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        td = t + 0.004  # depth stamps are a little later, as in TUM
        cv2.imwrite(str(root / "depth" / f"{td:.6f}.png"), np.full((480, 640), 5000 * (i + 1),
                                                                   np.uint16))
        depth_lines.append(f"{td:.6f} depth/{td:.6f}.png")
    (root / "rgb.txt").write_text("# color images\n" + "\n".join(rgb_lines) + "\n")
    (root / "depth.txt").write_text("# depth maps\n" + "\n".join(depth_lines) + "\n")
    s = np.sqrt(0.5)
    (root / "groundtruth.txt").write_text(f"# ground truth\n1.035 1 2 3 0 0 {s:f} {s:f}\n")
    cap = import_capture(root, frame=1)
    assert np.allclose(cap.depth_m, 2.0)  # 10000 / 5000
    assert int(cap.color[0, 0, 0]) == 60
    assert cap.intrinsics.fx == TUM_DEFAULT_INTRINSICS["fx"]
    assert np.allclose(cap.T_world_camera[:3, 3], [1, 2, 3])
    assert np.allclose(cap.T_world_camera[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


def test_npz_alternative_keys(tmp_path, capture_factory):
    cap = capture_factory()
    np.savez(tmp_path / "a.npz", rgb=cap.color, depth=(cap.depth_m * 1000).astype(np.uint16),
             K=cap.intrinsics.K, depth_scale=1000.0)
    got = import_capture(tmp_path / "a.npz")
    assert np.allclose(got.depth_m, 0.5) and np.array_equal(got.color, cap.color)


def test_point_cloud_reprojects_to_its_pixels(capture_factory):
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.3, 1.0, (48, 64)).astype(np.float32)
    depth[rng.random((48, 64)) < 0.3] = np.nan
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [0.5, 0.0, 1.0]
    cap = capture_factory(depth=depth, T_world_camera=T)
    pc = point_cloud(cap)
    assert len(pc.points) == int(np.isfinite(depth).sum())
    uv = project_points(pc.points, cap.intrinsics)
    assert np.allclose(uv, pc.pixels, atol=1e-3)
    assert np.array_equal(pc.colors, cap.color[pc.pixels[:, 1], pc.pixels[:, 0]])
    world = point_cloud(cap, frame="world")
    assert np.allclose(world.points, pc.points @ T[:3, :3].T + T[:3, 3], atol=1e-5)
    strided = point_cloud(cap, stride=2)
    assert np.all(strided.pixels % 2 == 0)


def test_voxel_downsample_keeps_points_near_the_surface(capture_factory):
    cap = capture_factory(width=160, height=120, depth=0.6)
    full = point_cloud(cap)
    down = point_cloud(cap, voxel_m=0.03)
    assert 0 < len(down.points) < len(full.points) / 4
    assert np.allclose(down.points[:, 2], 0.6, atol=1e-5)  # the plane stays a plane
    assert down.pixels.shape == (len(down.points), 2)
