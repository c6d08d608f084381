"""Known tools (issue 34): a library is read and checked (a bad one is one line, exit 2); the
known drill's mesh registered to a synthetic scene rendered with it lands at the rendered
pose, is trusted there and not on the other objects; its press region projected from the
pose is the heatmap, and ``gaafdex predict --tools`` chooses the drill by it and says so; a
real Kinect fit (real_adapt's LM-O watering can) is trusted once the free-space check looks
2 px around each point; a symmetric mesh's region is drawn at each of its symmetric poses;
a mug whose handle the camera cannot see fits turned as well, so it is not trusted."""

from pathlib import Path

import numpy as np
import pytest
from registration import lmo_can  # benchmarks/registration.py (pytest: pythonpath)

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture
from gaafdex_core.cli import main
from gaafdex_core.data.synth.render_samples import render_scene_sample
from gaafdex_core.data.synth.scanned import ScannedPart
from gaafdex_core.errors import InputError
from gaafdex_core.evaluate_real import iou
from gaafdex_core.geometry import transform_points
from gaafdex_core.known_tools import load_known_tool, load_tool_library
from gaafdex_core.objects import find_objects
from gaafdex_core.proposal import GraspProposal
from gaafdex_core.registration import (
    candidate_points,
    mesh_coverage,
    nearest_depth,
    region_heatmap,
    register_tool,
    rotation_error_deg,
    symmetries,
)

SCANS = Path(__file__).parents[2] / "benchmarks" / "scans"
TOOLS = Path(__file__).parents[2] / "data" / "tools"


@pytest.fixture(scope="module")
def drill_scene(shared):
    """A cluttered, real-look scene of the scanned drill (the first such of seed 77)."""
    for k in range(20):
        rng = np.random.default_rng([77, k])
        cap, ego = render_scene_sample("drill", ("press", "hold"), rng, f"d{k}",
                                       clutter=(3, 5), look="real",
                                       scans=(str(SCANS / "ycb_035_power_drill.yaml"),))
        if isinstance(ego.tool.parts[0], ScannedPart):
            return cap, ego
    raise AssertionError("no scanned drill drawn")


def test_the_library_reads_and_checks(shared, capfd):
    tools = load_tool_library(SCANS)
    assert [t.name for t in tools] == ["ycb_035_power_drill"]
    drill = tools[0]
    assert drill.tool == "drill" and set(drill.regions) == {"press", "hold"}
    assert abs(drill.vertices[:, 2].min()) < 1e-9  # the tool frame: resting on z = 0
    assert main(["tools", "check", str(SCANS)]) == 0
    assert "1 known tools" in capfd.readouterr().out
    light = load_tool_library([SCANS, SCANS.parents[1] / "data" / "tools"])  # + the YCB light
    assert {t.tool for t in light} == {"drill", "bottle", "cup", "scissors"}
    assert main(["tools", "check", str(SCANS), str(SCANS)]) == 2  # one tool, two folders
    assert "one known tool of each name" in capfd.readouterr().err


def _box_tool(folder: Path, yaml_text: str, mesh_scale: float = 1.0) -> Path:
    import open3d as o3d

    folder.mkdir(parents=True, exist_ok=True)
    box = o3d.geometry.TriangleMesh.create_box(0.03 * mesh_scale, 0.03 * mesh_scale,
                                               0.25 * mesh_scale)
    o3d.io.write_triangle_mesh(str(folder / "hammer.ply"), box)
    (folder / "hammer.yaml").write_text(yaml_text)
    return folder


GOOD = ("tool: hammer\nmesh: hammer.ply\nunits: {units}\nregions:\n"
        "  hold: {{anchor: [0.015, 0.0, {z}], normal: [0, -1, 0], radius: {r}, "
        "finger: index}}\n")
