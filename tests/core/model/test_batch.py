"""Batch prediction over a folder: features once per image, every capture × task written,
resumable after a kill, equal to single predictions, and sharded by torchrun ranks."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import SAMPLE_SCENES

from gaafdex_core.batch import capture_folders, item_done, item_paths, predict_folder, read_item
from gaafdex_core.capture import import_capture
from gaafdex_core.objects import Target, find_objects
from gaafdex_core.predict import Predictor
from gaafdex_core.taxonomy import TASKS, gesture_for

SCENES = ("drill_press_hold", "mouse_click", "cup_hold")


@pytest.fixture
def folder(sample_scene_copies):
    return sample_scene_copies(SCENES)


def test_six_tasks_cost_one_backbone_pass_per_image(real_predictor):
    cap = import_capture(SAMPLE_SCENES / "kettle_click_hold")
    before = real_predictor.backbone_images
    for task in TASKS:
        real_predictor.target_maps(cap, task, [Target()])
    assert real_predictor.backbone_images - before == 1


def test_batch_writes_every_item_equal_to_single_predictions(folder, tmp_path,
                                                            backbone_weights):
    # fp32: on a CPU with native bf16 (AMX) the autocast path's rounding depends on the
    # batch's composition, which is not what this test is about
    batch = Predictor(batch_size=8, autocast=False)
    out = tmp_path / "props"
    summary = predict_folder(batch, capture_folders([folder]), TASKS, out, batch_size=3,
                             workers=2, progress=False)
    assert summary.written == len(SCENES) * len(TASKS) and not summary.failed
    # every call runs the backbone itself
    single = Predictor(feature_cache=0, batch_size=1, autocast=False)
    for name in SCENES:
        cap = import_capture(folder / name)
        for task in ("hold", "click"):
            prop, heat = read_item(out, cap.capture_id, task)
            tool = cap.tool if cap.tool and gesture_for(task, cap.tool) is not None else None
            ref, maps = single.predict(cap, task, objects=find_objects(cap), tool=tool)
            assert np.abs(heat - maps["fine"]).max() <= 1e-5
            assert prop.grasp.contact_pixel == ref.grasp.contact_pixel
            assert prop.grasp.gesture_id == ref.grasp.gesture_id
            assert prop.checkpoint == batch.version and prop.object["id"] == ref.object["id"]
            assert prop.confidence["probability"] is not None  # the demo's calibration
            assert abs(prop.confidence["probability"] - ref.confidence["probability"]) < 1e-3
            assert prop.confidence["weakest"] == ref.confidence["weakest"]
    again = predict_folder(batch, capture_folders([folder]), TASKS, out, progress=False)
    assert again.written == 0 and again.skipped == len(SCENES) * len(TASKS)
    assert again.backbone_images == 0


def test_a_killed_run_resumes_without_recomputing_or_half_written_items(folder, tmp_path,
                                                                       backbone_weights):
    out = tmp_path / "props"
    cmd = [sys.executable, "-m", "gaafdex_core.cli", "predict", str(folder), "--tasks", "all",
           "--out", str(out), "--batch-size", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    end = time.monotonic() + 300
    while time.monotonic() < end and len(list(out.glob("*/*.json"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    done = sorted(out.glob("*/*.json"))
    assert 3 <= len(done) < len(SCENES) * len(TASKS)
    for js in done:  # every item that exists is whole: its JSON parses, its heatmap is there
        json.loads(js.read_text())
        assert item_paths(out, js.parent.name, js.stem)[1].exists()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"skipped {len(done)} already done" in r.stdout
    assert f"predicted {len(SCENES) * len(TASKS) - len(done)} items" in r.stdout
    assert "most doubtful first" in r.stdout  # what to review first, from every item
    version = Predictor().version
    assert all(item_done(out, n, t, version) for n in SCENES for t in TASKS)


def test_two_torchrun_ranks_give_the_items_of_one_process(folder, tmp_path, backbone_weights):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    one, two = tmp_path / "one", tmp_path / "two"
    base = ["-m", "gaafdex_core.cli", "predict", str(folder), "--tasks", "hold", "press",
            "--quiet"]
    r = subprocess.run([sys.executable, *base, "--out", str(one)], capture_output=True,
                       text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2",
                        *base, "--out", str(two)], capture_output=True, text=True,
                       timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    assert "over 2 shard(s)" in r.stdout
    items = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file())
    assert items == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    assert len(items) == 2 * len(SCENES) * 2
    for name in SCENES:
        for task in ("hold", "press"):
            (a, ha), (b, hb) = read_item(one, name, task), read_item(two, name, task)
            assert a.grasp.contact_pixel == b.grasp.contact_pixel
            assert a.grasp.gesture_id == b.grasp.gesture_id and a.object["id"] == b.object["id"]
            assert np.abs(ha - hb).max() <= 2e-5  # one 16-bit step: batching's float noise
