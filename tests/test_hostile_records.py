"""Hostile input, the review folder (issue 10): what an operator's folder contains after
months — records that cannot be read, ids that would reach file paths, corrupt images,
bombs, concurrent exports — nothing is lost and nothing is written outside it."""

import json
import math

import pyarrow.parquet as pq
import pytest
from conftest import png_header_only
from fakes import FakePredictor

from gaafdex_app.predictions import PredictionCache
from gaafdex_app.scenes import scan_scenes
from gaafdex_app.session import UNDO_STEPS, ReviewSession
from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.records import ReviewStore


def broken_records(store: ReviewStore, good) -> dict[str, str]:
    """Beside ``good``: a truncated record, one of an unknown schema, one with an extra key."""
    text = json.dumps(good.to_json())
    files = {"trunc__press": text[: len(text) // 2],
             "future__press": json.dumps(dict(good.to_json(), schema_version=9)),
             "extra__press": json.dumps(dict(good.to_json(), surprise=1))}
    for rid, body in files.items():
        store.path(rid).write_text(body)
    return files


def test_unreadable_records_are_set_aside_never_deleted(tmp_path, record_factory):
    store = ReviewStore(tmp_path)
    good = store.save(record_factory("press", "accepted"), expected_revision=0)
    files = broken_records(store, good)
    assert store.statuses() == {good.record_id: "accepted"}  # the rest still lists
    assert set(store.unreadable) == set(files)
    assert "schema_version" in store.unreadable["future__press"]
    rows = pq.read_table(export(store)["parquet"])
    assert rows.column("record_id").to_pylist() == [good.record_id]
    moved = store.set_aside_unreadable()
    assert set(moved) == set(files)
    for rid, body in files.items():
        assert not store.path(rid).exists()
        kept = list(store.set_aside_dir.glob(f"{rid}.*.json"))
        assert len(kept) == 1 and kept[0].read_text() == body  # byte for byte
        assert kept[0].with_suffix(".reason.txt").read_text().strip() == moved[rid]


def test_a_session_sets_aside_the_record_it_cannot_read(sample_scene_copies, tmp_path):
    scenes = sample_scene_copies(["mouse_click"])
    store = ReviewStore(tmp_path / "rev")
    store.path("mouse_click__click").write_text('{"schema_version": 3, "grasp": [')
    s = ReviewSession(scan_scenes(scenes), store, PredictionCache(FakePredictor()))
    s.open_scene(0, "click")
    assert s.state is not None and s.status == "draft" and "set aside" in s.notices[0]
    assert s.accept().status == "accepted"  # and the record can be reviewed afresh
    assert len(list(store.set_aside_dir.glob("mouse_click__click.*.json"))) == 1


@pytest.mark.parametrize("capture_id", ["../../x", "a[1]", "with space", ".hidden", "x" * 200,
                                        "", "a/b"])
def test_capture_ids_that_would_reach_paths_are_refused(capture_id, sample_scene_copies,
                                                        capture_factory):
    scenes = sample_scene_copies(["mouse_click"])
    meta = json.loads((scenes / "mouse_click/camera.json").read_text())
    (scenes / "mouse_click/camera.json").write_text(json.dumps(dict(meta,
                                                                    capture_id=capture_id)))
    entry = scan_scenes(scenes)[0]
    if capture_id:  # "" falls back to the folder's name, which is safe
        assert entry.error and "capture_id" in entry.error
    cap = capture_factory()
    with pytest.raises(InputError, match="capture_id"):
        RGBDCapture(cap.color, cap.depth_m, cap.intrinsics, capture_id=capture_id or "/")


def test_importers_make_safe_ids(tmp_path):
    import numpy as np

    from gaafdex_core.capture import import_capture

    src = tmp_path / "my scan [1].npz"
    np.savez(src, image=np.zeros((4, 4, 3), np.uint8), depth=np.ones((4, 4), np.float32),
             K=np.array([[5.0, 0, 2], [0, 5.0, 2], [0, 0, 1]]))
    assert import_capture(src).capture_id == "my_scan__1_"


def bad_nan_pose(rec):
    rec["grasp"]["T_world_hand"][0][3] = math.nan


def bad_gesture(rec):
    rec["grasp"]["gesture_id"] = 99


def bad_joints(rec):
    rec["proposed"]["joints"] = {}


def bad_pixel(rec):
    rec["grasp"]["contact_pixel"] = "12, 40"


def bad_revision(rec):
    rec["revision"] = "3"


def bad_heatmap_path(rec):
    rec["heatmap_path"] = "/etc/passwd"


def bad_traversal_heatmap(rec):
    rec["heatmap_path"] = "heatmaps/../../../outside.png"


def bad_record_id(rec):
    rec["record_id"] = "../elsewhere__press"


def bad_seconds(rec):
    rec["seconds_spent"] = -1


@pytest.mark.parametrize("spoil, field", [
    (bad_nan_pose, "grasp.T_world_hand"), (bad_gesture, "grasp.gesture_id"),
    (bad_joints, "proposed.joint"), (bad_pixel, "grasp.contact_pixel"),
    (bad_revision, "revision"), (bad_heatmap_path, "heatmap_path"),
    (bad_traversal_heatmap, "heatmap_path"), (bad_record_id, "record_id"),
    (bad_seconds, "seconds_spent")], ids=lambda x: getattr(x, "__name__", x))
def test_record_fields_are_checked_when_read(spoil, field, tmp_path, record_factory):
    store = ReviewStore(tmp_path)
    rec = store.save(record_factory("press", "accepted"), expected_revision=0)
    obj = json.loads(json.dumps(rec.to_json()))
    spoil(obj)
    store.path(rec.record_id).write_text(json.dumps(obj, allow_nan=True))
    with pytest.raises(InputError, match=f"field '{field}"):
        store.load(rec.record_id)
    assert export(store)["parquet"].exists()  # the export goes on without it
    assert rec.record_id in store.unreadable


def test_undo_history_is_bounded(sample_scene_copies, tmp_path):
    s = ReviewSession(scan_scenes(sample_scene_copies(["mouse_click"])),
                      ReviewStore(tmp_path / "rev"), PredictionCache(FakePredictor()))
    s.open_scene(0, "click")
    for k in range(UNDO_STEPS + 20):
        s.set_joint("R_index_proximal_joint", 0.2 + 0.001 * k)
    undone = 0
    while s.undo():
        undone += 1
    assert undone == UNDO_STEPS


def test_a_decompression_bomb_is_refused_from_its_header(sample_scene_copies, tmp_path):
    import cv2
    import numpy as np

    from gaafdex_core.capture import load_capture_folder
    from gaafdex_core.io import header_size, image_size, read_color

    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(png_header_only(30_000, 30_000))
    assert bomb.stat().st_size < 100
    assert image_size(bomb) == (30_000, 30_000)  # from the header, nothing decoded
    with pytest.raises(InputError, match=r"bomb.png: field 'color': expected an image of at "
                       r"most 100,000,000 pixels.*30000×30000"):
        read_color(bomb)
    _, jpg = cv2.imencode(".jpg", np.zeros((37, 53, 3), np.uint8))
    assert header_size(jpg.tobytes()) == (53, 37)
    scene = sample_scene_copies(["mouse_click"]) / "mouse_click"
    (scene / "color.png").write_bytes(png_header_only(6_000, 4_000))  # under the limit
    with pytest.raises(InputError, match=r"color.png: field 'color': expected the capture's "
                       r"size 640×480 \(W×H\), got '6000×4000'"):
        load_capture_folder(scene)  # refused before decoding 24 million pixels


def test_concurrent_exports_and_a_reader_never_see_a_torn_file(tmp_path, record_factory):
    import threading

    store = ReviewStore(tmp_path)
    for task in ("press", "hold", "click"):
        store.save(record_factory(task, "accepted"), expected_revision=0)
    export(store)
    errors: list[BaseException] = []

    def exporter() -> None:
        try:
            for _ in range(15):
                export(ReviewStore(tmp_path))
        except BaseException as err:
            errors.append(err)

    def reader() -> None:
        try:
            for _ in range(60):
                assert pq.read_table(tmp_path / "export/corrections.parquet").num_rows == 3
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=f) for f in (exporter, exporter, exporter, reader)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert not [p for p in (tmp_path / "export").rglob(".*") if p.is_file()]  # no temp left


