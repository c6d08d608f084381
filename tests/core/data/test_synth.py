import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.capture import load_capture_folder
from gaafdex_core.cli import main
from gaafdex_core.data.synth.dataset import (
    SCENES,
    generate_dataset,
    generate_scenes,
    preview_sheet,
)
from gaafdex_core.data.synth.render_samples import (
    realsense_depth,
    render_ego,
    render_exo,
)
from gaafdex_core.data.synth.tools import BUILDERS, SYNTH_PAIRS, make_tool
from gaafdex_core.errors import InputError
from gaafdex_core.hand import TIP_LINKS, hand_parts, load_hand
from gaafdex_core.hand.landmarks import FINGER_LANDMARKS, hand_landmarks
from gaafdex_core.meshes import surface_samples
from gaafdex_core.taxonomy import TASKS

SAMPLE_SCENES = sample_scenes_dir()
REPO = Path(__file__).resolve().parents[2]


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_coverage_of_tools_tasks_and_pairs():
    assert len(BUILDERS) >= 10
    assert {t for t, _ in SYNTH_PAIRS} == set(TASKS)
    assert len(SYNTH_PAIRS) >= 14


def test_tools_vary_per_sample():
    a = make_tool("drill", np.random.default_rng(1))
    b = make_tool("drill", np.random.default_rng(2))
    assert [p.name for p in a.parts] == [p.name for p in b.parts]
    assert any(pa.size != pb.size for pa, pb in zip(a.parts, b.parts, strict=True))
    assert any(pa.rgb != pb.rgb for pa, pb in zip(a.parts, b.parts, strict=True))


def test_same_seed_same_bytes_other_seed_other_images(tmp_path):
    pairs = [("press", "drill"), ("click", "mouse")]
    generate_dataset(tmp_path / "a", per_pair=1, seed=5, pairs=pairs, workers=1,
                     progress=False)
    generate_dataset(tmp_path / "b", per_pair=1, seed=5, pairs=pairs, workers=2,
                     progress=False)
    generate_dataset(tmp_path / "c", per_pair=1, seed=6, pairs=pairs, workers=1,
                     progress=False)
    a, b, c = (tree_digest(tmp_path / x) for x in "abc")
    assert len(a) == 2 * 5 + 1  # per pair: exo jpg + landmarks, ego, test jpg + GT; manifest
    assert a == b
    images = [k for k in a if k.endswith(".jpg")]
    assert all(a[k] != c[k] for k in images)
    manifest = json.loads((tmp_path / "a" / "synth.json").read_text())
    assert manifest["seed"] == 5 and manifest["images"] == 6
    rec = json.loads(next((tmp_path / "a").rglob("*.landmarks.json")).read_text())
    assert len(rec["landmarks_px"]) == 21 and rec["format"] == "mediapipe_hand_21"


@pytest.fixture(scope="module")
def exo_samples():
    hand = load_hand()
    return [render_exo(tool, task, np.random.default_rng([7, i, k]), hand)
            for i, (task, tool) in enumerate(SYNTH_PAIRS) for k in range(2)]


def test_functional_fingertip_on_the_functional_region(exo_samples):
    inside = 0
    for s in exo_samples:
        u, v = np.round(s.landmarks_px[s.functional_landmark]).astype(int)
        h, w = s.region_mask.shape
        inside += bool(0 <= u < w and 0 <= v < h and s.region_mask[v, u])
    assert inside / len(exo_samples) >= 0.95


def test_hand_mask_is_where_the_hand_is_seen(exo_samples):
    from gaafdex_core.render import render_hits

    hand = load_hand()
    for s in exo_samples[::5]:
        alone, _ = render_hits(hand_parts(hand, s.placement.joints, s.placement.T_world_hand),
                               s.intrinsics, s.T_world_camera)
        assert s.hand_mask.any()
        assert not (s.hand_mask & (alone < 0)).any()  # only where a hand ray lands
        assert s.hand_mask.sum() >= 0.5 * (alone >= 0).sum()  # the tool hides the rest
        assert 0.0 <= s.hidden_region <= 1.0
        assert s.hidden_region == (s.region_mask & s.hand_mask).sum() / s.region_mask.sum()


