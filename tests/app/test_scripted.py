"""Closing the loop on a small case: scripted corrections through the review session make
the demo checkpoint better on held-out corrected scenes (benchmarks/retrain.py: full size)."""

import numpy as np
import pyarrow.parquet as pq
import pytest
from retrain import retrain_check  # benchmarks/retrain.py (pytest: pythonpath)

from gaafdex_app.predictions import PredictionCache
from gaafdex_app.scripted import main as scripted_main
from gaafdex_app.scripted import read_scene_gt, scripted_review
from gaafdex_core.capture import load_capture_folder
from gaafdex_core.cli import main
from gaafdex_core.data.synth.dataset import tool_scenes
from gaafdex_core.export import export
from gaafdex_core.io import read_color, read_heatmap
from gaafdex_core.objects import find_objects
from gaafdex_core.records import ReviewStore

# tools whose gestures the demo checkpoint gets wrong in rendered scenes, so that there is
# something to correct (the demo of 2026-12-18: 6 gestures fixed in these 18 scene × task
# pairs); re-picked whenever the demo changes (docs/retraining.md)
SCENES = [("kettle", ("hold", "click")), ("flashlight", ("hold", "click")),
          ("knife", ("hold", "clamp"))]
WEAK = [(task, tool) for tool, tasks in SCENES for task in tasks]


def test_fine_tuning_on_corrections_improves_held_out_scenes(tmp_path, backbone_weights):
    r = retrain_check(tmp_path, weak_per_pair=3, eval_per_pair=2, scene_repeats=3,
                      scenes=SCENES, weak_pairs=WEAK, epochs=3, workers=1, progress=False)
    assert r["corrected"] >= 8 and r["gesture_fixed"] >= 4
    before, after = r["before"]["held_out"], r["after"]["held_out"]
    assert before["records"] == after["records"] >= 3
    assert after["fine"]["KLD"] < before["fine"]["KLD"]
    assert after["gesture_accuracy"] > before["gesture_accuracy"]
    # and the original synthetic test split does not get worse by more than the margin
    bt, at = r["before"]["test"], r["after"]["test"]
    assert at["fine"]["KLD"] <= bt["fine"]["KLD"] + 0.1
    assert at["gesture_accuracy"]["overall"] >= bt["gesture_accuracy"]["overall"] - 0.2


def test_the_scripted_operator_chooses_the_tool_among_clutter_and_exports_its_crop(
        tmp_path, fake_predictor):
    scenes = tmp_path / "scenes"
    assert main(["synth", "scenes", "--out", str(scenes), "--seed", "3", "--tools", "kettle",
                 "--repeats", "2", "--clutter", "3", "4", "--look", "real"]) == 0
    assert sorted(p.name for p in scenes.iterdir()) == ["kettle_hold_click_00",
                                                        "kettle_hold_click_01"]
    review = tmp_path / "review"
    op = scripted_review(scenes, review, PredictionCache(fake_predictor), choose_tool=True)
    assert op.seen == 4 and op.contact_fixed >= 1
    rows = pq.read_table(export(ReviewStore(review))["parquet"]).to_pylist()
    assert len(rows) == len(op.corrected) >= 1
    for row in rows:
        folder = scenes / row["capture_id"]
        cap = load_capture_folder(folder)
        gt = read_scene_gt(folder, row["task"])
        found = find_objects(cap).objects
        tool = max(found, key=lambda o: float(gt[o.mask].sum()))
        assert row["object_id"] == tool.id and row["object_box"] == list(tool.box)
        u0, v0, u1, v1 = row["export_crop"]
        ego = read_color(review / "export" / row["export_image"])
        heat = read_heatmap(review / "export" / row["export_heatmap"])
        assert ego.shape[:2] == heat.shape == (v1 - v0, u1 - u0)
        # the corrected heatmap peaks where the GT does, in the crop's pixels
        pv, pu = np.unravel_index(int(np.argmax(heat)), heat.shape)
        assert gt[pv + v0, pu + u0] >= 0.3


def test_synth_scenes_refuses_an_unknown_tool_and_bad_options(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["synth", "scenes", "--out", str(out), "--tools", "hovercraft"]) == 2
    err = capsys.readouterr().err
    assert "--tools" in err and "hovercraft" in err and "kettle" in err
    assert main(["synth", "scenes", "--out", str(out), "--clutter", "5", "2"]) == 2
    assert "--clutter" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["synth", "scenes", "--out", str(out), "--repeats", "0"])
    assert exit_.value.code == 2 and "--repeats" in capsys.readouterr().err
    assert not out.exists()  # nothing written
    # a tool's scene takes all its synthetic tasks
    assert tool_scenes(["drill", "kettle"]) == (("drill", ("hold", "press")),
                                               ("kettle", ("hold", "click")))


def test_the_scripted_command_reviews_with_the_model_and_refuses_bad_input(
        tmp_path, backbone_weights, capsys):
    scenes = tmp_path / "scenes"
    assert main(["synth", "scenes", "--out", str(scenes), "--seed", "5", "--tools", "mouse",
                 "--clutter", "2", "2", "--look", "real"]) == 0
    review = tmp_path / "review"
    assert scripted_main(["--scenes", str(scenes), "--out", str(review), "--choose-tool"]) == 0
    out = capsys.readouterr().out
    assert "1 scene × task pairs seen" in out
    rows = pq.read_table(review / "export" / "corrections.parquet").to_pylist()
    assert all(r["object_id"] is not None and r["task"] == "click" for r in rows)
    (record,) = ReviewStore(review).all()  # made on the chosen object, corrected or not
    assert record.object is not None and record.object["id"] is not None
    assert scripted_main(["--scenes", str(tmp_path / "none"), "--out", str(review)]) == 2
    err = capsys.readouterr().err
    assert "--scenes" in err and "none" in err
    assert scripted_main(["--scenes", str(scenes), "--out", str(review), "--on-part", "0"]) == 2
    assert "--on-part" in capsys.readouterr().err
