import json

import numpy as np
import pytest

from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.cli import main
from gaafdex_core.data.synth.dataset import generate_dataset
from gaafdex_core.evaluate import evaluate, format_table
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT
from gaafdex_core.taxonomy import gesture_for

SAMPLE_SCENES = sample_scenes_dir()
SCENES = sorted(p for p in (SAMPLE_SCENES).iterdir() if p.is_dir())


def check_complete(p: dict, task: str):
    assert p["task"] == task and p["model"].startswith("GAAF-Dex")
    assert len(p["gesture_scores"]) == 14 and abs(sum(p["gesture_scores"]) - 1) < 1e-4
    g = p["grasp"]
    # a known tool fixes the gesture through FAH's table; else the model's
    want = gesture_for(task, p["tool"]) if p["tool"] else None
    assert g["gesture_id"] == (want if want is not None else int(np.argmax(p["gesture_scores"])))
    assert len(g["joints"]) == 6 and len(g["contact_world"]) == 3
    assert np.asarray(g["T_world_hand"]).shape == (4, 4)


@pytest.mark.parametrize("scene", SCENES, ids=[s.name for s in SCENES])
def test_predict_every_sample_scene(scene, capsys, backbone_weights):
    task = json.loads((scene / "camera.json").read_text())["tasks"][0]
    assert main(["predict", str(scene), "--task", task, "--json"]) == 0
    check_complete(json.loads(capsys.readouterr().out), task)


@pytest.mark.parametrize("name", ["graspnet_scene", "6dofgraspnet/blue_mug.npz",
                                  "6dofgraspnet/mustard.npz"])
def test_predict_real_captures(shared, tmp_path, name, capsys, backbone_weights):
    src = shared / "reference/rgbd" / name
    assert main(["capture", "import", str(src), "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    assert main(["predict", str(tmp_path / "c"), "--task", "hold", "--json"]) == 0
    check_complete(json.loads(capsys.readouterr().out), "hold")


def test_maps_are_heatmaps_at_the_image_size(real_predictor):
    predictor = real_predictor
    from gaafdex_core.capture import load_capture_folder

    cap = load_capture_folder(SCENES[0])
    m = predictor.maps(cap.color, "hold")
    assert m["fine"].shape == (cap.height, cap.width)
    assert 0 <= m["fine"].min() and m["fine"].max() <= 1 and m["fine"].max() > 0.9


def bad(tmp_path, capsys, args):
    code = main([str(a) for a in args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("gaafdex: error: ")
    return err[0]


def test_predict_fails_cleanly(tmp_path, capsys):
    scene = SCENES[0]
    for suffix in (".json", ".safetensors"):
        (tmp_path / f"corrupt{suffix}").write_bytes(
            DEMO_CHECKPOINT.with_suffix(suffix).read_bytes()[:100])
    msg = bad(tmp_path, capsys, ["predict", scene, "--task", "hold", "--checkpoint",
                                 tmp_path / "corrupt"])
    assert "corrupt.json" in msg
    meta = json.loads(DEMO_CHECKPOINT.with_suffix(".json").read_text())
    meta["architecture"] = "resnet50-cam"
    (tmp_path / "other.json").write_text(json.dumps(meta))
    (tmp_path / "other.safetensors").write_bytes(
        DEMO_CHECKPOINT.with_suffix(".safetensors").read_bytes())
    msg = bad(tmp_path, capsys, ["predict", scene, "--task", "hold", "--checkpoint",
                                 tmp_path / "other"])
    assert "field 'architecture'" in msg
    msg = bad(tmp_path, capsys, ["predict", scene, "--task", "juggle"])
    assert "field '--task'" in msg


def test_demo_checkpoint_beats_the_baselines(tmp_path, backbone_weights):
    """On a fresh synthetic test split (another seed than the one it was trained on)."""
    generate_dataset(tmp_path / "data", per_pair=2, seed=12345, splits=["test"], workers=1,
                     progress=False)
    r = evaluate(tmp_path / "data", grid_png=tmp_path / "grid.png", latency_runs=2)
    fine, coarse, prior = r["fine"], r["coarse_only_baseline"], r["centred_prior_baseline"]
    assert fine["KLD"] < prior["KLD"] and fine["NSS"] > prior["NSS"]
    assert fine["NSS"] > coarse["NSS"]
    ga = r["gesture_accuracy"]  # the paper's table: task × tool cells, AA rows and columns
    assert sum(len(row) for row in ga["cells"].values()) == 17
    assert len(ga["aa_per_task"]) == 6 and len(ga["aa_per_tool"]) == 12
    assert ga["aa"] == pytest.approx(np.mean([c["accuracy"] for row in ga["cells"].values()
                                              for c in row.values()]))
    assert fine["degenerate"] == 0 and fine["scored"] == r["images"]
    table = format_table(r)
    assert "| AA |" in table and "task \\ tool" in table
    assert (tmp_path / "grid.png").stat().st_size > 10_000