def test_exo_max_hidden_keeps_the_least_covered_fingertip_view():
    from gaafdex_core.render import render_hits

    hand = load_hand()

    def covered(s):
        shape = hand_parts(hand, s.placement.joints, s.placement.T_world_hand)
        foot = render_hits(shape, s.intrinsics, s.T_world_camera)[0] >= 0
        return (foot & s.region_mask).sum() / s.region_mask.sum()

    fewer = 0
    for k in range(6):
        plain = render_exo("drill", "press", np.random.default_rng([11, k]), hand)
        low = render_exo("drill", "press", np.random.default_rng([11, k]), hand,
                         max_hidden=0.0, view_tries=12)
        u, v = np.round(low.landmarks_px[low.functional_landmark]).astype(int)
        assert low.region_mask[v, u]  # still the fingertip on the part
        assert covered(low) <= covered(plain) + 1e-9
        fewer += covered(low) < covered(plain)
    assert fewer >= 2


def test_hand_does_not_pass_through_the_tool(exo_samples):
    hand = load_hand()
    worst = 0.0
    for s in exo_samples:
        parts = hand_parts(hand, s.placement.joints, s.placement.T_world_hand)
        # an independent, denser sample of the hand's surface than the generator used
        pts = np.concatenate([*(p.vertices for p in parts), surface_samples(parts, 6000,
                                                                             seed=99)])
        T = np.linalg.inv(s.T_world_tool)
        depth = -s.tool.sdf(pts @ T[:3, :3].T + T[:3, 3])
        worst = max(worst, float(depth.max()))
    assert worst <= 0.003


def test_landmarks_follow_the_kinematics(exo_samples):
    hand = load_hand()
    s = exo_samples[0]
    poses = hand.link_poses(s.placement.joints)
    lm = hand_landmarks(hand, s.placement.joints)
    for finger, ids in FINGER_LANDMARKS.items():
        assert np.allclose(lm[ids[3]], poses[TIP_LINKS[finger]][:3, 3])
    T = s.placement.T_world_hand
    assert np.allclose(s.landmarks_world, lm @ T[:3, :3].T + T[:3, 3])


@pytest.mark.parametrize("pair", SYNTH_PAIRS, ids=[f"{t}-{o}" for t, o in SYNTH_PAIRS])
def test_gt_heatmap_lies_on_the_tool_and_peaks_on_the_part(pair):
    task, tool = pair
    for k in range(2):
        ego = render_ego(tool, np.random.default_rng([11, k]), task=task)
        heat = ego.heatmaps[task]
        assert heat.max() == pytest.approx(1.0)
        assert heat[ego.tool_mask].sum() / heat.sum() >= 0.99
        v, u = np.unravel_index(np.argmax(heat), heat.shape)
        region_part = ego.tool.part_index(ego.tool.regions[task].part)
        assert ego.part[v, u] == region_part


@pytest.mark.parametrize("pair", SYNTH_PAIRS[::3], ids=[f"{t}-{o}" for t, o in SYNTH_PAIRS[::3]])
def test_clutter_surrounds_the_tool_and_keeps_the_gt_on_it(pair):
    task, tool = pair
    plain = render_ego(tool, np.random.default_rng([11, 0]), task=task)
    none = render_ego(tool, np.random.default_rng([11, 0]), task=task, clutter=(0, 0))
    assert np.array_equal(plain.image, none.image)  # (0, 0) is the path before clutter
    again = [render_ego(tool, np.random.default_rng([11, 5]), task=task, clutter=(4, 4))
             for _ in range(2)]
    assert np.array_equal(again[0].image, again[1].image)  # deterministic
    ego = again[0]
    heat = ego.heatmaps[task]
    assert heat.max() == pytest.approx(1.0)
    assert heat[ego.tool_mask].sum() / heat.sum() >= 0.99 and heat[~ego.tool_mask].max() == 0
    # other objects in view: parts that are neither the tool nor the table and the room
    n_tool = len(ego.tool.parts)
    seen = set(np.unique(ego.part[ego.part >= n_tool]).tolist())
    background = set(np.unique(plain.part[plain.part >= len(plain.tool.parts)]).tolist())
    assert len(seen) > len(background)


