"""Batch proposals that are mixed, broken after the fact or hostile (issue 32): never skipped
as done, never served; refused with a note, and the model proposes instead. And an export
that cannot read a record says so."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from gaafdex_app.predictions import AUTO, PredictionCache, default_tool
from gaafdex_app.scenes import scan_scenes
from gaafdex_app.session import ReviewSession
from gaafdex_core.batch import item_done, item_paths, read_item, write_heat16, write_item
from gaafdex_core.capture import load_capture_folder
from gaafdex_core.cli import main
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.objects import find_objects
from gaafdex_core.records import ReviewStore

CKPT = "batch-ckpt sha256:123"


@pytest.fixture
def item(sample_scene_copies, tmp_path, fake_predictor):
    """A batch folder holding one finished item (the drill scene, press)."""
    scenes = sample_scene_copies(["drill_press_hold"])
    cap = load_capture_folder(scenes / "drill_press_hold")
    prop, maps = fake_predictor.predict(cap, "press", objects=find_objects(cap), tool="drill")
    prop.checkpoint = CKPT
    batch = tmp_path / "batch"
    write_item(batch, prop, maps["fine"])
    fake_predictor.calls.clear()
    return scenes, cap, batch, maps["fine"]


def spoil_json(batch, cap, change):
    js, _ = item_paths(batch, cap.capture_id, "press")
    obj = json.loads(js.read_text())
    change(obj)
    js.write_text(json.dumps(obj))


def heat_of_another_run(batch, cap, heat):
    write_heat16(item_paths(batch, cap.capture_id, "press")[1], np.roll(heat, 40, axis=1))


def truncated_png(batch, cap, heat):
    png = item_paths(batch, cap.capture_id, "press")[1]
    png.write_bytes(png.read_bytes()[:200])


def json_cut_short(batch, cap, heat):
    js = item_paths(batch, cap.capture_id, "press")[0]
    js.write_text(js.read_text()[:300])


def top_pixels_outside(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o.update(top_pixels=[[cap.width + 5, 3]]))


def top_pixels_negative(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o.update(top_pixels=[[-1, 3]]))


def top_pixels_text(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o.update(top_pixels=[["10", "3"]]))


def contact_far_outside(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o["grasp"].update(contact_pixel=[5000, 5000]))


def gesture_scores_text(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o.update(gesture_scores=["0.1"] * 14))


def non_rigid_pose(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o["grasp"]["T_world_hand"][0].__setitem__(0, 2.0))


def singular_pose(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o["grasp"].update(T_world_hand=[[0.0] * 4] * 4))


def joint_as_text(batch, cap, heat):
    spoil_json(batch, cap, lambda o: o["grasp"]["joints"].update(
        {next(iter(o["grasp"]["joints"])): "0.5"}))


SPOILS = [heat_of_another_run, truncated_png, json_cut_short, top_pixels_outside,
          top_pixels_negative, top_pixels_text, contact_far_outside, gesture_scores_text,
          non_rigid_pose, singular_pose, joint_as_text]


@pytest.mark.parametrize("spoil", SPOILS, ids=lambda f: f.__name__)
def test_a_spoilt_batch_item_is_refused_and_the_model_proposes(spoil, item, tmp_path,
                                                               fake_predictor):
    scenes, cap, batch, heat = item
    size = (cap.width, cap.height)
    assert item_done(batch, cap.capture_id, "press", CKPT, size)
    spoil(batch, cap, heat)
    assert not item_done(batch, cap.capture_id, "press", CKPT, size)  # proposed again
    cache = PredictionCache(fake_predictor, precomputed=batch)
    s = ReviewSession(scan_scenes(scenes), ReviewStore(tmp_path / "rev"), cache)
    s.open_scene(0, "press")
    assert fake_predictor.calls == [(cap.capture_id, "press")]  # the model proposed
    assert s.proposal.source.startswith("model (the batch's proposal was refused: ")
    assert any("refused" in n for n in s.notices)  # and the operator is told
    rec = s.accept()
    assert ReviewStore(tmp_path / "rev").load(rec.record_id) is not None  # it reads back


def test_a_mixed_item_names_its_files(item):
    _, cap, batch, heat = item
    heat_of_another_run(batch, cap, heat)
    with pytest.raises(InputError, match=r"press.heat.png: field 'heatmap_sha256'"):
        read_item(batch, cap.capture_id, "press")


def test_an_export_names_the_records_it_cannot_read(item, tmp_path, fake_predictor):
    scenes, cap, _batch, _ = item
    store = ReviewStore(tmp_path / "rev")
    s = ReviewSession(scan_scenes(scenes), store, PredictionCache(fake_predictor))
    s.open_scene(0, "press")
    s.accept()
    s.open_task("hold")
    s.accept()
    path = store.path(f"{cap.capture_id}__hold")
    obj = json.loads(path.read_text())
    obj["grasp"]["T_world_hand"][0][0] = 2.0  # spoilt on disk after the fact
    path.write_text(json.dumps(obj))
    paths = export(store)
    assert pq.read_metadata(paths["parquet"]).num_rows == paths["rows"] == 1
    assert list(paths["skipped"]) == [f"{cap.capture_id}__hold"]
    assert "T_world_hand" in paths["skipped"][f"{cap.capture_id}__hold"]
    on_disk = json.loads(paths["skipped_path"].read_text())
    assert on_disk["rows"] == 1 and list(on_disk["unreadable"]) == list(paths["skipped"])
    assert path.exists()  # nothing the operator saved is deleted


def test_a_record_that_would_not_read_back_is_not_saved(item, tmp_path, fake_predictor):
    scenes, cap, _, _ = item
    store = ReviewStore(tmp_path / "rev")
    s = ReviewSession(scan_scenes(scenes), store, PredictionCache(fake_predictor))
    s.open_scene(0, "press")
    bad = s.state.grasp.T_world_hand.copy()
    bad[0, 0] = 2.0
    object.__setattr__(s.state.grasp, "T_world_hand", bad)
    with pytest.raises(InputError, match="T_world_hand"):
        s.accept()
    assert not store.path(f"{cap.capture_id}__press").exists()


@pytest.mark.parametrize("args, flag", [(["--shard", ""], "--shard"),
                                        (["--device", "cuda:99"], "--device")])
def test_batch_flags_are_one_line(args, flag, item, tmp_path, capfd):
    scenes, _, _, _ = item
    code = main(["predict", str(scenes), "--tasks", "press", "--out", str(tmp_path / "o"),
                 *args])
    err = capfd.readouterr().err
    assert code == 2 and err.count("\n") == 1 and flag in err, err


def test_the_defaults_still_serve_a_good_item(item, tmp_path, fake_predictor):
    _scenes, cap, batch, heat = item
    cache = PredictionCache(fake_predictor, precomputed=batch)
    got, served = cache.get(cap, "press", AUTO, default_tool(cap, "press"))
    assert fake_predictor.calls == [] and got.source == f"batch {batch}"
    assert np.abs(served - heat).max() <= 1e-5