def test_nothing_is_written_outside_the_review_folder(sample_scene_copies, tmp_path,
                                                      record_factory):
    scenes = sample_scene_copies(["mouse_click", "drill_press_hold"])
    out = tmp_path / "deep" / "rev"
    store = ReviewStore(out)
    good = record_factory("press", "accepted")
    hostile = []
    for change in ({"capture_id": "../../escape", "record_id": "../../escape__press"},
                   {"heatmap_path": "/etc/passwd", "status": "accepted"},
                   {"heatmap_path": "heatmaps/../../../../outside.png"},
                   {"record_id": "x__press", "capture_id": "x/../../y"}):
        obj = dict(good.to_json(), **change)
        name = f"hostile{len(hostile)}__press"
        store.path(name).write_text(json.dumps(obj))
        hostile.append(name)

    def outside() -> set:
        return {p for p in tmp_path.rglob("*") if out not in p.parents and p != out}

    before = {p: p.stat().st_mtime_ns for p in outside() if p.is_file()}
    s = ReviewSession(scan_scenes(scenes), ReviewStore(out), PredictionCache(FakePredictor()))
    assert s.next_unreviewed() is not None
    s.accept()
    s.next_unreviewed()
    s.skip()
    export(ReviewStore(out))
    assert {p: p.stat().st_mtime_ns for p in outside() if p.is_file()} == before
    fresh = ReviewStore(out)
    fresh.statuses()
    assert set(hostile) <= set(fresh.unreadable)


def test_a_capture_too_large_to_decode_does_not_stop_the_app(sample_scene_copies, tmp_path):
    """The scan reads camera.json only; the bomb is refused from its header when opened, and
    listed with the reason, while the other scenes are reviewed."""
    from gaafdex_app.server import ReviewApp

    scenes = sample_scene_copies(["mouse_click", "cup_hold"])
    (scenes / "cup_hold" / "color.png").write_bytes(png_header_only(30_000, 30_000))
    app = ReviewApp(scenes, out=tmp_path / "rev", port=0, prefetch=True, verbose=False,
                    predictor=FakePredictor())
    try:
        assert app.url.startswith("http://127.0.0.1:")
        bomb = next(e for e in app.scenes if e.folder.name == "cup_hold")
        for _ in range(2):  # the first read (this call's or the prefetch's), then the cache's
            with pytest.raises(InputError, match="at most 100,000,000 pixels"):
                app.captures.get(bomb)
        assert "30000×30000" in app.captures.error(bomb)
        good = next(e for e in app.scenes if e.folder.name == "mouse_click")
        assert app.captures.get(good).width == 640
    finally:
        app.stop()