def test_the_real_look_has_photos_shadows_highlights_and_camera_artefacts():
    from gaafdex_core.data.synth.look import camera_effects, photo

    plain = render_ego("cup", np.random.default_rng([12, 0]), task="hold")
    again = render_ego("cup", np.random.default_rng([12, 0]), task="hold", look="plain")
    assert np.array_equal(plain.image, again.image)  # plain: as before looks existed
    real = [render_ego("cup", np.random.default_rng([12, 1]), task="hold", look="real")
            for _ in range(2)]
    assert np.array_equal(real[0].image, real[1].image)  # deterministic
    ego = real[0]
    heat = ego.heatmaps["hold"]
    assert heat[ego.tool_mask].sum() / heat.sum() >= 0.99  # the GT is unchanged in kind
    # skimage's photographs are read as files of the package
    brick = photo("brick.png")
    assert brick.shape == (512, 512) and 0.2 < brick.mean() < 0.8
    # camera effects: noise and JPEG change a flat image, deterministically
    flat = np.full((64, 64, 3), 128, np.uint8)
    a, b = (camera_effects(flat, np.random.default_rng(4)) for _ in range(2))
    assert np.array_equal(a, b) and a.std() > 0.5 and abs(float(a.mean()) - 128) < 3
    with pytest.raises(InputError, match="--look"):
        render_ego("cup", np.random.default_rng(0), look="cinematic")


def test_shadows_darken_what_a_part_hides_from_the_light():
    from gaafdex_core.capture import CameraIntrinsics
    from gaafdex_core.geometry import pose
    from gaafdex_core.meshes import MeshPart, primitive_mesh
    from gaafdex_core.render import look_at, render

    v, f = primitive_mesh("box", (1.0, 1.0, 0.02))
    floor = MeshPart("table", v, f, (0.8, 0.8, 0.8)).transformed(pose(None, (0, 0, -0.01)))
    v, f = primitive_mesh("box", (0.1, 0.1, 0.1))
    block = MeshPart("block", v, f, (0.8, 0.2, 0.2), specular=(0.6, 40.0)).transformed(
        pose(None, (0, 0, 0.3)))
    intr = CameraIntrinsics(160, 120, 150.0, 150.0, 80.0, 60.0)
    T = look_at((0.0, -0.01, 1.2), (0, 0, 0))
    lit = [(np.array([0.5, 0.0, -1.0]), 0.8)]  # oblique: the shadow falls at x ≈ 0.15
    r0 = render([floor, block], intr, T, lights=lit, shadows=False)
    r1 = render([floor, block], intr, T, lights=lit, shadows=True)
    x, y = r1.points_world[..., 0], r1.points_world[..., 1]
    shadow = (r1.part == 0) & (np.abs(x - 0.15) < 0.03) & (np.abs(y) < 0.03)
    sunlit = (r1.part == 0) & (np.abs(x + 0.15) < 0.03) & (np.abs(y) < 0.03)
    assert shadow.sum() > 20 and sunlit.sum() > 20
    assert r1.color[shadow].mean() < r1.color[sunlit].mean() - 40
    assert r0.color[shadow].mean() == pytest.approx(r0.color[sunlit].mean(), abs=2)
    # the highlight: the block's top is brighter than its albedo under the same light
    top = r0.part == 1
    assert r0.color[top][:, 0].max() > 0.8 * 255 * (0.35 + 0.8) * 0.99


