"""Scanned tools in the generator: the YCB power drill (../shared/reference/meshes) with the
functional regions of benchmarks/scans/ycb_035_power_drill.yaml."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gaafdex_core.data.synth.dataset import generate_dataset
from gaafdex_core.data.synth.hand_placement import MAX_PENETRATION_M
from gaafdex_core.data.synth.render_samples import (
    render_ego,
    render_exo,
    render_scene_sample,
)
from gaafdex_core.data.synth.scanned import load_scan
from gaafdex_core.data.synth.tools import make_tool
from gaafdex_core.errors import InputError

YAML = Path(__file__).parents[3] / "benchmarks" / "scans" / "ycb_035_power_drill.yaml"


@pytest.fixture(scope="module")
def scans(shared: Path) -> tuple[str, ...]:
    return (str(YAML),)


def _scanned(make, tries: int = 12):
    for k in range(tries):
        sample = make(np.random.default_rng([21, k]))
        if sample.tool.meta.get("scanned"):
            return sample
    raise AssertionError("no sample drew the scan")


def test_the_scan_is_read_into_the_tool_frame(scans) -> None:
    spec = load_scan(scans[0])
    v = spec.mesh.vertices
    assert v[:, 2].min() == pytest.approx(0.0) and abs(v[:, 0].min() + v[:, 0].max()) < 1e-9
    assert sorted(v.max(0) - v.min(0)) == pytest.approx([0.057, 0.184, 0.188], abs=0.003)
    assert spec.mesh.image.shape == (4096, 4096, 3) and spec.mesh.uv.shape[1:] == (3, 2)
    tool = spec.make()
    assert sorted(tool.regions) == ["hold", "press"]
    # its signed distance: about +5 cm above the top, negative just under the top surface
    part = tool.parts[0]
    top = v[np.argmax(v[:, 2])]
    assert part.sdf((top + np.array([0, 0, 0.05]))[None])[0] == pytest.approx(0.05, abs=0.002)
    assert part.sdf((top - np.array([0, 0, 0.004]))[None])[0] < 0


def test_egocentric_images_of_the_scan_with_gt_on_the_trigger(scans) -> None:
    ego = _scanned(lambda rng: render_ego("drill", rng, task="press", scans=scans))
    heat = ego.heatmaps["press"]
    assert ego.region_masks["press"].sum() >= 25 and heat.max() == pytest.approx(1.0)
    assert heat[ego.tool_mask].sum() / heat.sum() >= 0.99
    # the scan's texture shows: many colours on the tool, not one albedo
    colours = np.unique(ego.image[ego.tool_mask] // 16, axis=0)
    assert len(colours) > 30
    # the GT peak lies within the trigger's radius of its anchor
    v, u = np.unravel_index(np.argmax(heat), heat.shape)
    anchor = ego.T_world_tool[:3, :3] @ ego.tool.regions["press"].anchor + ego.T_world_tool[:3, 3]
    from gaafdex_core.geometry import backproject_pixels, transform_point

    p = transform_point(ego.T_world_camera, backproject_pixels(
        ego.depth_m, np.array([u]), np.array([v]), ego.intrinsics)[0])
    assert np.linalg.norm(p - anchor) <= ego.tool.regions["press"].radius + 0.005


def test_rgbd_scenes_of_the_scan_among_clutter(scans) -> None:
    """The scene renderer (benchmarks/crops.py --scans) draws the scan; its GT stays on it."""
    def scene(rng):
        capture, ego = render_scene_sample("drill", ("press",), rng, "scan", clutter=(2, 3),
                                           scans=scans)
        assert capture.depth_m.shape == ego.depth_m.shape and capture.tool == "drill"
        return ego

    ego = _scanned(scene)
    heat = ego.heatmaps["press"]
    assert heat.max() == pytest.approx(1.0) and heat[ego.tool_mask].sum() / heat.sum() >= 0.99
    assert ego.clutter_tool_mask.shape == ego.tool_mask.shape


def test_exocentric_hand_on_the_scan_without_passing_through(scans) -> None:
    exo = _scanned(lambda rng: render_exo("drill", "press", rng, scans=scans))
    assert exo.placement.penetration_m <= MAX_PENETRATION_M
    assert exo.placement.finger == "index"


def test_without_scans_the_generator_is_unchanged() -> None:
    a = make_tool("drill", np.random.default_rng(3))
    b = make_tool("drill", np.random.default_rng(3), ())
    assert [p.size for p in a.parts] == [p.size for p in b.parts]


def test_dataset_with_a_scan(scans, tmp_path: Path) -> None:
    m = generate_dataset(tmp_path / "d", per_pair=2, seed=0, pairs=[("press", "drill")],
                         workers=1, progress=False, scans=scans)
    assert m["scans"] == [str(YAML.resolve())] and m["images"] == 5


def test_bad_scan_files_are_named(tmp_path: Path, shared: Path) -> None:
    good = YAML.read_text()
    mesh = (YAML.parent / good.split("mesh: ")[1].split("\n")[0]).resolve()
    cases = [
        (good.replace("tool: drill", "tool: hovercraft"), "tool"),
        (good.replace("finger: index}\n  # the handle", "finger: elbow}\n  # the handle"),
         "regions.press.finger"),
        ("\n".join(x for x in good.splitlines() if not x.strip().startswith("hold:")),
         "regions"),
        (good.replace(good.split("mesh: ")[1].split("\n")[0], "nowhere.obj"), "mesh"),
        ("tool: [unclosed", None),
    ]
    for i, (text, field) in enumerate(cases):
        p = tmp_path / f"bad{i}.yaml"
        p.write_text(text.replace(good.split("mesh: ")[1].split("\n")[0], str(mesh))
                     if field != "mesh" else text)
        with pytest.raises(InputError) as err:
            load_scan(p)
        assert str(p) in str(err.value)
        if field:
            assert f"'{field}'" in str(err.value), err.value


def test_an_untextured_mesh_is_drawn_in_its_colour(shared: Path, tmp_path: Path) -> None:
    """The tool library's light YCB mustard bottle has no texture image: the generator draws
    it in its YAML's colour (a bad colour or unknown units is one line naming the field)."""
    yaml = Path(__file__).parents[3] / "data" / "tools" / "ycb_006_mustard_bottle.yaml"
    spec = load_scan(yaml)
    assert spec.mesh.image is None and spec.mesh.rgb == (0.93, 0.78, 0.12)
    assert sorted(spec.mesh.vertices.max(0) - spec.mesh.vertices.min(0)) == pytest.approx(
        [0.067, 0.097, 0.191], abs=0.002)  # metres (units: m)
    ego = _scanned(lambda rng: render_ego("bottle", rng, task="open", scans=(str(yaml),)))
    rgb = ego.image[ego.tool_mask].astype(float)
    assert (rgb[:, 0] > rgb[:, 2] + 40).mean() > 0.8  # yellow: red well above blue
    mesh = (yaml.parent / yaml.read_text().split("mesh: ")[1].split("\n")[0]).resolve()
    text = yaml.read_text().replace(yaml.read_text().split("mesh: ")[1].split("\n")[0],
                                    str(mesh))
    for bad, field in ((text.replace("[0.93, 0.78, 0.12]", "[0.9, 2, 0.1]"), "colour"),
                       (text.replace("units: m", "units: furlong"), "units"),
                       (text.replace("units: m", "units: [m]"), "units")):
        p = tmp_path / f"{field}.yaml"
        p.write_text(bad)
        with pytest.raises(InputError, match=f"'{field}'"):
            load_scan(p)
