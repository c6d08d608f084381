"""The review session without a browser: edits, undo/reset, locking, resume, crash safety,
picking, colours, export, and bad input."""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from gaafdex_app.predictions import PredictionCache
from gaafdex_app.scenes import SceneCloud, scan_scenes
from gaafdex_app.session import ReviewSession
from gaafdex_core.capture import load_capture_folder
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.io import read_color, read_heatmap
from gaafdex_core.records import ConflictError, ReviewStore, record_id
from gaafdex_core.render import blend_heat
from gaafdex_core.taxonomy import gesture_for

SCENES = ("drill_press_hold", "mouse_click")


@pytest.fixture
def predictions(fake_predictor):
    return PredictionCache(fake_predictor)


@pytest.fixture
def scenes(sample_scene_copies):
    return sample_scene_copies(SCENES)


def session(scenes, out, predictions, operator="op"):
    return ReviewSession(scan_scenes(scenes), ReviewStore(out), predictions, operator=operator)


def saved(out, capture_id, task):
    return json.loads((Path(out) / "records" / f"{record_id(capture_id, task)}.json").read_text())


def test_object_and_tool_choices_rerun_the_proposal_and_are_recorded(scenes, tmp_path,
                                                                      predictions):
    s = session(scenes, tmp_path / "rev", predictions)
    s.open_scene(0, "press")  # drill_press_hold: the capture names the drill
    objects = s.objects()
    assert objects.objects, "the sample scene has candidates"
    assert s.choice == "auto" and s.tool == "drill"
    assert s.proposal.object["id"] == objects.objects[0].id  # the fake takes the largest
    assert s.state.grasp.gesture_id == gesture_for("press", "drill")
    s.choose("whole")
    assert s.proposal.object is None and saved(tmp_path / "rev", "drill_press_hold",
                                               "press")["object"] is None
    last = objects.objects[-1]
    s.choose(str(last.id))
    u, v = s.state.grasp.contact_pixel
    assert last.mask[v, u] and s.proposal.object["id"] == last.id
    rec = saved(tmp_path / "rev", "drill_press_hold", "press")
    assert rec["object"] == {"id": last.id, "box": list(last.box)}
    s.choose(tool=None, keep_tool=False)  # unknown: the model's gesture
    assert s.tool is None and saved(tmp_path / "rev", "drill_press_hold", "press")["tool"] is None
    with pytest.raises(InputError, match="tool"):
        s.choose(tool="cup", keep_tool=False)
    with pytest.raises(InputError, match="object"):
        s.choose("99")
    s.undo()  # back to the drill
    assert s.tool == "drill" and s.proposal.object["id"] == last.id
    s.accept()
    # reopened, the record comes back on its object with its tool
    t = session(scenes, tmp_path / "rev", predictions)
    t.open_scene(0, "press")
    assert t.choice == str(last.id) and t.tool == "drill" and t.status == "accepted"
    # a contact moved off the object puts the grasp on what is under it
    outside = np.argwhere(~last.mask & t.capture.valid_depth & ~np.any(
        [o.mask for o in objects.objects], axis=0))[0]
    t.move_contact((int(outside[1]), int(outside[0])))
    assert t.state.object is None


def test_open_edit_undo_reset(scenes, tmp_path, predictions):
    s = session(scenes, tmp_path / "rev", predictions)
    s.open_scene(0, "press")
    assert s.task == "press" and s.state.heatmap_source == "model"
    proposed = s.state.grasp
    start_gesture = s.state.grasp.gesture_id
    other = 0 if start_gesture != 0 else 1
    s.set_gesture(other)
    assert s.state.grasp.gesture_id == other
    # the wrist is re-solved: the functional fingertip sits on the contact
    assert np.linalg.norm(s.fingertip_world() - s.contact_world()) < 1e-6
    rec = saved(tmp_path / "rev", s.capture.capture_id, "press")
    assert rec["status"] == "draft" and rec["grasp"]["gesture_id"] == other
    assert rec["proposed"]["gesture_id"] == start_gesture
    s.set_joint("R_index_proximal_joint", 0.9)
    assert s.state.grasp.joints["R_index_proximal_joint"] == pytest.approx(0.9)
    assert s.undo() and s.state.grasp.joints["R_index_proximal_joint"] != pytest.approx(0.9)
    assert s.undo() and s.state.grasp.gesture_id == start_gesture
    assert not s.undo()
    assert s.state.grasp == proposed
    s.set_finger("middle")
    s.reset()
    assert s.state.grasp == proposed and not s.is_modified()
    assert s.undo() and s.state.grasp.functional_finger == "middle"  # reset itself is undoable
    with pytest.raises(InputError, match="functional_finger"):
        s.set_finger("sixth")
    with pytest.raises(InputError, match="R_index_proximal_joint"):
        s.set_joint("R_index_proximal_joint", 5.0)