def test_render_hits_is_the_render_s_geometry_cast_through_the_footprint_only():
    from gaafdex_core.capture import CameraIntrinsics
    from gaafdex_core.geometry import pose
    from gaafdex_core.meshes import MeshPart, primitive_mesh
    from gaafdex_core.render import look_at, render, render_hits

    intr = CameraIntrinsics(160, 120, 150.0, 150.0, 80.0, 60.0)
    T = look_at((0.0, -0.01, 1.2), (0, 0, 0))
    v, f = primitive_mesh("box", (0.1, 0.1, 0.1))
    for where in ((0, 0, 0.3), (0.45, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 0.0, 1.5)):
        # in view, cut by the image's edge, out of view, around the camera (no footprint)
        part = [MeshPart("block", v, f, (0.8, 0.2, 0.2)).transformed(pose(None, where))]
        hit_part, points = render_hits(part, intr, T)
        full = render(part, intr, T)
        assert np.array_equal(hit_part, full.part)
        assert np.array_equal(np.isnan(points), np.isnan(full.points_world))
        assert np.array_equal(points[~np.isnan(points)],
                              full.points_world[~np.isnan(full.points_world)])
    assert (render_hits([MeshPart("b", v, f, (1, 1, 1)).transformed(pose(None, (2.0, 0, 0)))],
                        intr, T)[0] == -1).all()


def test_rays_and_gathers_are_the_plain_numpy_expressions_bit_for_bit():
    """The renderer's fast paths give the very values of the expressions they replace, so
    generated images stay the same bytes."""
    from gaafdex_core.capture import CameraIntrinsics
    from gaafdex_core.geometry import take_rows
    from gaafdex_core.render import _unit_rays, camera_rays, look_at

    intr = CameraIntrinsics(64, 48, 61.3, 60.7, 31.9, 23.6)
    for window in (None, (5, 7, 40, 33)):
        u0, v0, u1, v1 = window or (0, 0, 64, 48)
        u, v = np.meshgrid(np.arange(u0, u1, dtype=np.float64),
                           np.arange(v0, v1, dtype=np.float64))
        d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        assert np.array_equal(_unit_rays(intr, window), d)
        T = look_at((0.31, -0.42, 0.57), (0.01, 0.02, 0.0))
        plain = np.concatenate([np.broadcast_to(T[:3, 3], d.shape), d @ T[:3, :3].T],
                               -1).astype(np.float32)
        assert np.array_equal(camera_rays(intr, T, window), plain)
    rng = np.random.default_rng(0)
    image = rng.normal(size=(48, 64, 3)).astype(np.float32)
    mask = rng.random((48, 64)) < 0.3
    assert np.array_equal(take_rows(image, mask), image[mask])
    assert np.array_equal(take_rows(image, np.flatnonzero(mask)), image[mask])
    rows = image.reshape(-1, 3)
    assert np.array_equal(take_rows(rows, np.flatnonzero(mask), lead=1), rows[mask.ravel()])
    assert take_rows(image, np.zeros((48, 64), bool)).shape == (0, 3)


def test_clutter_option_of_the_dataset_command(tmp_path):
    assert main(["synth", "dataset", "--out", str(tmp_path / "d"), "--per-pair", "1",
                 "--pairs", "press/drill", "--workers", "1", "--quiet", "--clutter", "2",
                 "6"]) == 0
    assert json.loads((tmp_path / "d" / "synth.json").read_text())["clutter"] == [2, 6]
    with pytest.raises(InputError, match="--clutter"):
        generate_dataset(tmp_path / "e", per_pair=1, seed=0, clutter=(5, 2), progress=False)
    assert main(["synth", "dataset", "--out", str(tmp_path / "h"), "--per-pair", "1",
                 "--pairs", "press/drill", "--workers", "1", "--quiet", "--splits",
                 "exocentric", "--exo-max-hidden", "0.3"]) == 0
    assert json.loads((tmp_path / "h" / "synth.json").read_text())["exo_max_hidden"] == 0.3
    with pytest.raises(InputError, match="--exo-max-hidden"):
        generate_dataset(tmp_path / "f", per_pair=1, seed=0, exo_max_hidden=1.5,
                         progress=False)