BAD = {
    "no mesh": (GOOD.format(units="m", z=0.1, r=0.02).replace("hammer.ply", "gone.ply"),
                "'mesh'"),
    "unknown tool": (GOOD.format(units="m", z=0.1, r=0.02).replace("tool: hammer",
                                                                    "tool: sword"), "sword"),
    "unknown task": (GOOD.format(units="m", z=0.1, r=0.02).replace("hold:", "stab:"),
                     "'regions'"),
    "region outside the mesh": (GOOD.format(units="m", z=0.6, r=0.02), "regions.hold.anchor"),
    "wrong units": (GOOD.format(units="mm", z=0.1, r=0.02), "'units'"),
    "unknown units": (GOOD.format(units="inch", z=0.1, r=0.02), "'units'"),
    "units a list": (GOOD.format(units="[m]", z=0.1, r=0.02), "'units'"),
    "not YAML": ("tool: [hammer\n", "hammer.yaml"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_a_bad_library_is_one_line_and_exit_2(case, tmp_path, capfd):
    text, field = BAD[case]
    folder = _box_tool(tmp_path / "lib", text)
    load_known_tool.cache_clear()
    assert main(["tools", "check", str(folder)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "hammer.yaml" in err[0], err


def test_a_good_box_tool_and_an_empty_folder(tmp_path, capfd):
    folder = _box_tool(tmp_path / "lib", GOOD.format(units="cm", z=10, r=2), mesh_scale=100)
    load_known_tool.cache_clear()
    tool = load_tool_library(folder)[0]
    assert np.ptp(tool.vertices, axis=0) == pytest.approx([0.03, 0.03, 0.25])  # cm → m
    (tmp_path / "empty").mkdir()
    assert main(["tools", "check", str(tmp_path / "empty")]) == 2
    assert "at least one" in capfd.readouterr().err


@pytest.mark.slow
def test_the_drill_registers_at_its_rendered_pose(drill_scene):
    cap, ego = drill_scene
    tool = load_known_tool(SCANS / "ycb_035_power_drill.yaml")
    scene = find_objects(cap)
    cand = scene.holding_most(ego.heatmaps["press"] + ego.heatmaps["hold"])
    assert cand is not None
    fit = register_tool(cap, cand.mask, tool, plane=scene.plane)
    T_gt = np.linalg.inv(ego.T_world_camera) @ ego.T_world_tool
    assert fit is not None and fit.trusted
    assert rotation_error_deg(fit.T_camera_tool, T_gt) < 5
    assert np.linalg.norm(fit.T_camera_tool[:3, 3] - T_gt[:3, 3]) < 0.01
    others = [register_tool(cap, o.mask, tool, plane=scene.plane) for o in scene.objects
              if (o.mask & ego.tool_mask).sum() < 0.5 * o.mask.sum()]  # no piece of the drill
    assert others and not any(o.trusted for o in others if o is not None)
    heat = region_heatmap(cap, tool, "press", fit.T_camera_tool)
    v, u = np.unravel_index(int(np.argmax(heat)), heat.shape)
    assert ego.region_masks["press"][v, u]  # the trigger, where it really is


def test_coverage_stays_high_when_another_object_joins_the_candidate(drill_scene):
    """At the rendered pose the drill's seen surface is covered by the drill's own pixels, and
    still is when a neighbour's points are merged in (the fitness, from the candidate's side,
    falls); by half the drill's pixels, about half; turned half over, much less."""
    from gaafdex_core.registration import MODEL_POINTS, score_fit

    cap, ego = drill_scene
    tool = load_known_tool(SCANS / "ycb_035_power_drill.yaml")
    scene = find_objects(cap)
    other = max((o for o in scene.objects if not (o.mask & ego.tool_mask).any()),
                key=lambda o: o.mask.sum())
    T_gt = np.linalg.inv(ego.T_world_camera) @ ego.T_world_tool
    mp, mn = tool.surface(MODEL_POINTS, seed=0)
    alone = candidate_points(cap, ego.tool_mask)
    merged = candidate_points(cap, ego.tool_mask | other.mask)
    cover, seen = mesh_coverage(cap, T_gt, mp, mn, alone)
    cover_merged, _ = mesh_coverage(cap, T_gt, mp, mn, merged)
    assert cover > 0.95 and seen > 0.5 and cover_merged >= cover
    cols = np.nonzero(ego.tool_mask.any(axis=0))[0]
    half = ego.tool_mask.copy()
    half[:, : (cols[0] + cols[-1]) // 2] = False
    assert 0.2 < mesh_coverage(cap, T_gt, mp, mn, candidate_points(cap, half))[0] < 0.8
    assert score_fit(merged, mp, T_gt)[0] < score_fit(alone, mp, T_gt)[0]
    turn = np.eye(4)
    turn[:3, :3] = np.diag([1.0, -1.0, -1.0])  # half a turn about the tool's own x axis
    centre = transform_points(T_gt, mp).mean(axis=0)
    T_turned = T_gt @ turn
    T_turned[:3, 3] += centre - transform_points(T_turned, mp).mean(axis=0)
    assert mesh_coverage(cap, T_turned, mp, mn, alone)[0] < cover - 0.2


def test_nearest_depth_takes_the_nearest_surface_and_keeps_the_holes():
    depth = np.full((7, 7), 1.0, np.float32)
    depth[3, 3] = 0.5  # a near pixel
    depth[0, 0] = np.nan  # a hole
    near = nearest_depth(depth, 2)
    assert near[3, 1] == near[5, 5] == np.float32(0.5)  # within 2 px of the near pixel
    assert near[3, 0] == near[6, 6] == np.float32(1.0)  # 3 px away
    assert np.isnan(near[0, 0]) and near[0, 1] == np.float32(1.0)  # a hole stays one
    assert nearest_depth(depth, 0) is depth


def test_a_squeeze_bottle_is_symmetric_and_its_region_drawn_on_both_sides(shared):
    """The light YCB mustard bottle maps onto itself by a half turn about its long axis, the
    drill by nothing: a registered bottle's hold region is drawn on its front and its back,
    so a fit that lands half turned still puts the contact on the body's side it sees."""
    bottle = load_known_tool(TOOLS / "ycb_006_mustard_bottle.yaml")
    drill = load_known_tool(SCANS / "ycb_035_power_drill.yaml")
    assert len(symmetries(drill)) == 1
    both = symmetries(bottle)
    assert len(both) == 2 and rotation_error_deg(both[1], np.eye(4)) == pytest.approx(180)
    k = CameraIntrinsics(160, 120, 300.0, 300.0, 80.0, 60.0)
    cap = RGBDCapture(np.zeros((120, 160, 3), np.uint8), np.full((120, 160), 2.0, np.float32),
                      k)  # the depth far behind: nothing hides either side
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 0.5)
    heat = region_heatmap(cap, bottle, "hold", T)
    r = bottle.regions["hold"]
    front = transform_points(T, r.anchor[None])[0]
    back = transform_points(T @ both[1], r.anchor[None])[0]
    for p in (front, back):  # the anchor and its half-turned twin both lit
        u, v = round(p[0] * k.fx / p[2] + k.cx), round(p[1] * k.fy / p[2] + k.cy)
        assert heat[v, u] > 0.3
    assert heat[60, 80] < 0.1  # the bottle seen end on: its axis, between them, is no hold


@pytest.mark.slow
def test_a_real_kinect_fit_is_trusted_with_the_edge_window(shared):
    """real_adapt's LM-O desk (Kinect depth) and the LINEMOD watering can's mesh: the fit is
    right (fitness 0.98), but its silhouette's edges, where the real depth is a pixel or two
    off, put 19 % of its facing surface in front of the depth at the pixel's own; with the
    nearest surface within 2 px, 4 %, trusted, and no other candidate is."""
    cap, can, can_box = lmo_can(shared)
    scene = find_objects(cap)
    fits = {o.id: register_tool(cap, o.mask, can, plane=scene.plane) for o in scene.objects}
    mine = [o.id for o in scene.objects if iou(o.box, can_box) >= 0.5]
    assert len(mine) == 1
    fit = fits[mine[0]]
    assert fit is not None and fit.trusted and fit.fitness > 0.9 and fit.free_space < 0.1
    assert not any(f.trusted for i, f in fits.items() if i != mine[0] and f is not None)
    pixel_own = register_tool(cap, scene.get(mine[0]).mask, can, plane=scene.plane,
                              window_px=0)
    assert pixel_own is not None and pixel_own.free_space > 0.1 and not pixel_own.trusted


@pytest.mark.slow
def test_predict_with_tools_chooses_the_drill_and_says_registered(drill_scene, real_predictor):
    from gaafdex_core.predict import Predictor

    cap, ego = drill_scene
    pred = Predictor(tools=SCANS)
    scene = find_objects(cap)
    proposal, _ = pred.predict(cap, "press", objects=scene, tool="drill")
    assert proposal.map_source == "registered" and "registered ycb_035" in proposal.model
    assert proposal.object is not None and proposal.object["registration"]["trusted"]
    chosen = scene.get(proposal.object["id"])
    assert (chosen.mask & ego.tool_mask).sum() > 0.5 * chosen.mask.sum()  # the drill
    u, v = proposal.grasp.contact_pixel
    assert ego.region_masks["press"][v, u]
    back = GraspProposal.from_json(proposal.to_json())
    assert back.map_source == "registered"
    with pytest.raises(InputError, match="map_source"):
        GraspProposal.from_json(dict(proposal.to_json(), map_source="guessed"))
    plain, _ = real_predictor.predict(cap, "press", objects=scene, tool="drill")
    assert plain.map_source == "model"


@pytest.mark.slow
def test_labels_for_free_are_corrections_the_training_loop_reads(drill_scene, tmp_path):
    from gaafdex_core.capture.folder import save_capture
    from gaafdex_core.data.corrections import CorrectionSet
    from gaafdex_core.taxonomy import gesture_for

    cap, ego = drill_scene
    save_capture(cap, tmp_path / "drill_capture")
    out = tmp_path / "labels"
    assert main(["tools", "label", str(tmp_path / "drill_capture"), "--tools", str(SCANS),
                 "--out", str(out)]) == 0
    corr = CorrectionSet.load(out, quiet=True)
    assert sorted(s.task for s in corr.samples) == ["hold", "press"]
    import pyarrow.parquet as pq

    crops = {r["task"]: r["export_crop"] for r in pq.read_table(out / "corrections.parquet")
             .to_pylist()}
    for i, s in enumerate(corr.samples):
        assert s.tool == "drill" and s.gesture_id == gesture_for(s.task, "drill")
        heat = corr.heatmap(i)
        v, u = np.unravel_index(int(np.argmax(heat)), heat.shape)
        u0, v0 = crops[s.task][:2]
        assert ego.region_masks[s.task][v + v0, u + u0]  # the registered part, where it is


def _mug_capture(R_camera_tool: np.ndarray) -> tuple[RGBDCapture, np.ndarray]:
    """The light YCB mug raycast alone 45 cm in front of a camera that looks 35° down on it (a
    wall at 0.8 m behind), and its pose."""
    import open3d as o3d

    mug = load_known_tool(TOOLS / "ycb_025_mug.yaml")
    a = np.radians(35)
    down = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = down @ R_camera_tool, (0.0, 0.0, 0.45)
    k = CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)
    scene = o3d.t.geometry.RaycastingScene()
    for v, f in ((transform_points(T, mug.vertices), mug.triangles),
                 (np.array([[-2, -2, 0.8], [2, -2, 0.8], [2, 2, 0.8], [-2, 2, 0.8]]),
                  np.array([[0, 1, 2], [0, 2, 3]]))):
        scene.add_triangles(o3d.core.Tensor(v, o3d.core.float32),
                            o3d.core.Tensor(f, o3d.core.uint32))
    uu, vv = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    d = np.stack([(uu - k.cx) / k.fx, (vv - k.cy) / k.fy, np.ones_like(uu)], -1)
    rays = np.concatenate([np.zeros_like(d), d], -1).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()  # along d, whose z is 1
    return RGBDCapture(np.full((k.height, k.width, 3), 128, np.uint8), t.astype(np.float32),
                       k), T


def test_a_mug_seen_without_its_handle_is_ambiguous_and_not_trusted():
    """With the handle behind the body, a mug turned about its axis fits the seen wall as
    well: the fit is ambiguous, so not trusted (with the check off it is trusted, and turned
    wrong). With the handle in view only one pose fits: trusted, not ambiguous."""
    mug = load_known_tool(TOOLS / "ycb_025_mug.yaml")
    # the mug's up (+z) towards the image's top, its handle (+x) away from the camera …
    hidden = _mug_capture(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]))
    # … and to the image's right
    side = _mug_capture(np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]))
    for (cap, T), ambiguous in ((hidden, True), (side, False)):
        mask = cap.depth_m < 0.7
        fit = register_tool(cap, mask, mug)
        plain = register_tool(cap, mask, mug, ambiguity=False)
        assert fit is not None and plain is not None and plain.trusted
        assert fit.ambiguous is ambiguous and fit.trusted is not ambiguous
        assert fit.to_json()["ambiguous"] is ambiguous and not plain.ambiguous
        assert (rotation_error_deg(plain.T_camera_tool, T) > 20) is ambiguous