def test_the_wrist_set_by_hand_overrides_the_solve(scenes, tmp_path, predictions):
    s = session(scenes, tmp_path / "rev", predictions)
    s.open_scene(0, "press")
    T = s.state.grasp.T_world_hand.copy()
    T[:3, 3] += [0.01, -0.02, 0.03]
    s.set_wrist(T)
    rec = saved(tmp_path / "rev", s.capture.capture_id, "press")
    assert np.allclose(rec["grasp"]["T_world_hand"], T)
    assert np.linalg.norm(s.fingertip_world() - s.contact_world()) == pytest.approx(
        np.linalg.norm([0.01, -0.02, 0.03]), abs=1e-9)  # the tip moved with the wrist
    assert s.accept().status == "corrected"
    assert s.undo() and s.undo()
    assert np.allclose(s.state.grasp.T_world_hand, s.proposal.grasp.T_world_hand)


def test_accept_reject_and_corrected_heatmap(scenes, tmp_path, predictions):
    out = tmp_path / "rev"
    s = session(scenes, out, predictions)
    s.open_scene(0, "press")
    rec = s.accept()
    assert rec.status == "accepted" and rec.revision >= 1 and rec.heatmap_source == "model"
    assert (out / rec.heatmap_path).exists()  # the model's heatmap, which it stands for
    assert s.progress()[0] == 1
    # a click moves the contact: a corrected heatmap centred on it, the hand re-solved
    cloud = SceneCloud(s.capture, 20_000)
    T = s.capture.T_world_camera
    target = (s.capture.width // 2 + 40, s.capture.height // 2 + 30)
    cand = np.flatnonzero((np.abs(cloud.pixels - target) <= 2).all(axis=1))
    assert cand.size
    p = cloud.points[cand[0]]
    origin = T[:3, 3]
    assert s.pick_contact(cloud, origin, p - origin)
    u, v = s.state.grasp.contact_pixel
    assert abs(u - cloud.pixels[cand[0]][0]) <= 3 and abs(v - cloud.pixels[cand[0]][1]) <= 3
    assert np.unravel_index(np.argmax(s.state.heatmap), s.state.heatmap.shape) == (v, u)
    assert np.linalg.norm(s.fingertip_world() - s.contact_world()) < 1e-6
    rec = s.accept()
    assert rec.status == "corrected" and rec.heatmap_source == "corrected"
    png = out / rec.heatmap_path
    assert png.exists()
    s.open_scene(1, "click")
    with pytest.raises(InputError, match="reason"):
        s.reject("  ")
    rec = s.reject("heatmap on the cable")
    assert rec.status == "rejected" and rec.reject_reason == "heatmap on the cable"
    assert s.next_unreviewed() is not None  # drill hold is still open
    assert (s.scene_index, s.task) == (0, "hold")
    s.skip()
    done, total = s.progress()
    assert done == total == 3 and s.next_unreviewed() is None


def test_two_operators_never_overwrite_each_other(scenes, tmp_path, predictions):
    out = tmp_path / "rev"
    a = session(scenes, out, predictions, "alice")
    b = session(scenes, out, predictions, "bob")
    a.open_scene(0, "press")
    b.open_scene(0, "press")
    a.set_gesture(3)
    with pytest.raises(ConflictError, match="alice"):
        b.set_gesture(5)
    rec = saved(out, a.capture.capture_id, "press")
    assert rec["operator"] == "alice" and rec["grasp"]["gesture_id"] == 3
    b.open_task("press")  # reload: bob now sees alice's change and can go on
    assert b.state.grasp.gesture_id == 3
    assert a.status_of(0, "press") == "draft"
    b.accept()
    assert saved(out, b.capture.capture_id, "press")["operator"] == "bob"
    assert a.status_of(0, "press") == "corrected"  # alice's panel sees bob's save
    assert a.progress()[0] == 1


def test_resume_after_restart(scenes, tmp_path, predictions):
    out = tmp_path / "rev"
    s = session(scenes, out, predictions)
    s.open_scene(0, "press")
    s.set_finger("ring")
    s.accept()
    s.open_scene(0, "hold")
    s.set_gesture(2)  # a draft, not finished
    # "restart": new store and session objects over the same folder
    t = session(scenes, out, predictions)
    t.open_scene(0, "press")
    assert t.status == "corrected" and t.state.grasp.functional_finger == "ring"
    assert t.revision >= 1
    t.open_scene(0, "hold")
    assert t.status == "draft" and t.state.grasp.gesture_id == 2
    # a new tab starts at the first scene × task without a final record
    assert session(scenes, out, predictions).next_unreviewed() == (0, "hold")
    t.set_gesture(4)  # continues from the saved revision, no conflict
    assert saved(out, t.capture.capture_id, "hold")["grasp"]["gesture_id"] == 4


def test_a_crash_in_the_middle_of_a_save_loses_nothing(scenes, tmp_path, predictions,
                                                      monkeypatch):
    out = tmp_path / "rev"
    s = session(scenes, out, predictions)
    s.open_scene(0, "press")
    s.set_gesture(3)
    before = (out / "records" / "drill_press_hold__press.json").read_bytes()

    def crash(*a, **k):
        raise OSError("disk vanished")

    monkeypatch.setattr(os, "replace", crash)  # dies after writing the temporary file
    with pytest.raises(OSError, match="disk vanished"):
        s.set_gesture(6)
    monkeypatch.undo()
    assert (out / "records" / "drill_press_hold__press.json").read_bytes() == before
    assert not [p for p in (out / "records").iterdir() if p.name.startswith(".")]
    t = session(scenes, out, predictions)
    t.open_scene(0, "press")
    assert t.state.grasp.gesture_id == 3


def test_export_round_trip(scenes, tmp_path, predictions):
    out = tmp_path / "rev"
    s = session(scenes, out, predictions)
    s.open_scene(0, "press")
    s.set_gesture(3)
    s.accept()
    s.open_scene(1, "click")
    s.reject("wrong part")
    s.open_scene(0, "hold")
    s.set_finger("middle")  # a draft: not exported
    paths = export(ReviewStore(out))
    table = pq.read_table(paths["parquet"]).to_pylist()
    assert [r["record_id"] for r in table] == ["drill_press_hold__press", "mouse_click__click"]
    row = table[0]
    assert row["status"] == "corrected" and row["gesture_id"] == 3
    assert row["proposed_gesture_id"] != 3 or row["proposed_functional_finger"]
    rec = saved(out, "drill_press_hold", "press")
    assert row["contact_camera"] == pytest.approx(rec["grasp"]["contact_camera"])
    assert json.loads(row["joints_json"]) == pytest.approx(rec["grasp"]["joints"])
    assert table[1]["reject_reason"] == "wrong part"
    coco = json.loads(paths["coco"].read_text())
    assert len(coco["annotations"]) == 2
    # a record on an object is exported as the object's crop, the keypoint in its pixels
    crop = row["export_crop"]
    assert row["object_box"] == rec["object"]["box"] and crop is not None
    u, v = rec["grasp"]["contact_pixel"]
    assert coco["annotations"][0]["keypoints"] == [u - crop[0], v - crop[1], 2]
    image = read_color(paths["root"] / row["export_image"])
    gt = read_heatmap(paths["root"] / row["export_heatmap"])
    assert image.shape[:2] == gt.shape == (crop[3] - crop[1], crop[2] - crop[0])
    assert coco["categories"][0]["keypoints"] == ["functional_fingertip"]  # once
    for image in coco["images"]:  # each names a file the export holds
        assert (paths["root"] / image["file_name"]).is_file()
    assert [r["contact_pixel"] for r in table] == [
        saved(out, "drill_press_hold", "press")["grasp"]["contact_pixel"],
        saved(out, "mouse_click", "click")["grasp"]["contact_pixel"]]


def test_colours_and_picking(scenes):
    cap = load_capture_folder(scenes / "drill_press_hold")
    cloud = SceneCloud(cap, 5_000)
    assert len(cloud.points) == len(cloud.pixels) == 5_000
    full, _ = cloud.full_cloud()
    assert len(full) > 5_000 == len(np.unique(cloud.pixels, axis=0))
    heat = np.zeros((cap.height, cap.width), np.float32)
    heat[:, : cap.width // 2] = 1.0
    rgb = cloud.colors(heat, "rgb", 0.8)
    assert np.array_equal(rgb, cap.color[cloud.pixels[:, 1], cloud.pixels[:, 0]])
    over = cloud.colors(heat, "heat_over_rgb", 0.5)
    left = cloud.pixels[:, 0] < cap.width // 2
    assert np.array_equal(over[~left], rgb[~left])  # cold points keep their colour
    assert not np.array_equal(over[left], rgb[left])
    only = cloud.colors(heat, "heat", 0.5)
    assert (only[left] == only[left][0]).all()  # one hot colour (JET red end)
    assert only[left][0][0] > 100 and only[left][0][2] < 50
    with pytest.raises(InputError, match="colour mode"):
        blend_heat(rgb, heat[0, : len(rgb)], "sepia", 1.0)
    # a ray away from the cloud hits nothing; one through a displayed point hits its pixel
    T = cap.T_world_camera
    assert cloud.pick(T[:3, 3], -(cloud.points.mean(0) - T[:3, 3])) is None
    for i in (100, 2_500, 4_900):
        hit = cloud.pick(T[:3, 3], cloud.points[i] - T[:3, 3])
        assert hit is not None
        assert np.abs(np.subtract(hit, cloud.pixels[i])).max() <= 1


def copy_scene(scenes, name, new_id):
    """A copy of a scene folder under another capture id."""
    shutil.copytree(scenes / name, scenes / new_id)
    meta = json.loads((scenes / new_id / "camera.json").read_text())
    (scenes / new_id / "camera.json").write_text(json.dumps(dict(meta, capture_id=new_id)))
    return scenes / new_id


def test_a_capture_with_broken_images_is_passed_over(scenes, tmp_path, predictions):
    bad = copy_scene(scenes, "mouse_click", "zz_broken")
    (bad / "depth.png").write_bytes(b"not a png")
    entries = scan_scenes(scenes)  # camera.json only: the broken image is not read yet
    broken = next(e for e in entries if e.folder == bad)
    assert broken.error is None and broken.tasks == ("click",)
    s = ReviewSession(entries, ReviewStore(tmp_path / "rev"), predictions)
    with pytest.raises(InputError, match=r"depth\.png"):
        s.open_scene(entries.index(broken))
    assert "depth.png" in s.captures.error(broken)
    s.open_scene(0, "press")
    assert s.state is not None
    for _ in range(3):  # every readable pair finished; the broken scene is passed over
        s.skip()
        found = s.next_unreviewed()
        assert found is None or found[0] != entries.index(broken)
    assert s.next_unreviewed() is None


def test_the_scan_lists_a_broken_camera_json_and_refuses_two_equal_ids(scenes):
    bad = copy_scene(scenes, "mouse_click", "yy_bad_json")
    (bad / "camera.json").write_text('{"width": 640, "height": "tall"')
    entry = next(e for e in scan_scenes(scenes) if e.folder == bad)
    assert "camera.json" in entry.error and entry.review_tasks() == ()
    shutil.rmtree(bad)
    shutil.copytree(scenes / "mouse_click", scenes / "mouse_click_copy")  # same capture_id
    with pytest.raises(InputError, match="capture_id") as err:
        scan_scenes(scenes)
    assert "mouse_click_copy" in str(err.value) and "mouse_click" in str(err.value)


def test_captures_and_proposals_are_cached_within_bounds(scenes, fake_predictor):
    from gaafdex_app.scenes import CaptureCache

    for k in range(5):
        copy_scene(scenes, "mouse_click", f"m{k}")
    entries = scan_scenes(scenes)
    captures = CaptureCache(capacity=3)
    first = captures.get(entries[0])
    assert captures.get(entries[0]) is first  # decoded once while cached
    for e in entries[1:]:
        captures.get(e)
    assert len(captures) == 3 and captures.get(entries[0]) is not first
    cache = PredictionCache(fake_predictor, capacity=4)
    for e in entries:
        cache.get(captures.get(e), "click")
        cache.get(captures.get(e), "click")
    assert len(cache) == 4 and len(fake_predictor.calls) == len(entries)
    assert cache.cached(entries[-1].capture_id, "click")
    assert not cache.cached(entries[0].capture_id, "click")


def test_no_model_raises_a_clear_error_but_the_capture_opens(scenes, tmp_path):
    cache = PredictionCache(None, unavailable="checkpoint missing.json: no such file")
    s = session(scenes, tmp_path / "rev", cache)
    with pytest.raises(InputError, match="no such file"):
        s.open_scene(0, "press")
    assert s.capture is not None and s.state is None


def test_precomputed_proposals_are_read_and_the_model_proposes_the_rest(scenes, tmp_path,
                                                                         fake_predictor):
    from gaafdex_app.predictions import AUTO, default_tool
    from gaafdex_core.batch import write_item
    from gaafdex_core.objects import find_objects

    cap = load_capture_folder(scenes / "drill_press_hold")
    batch = tmp_path / "batch"
    prop, maps = fake_predictor.predict(cap, "press", objects=find_objects(cap), tool="drill")
    prop.checkpoint = "batch-ckpt sha256:123"
    write_item(batch, prop, maps["fine"])
    fake_predictor.calls.clear()
    cache = PredictionCache(fake_predictor, precomputed=batch)
    got, heat = cache.get(cap, "press", AUTO, default_tool(cap, "press"))
    assert fake_predictor.calls == [] and got.source == f"batch {batch}"
    assert np.abs(heat - maps["fine"]).max() <= 1e-5 and got.grasp == prop.grasp
    cache.get(cap, "hold", AUTO, default_tool(cap, "hold"))  # not in the batch: the model
    assert fake_predictor.calls == [(cap.capture_id, "hold")]
    s = ReviewSession(scan_scenes(scenes), ReviewStore(tmp_path / "rev"), cache)
    s.open_scene(0, "press")
    rec = s.accept()
    assert rec.proposal_source == f"batch {batch}" and rec.checkpoint == "batch-ckpt sha256:123"
    s.open_task("hold")
    rec = s.accept()
    assert rec.proposal_source == "model" and rec.checkpoint == fake_predictor.version


def test_the_proposal_cache_is_bounded_by_its_bytes(scenes, fake_predictor):
    from gaafdex_app.predictions import WHOLE

    cap = load_capture_folder(scenes / "drill_press_hold")
    per = cap.height * cap.width * 4
    cache = PredictionCache(fake_predictor, capacity=1000, max_bytes=5 * per)
    for task in ("hold", "press", "click", "clamp", "grip", "open"):
        for tool in (None, "drill"):
            cache.get(cap, task, WHOLE, tool)
    assert len(cache) == 5 and cache.cached_bytes == 5 * per


def queue_calibration():
    """A real calibration that reads the task score alone (the fake's varies per pair)."""
    from tests.fakes import one_part_calibration

    return one_part_calibration()


def test_next_unreviewed_follows_the_confidence_order_and_the_filter(sample_scene_copies,
                                                                     tmp_path):
    from tests.fakes import FakePredictor

    folder = sample_scene_copies(("drill_press_hold", "mouse_click", "kettle_click_hold",
                                  "cup_hold"))
    predictions = PredictionCache(FakePredictor(calibration=queue_calibration()))
    s = session(folder, tmp_path / "rev", predictions)
    pairs = s.pairs()
    s.open_scene(*pairs[0])  # only the first is scored: the others follow in folder order
    s.set_order("doubtful")
    assert s.scored() == 1 and s.ordered_pairs() == pairs
    for i, t in pairs:  # every proposal made once: every pair scored
        s.open_scene(i, t)
    conf = {p: s.confidence_of(*p) for p in pairs}
    assert len(set(conf.values())) == len(pairs), "the fake's scores differ per pair"
    doubtful = sorted(pairs, key=conf.__getitem__)
    assert s.ordered_pairs() == doubtful
    s.open_scene(*doubtful[0])
    visited = [doubtful[0]]
    while (found := s.next_unreviewed()) is not None and found != doubtful[0]:
        visited.append(found)
        s.accept()
    assert visited == doubtful  # most doubtful first, each once
    s.set_order("sure")
    assert s.ordered_pairs() == doubtful[::-1]
    s.set_order("folder", below=0.5)
    assert s.ordered_pairs() == [p for p in pairs if conf[p] < 0.5]
    with pytest.raises(InputError, match="queue order"):
        s.set_order("alphabetical")
    with pytest.raises(InputError, match="below"):
        s.set_order("folder", below=1.5)
    rec = saved(tmp_path / "rev", s.scenes[doubtful[1][0]].capture_id, doubtful[1][1])
    assert rec["confidence"]["probability"] == pytest.approx(conf[doubtful[1]], abs=1e-4)


def test_batch_proposals_order_the_queue_before_the_model_runs(sample_scene_copies,
                                                               tmp_path):
    from gaafdex_core.batch import write_item
    from gaafdex_core.capture import load_capture_folder as load
    from tests.fakes import FakePredictor

    folder = sample_scene_copies(("drill_press_hold", "mouse_click"))
    fake = FakePredictor(calibration=queue_calibration())
    entries = scan_scenes(folder)
    batch = tmp_path / "batch"
    for e in entries:
        cap = load(e.folder)
        for task in e.review_tasks():
            proposal, maps = fake.predict(cap, task)
            write_item(batch, proposal, maps["fine"])
    fake.calls.clear()
    predictions = PredictionCache(fake, precomputed=batch)
    s = ReviewSession(entries, ReviewStore(tmp_path / "rev"), predictions)
    s.set_order("doubtful")
    assert s.scored() == len(s.pairs()) and fake.calls == []  # read, not proposed
    order = s.ordered_pairs()
    probs = [s.confidence_of(*p) for p in order]
    assert probs == sorted(probs)