def test_realsense_depth_has_edge_holes_and_depth_dependent_noise():
    rng = np.random.default_rng(0)
    depth = np.full((200, 200), 0.5, np.float32)
    depth[:, 100:] = 2.0
    noisy = realsense_depth(depth, rng)
    assert np.isnan(noisy[:, 98:102]).mean() > 0.5  # holes along the edge
    near, far = noisy[:, 10:90], noisy[:, 110:190]
    assert np.nanstd(far) > 3 * np.nanstd(near)
    assert np.allclose(np.round(noisy[np.isfinite(noisy)] * 1000),
                       noisy[np.isfinite(noisy)] * 1000, atol=1e-3)  # 1 mm steps


def test_bundled_sample_scenes():
    scenes = sorted(p for p in (SAMPLE_SCENES).iterdir() if p.is_dir())
    real = [p for p in scenes if p.name.startswith("real_")]
    # the four real single-object captures (6-DoF GraspNet), their licence beside each
    assert [p.name for p in real] == ["real_blue_mug", "real_mustard", "real_red_mug",
                                      "real_white_bowl"]
    for folder in real:
        cap = load_capture_folder(folder)
        assert cap.capture_id == folder.name and cap.valid_depth.mean() > 0.5
        assert "NVIDIA" in (folder / "LICENSE_6dof-graspnet_NVIDIA.txt").read_text()
    folders = [p for p in scenes if p not in real]  # the synthetic ones, with ground truth
    assert len(folders) >= 8
    caps = [load_capture_folder(f) for f in folders]
    assert len({c.tool for c in caps}) >= 6
    assert {t for c in caps for t in c.tasks} == set(TASKS)
    for folder, cap in zip(folders, caps, strict=True):
        assert not np.allclose(cap.T_world_camera, np.eye(4))
        assert cap.valid_depth.mean() > 0.5
        for task in cap.tasks:
            gt = cv2.imread(str(folder / f"gt_{task}.png"), cv2.IMREAD_GRAYSCALE)
            assert gt.shape == (cap.height, cap.width) and gt.max() == 255
    size = sum(p.stat().st_size for p in (SAMPLE_SCENES).rglob("*") if p.is_file())
    assert size <= 15 * 1024 * 1024


def test_sample_scenes_are_reproduced_by_the_command(tmp_path):
    generate_scenes(tmp_path, seed=0, scenes=SCENES[:3])
    for tool, tasks in SCENES[:3]:
        name = "_".join([tool, *tasks])
        new = load_capture_folder(tmp_path / name)
        old = load_capture_folder(SAMPLE_SCENES / name)
        assert np.abs(new.color.astype(int) - old.color).mean() < 0.5
        both = new.valid_depth & old.valid_depth
        assert np.mean(new.valid_depth == old.valid_depth) > 0.999
        assert np.mean(np.abs(new.depth_m[both] - old.depth_m[both]) <= 0.0011) > 0.999
        assert np.allclose(new.T_world_camera, old.T_world_camera, atol=1e-9)


def test_preview_and_cli(tmp_path, capsys):
    assert main(["synth", "dataset", "--out", str(tmp_path / "d"), "--per-pair", "1",
                 "--pairs", "grip/scissors", "open/bottle", "--workers", "1", "--quiet"]) == 0
    assert main(["synth", "preview", str(tmp_path / "d"), "--out",
                 str(tmp_path / "p.png")]) == 0
    sheet = cv2.imread(str(tmp_path / "p.png"))
    assert sheet.shape[0] == 240 and sheet.std() > 20
    assert np.array_equal(preview_sheet(tmp_path / "d")[:, :, ::-1], sheet)
    capsys.readouterr()
    assert main(["synth", "dataset", "--out", str(tmp_path / "e"), "--pairs", "fly/kite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "field '--pairs'" in err[0]
