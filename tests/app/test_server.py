"""The review server without a browser: start-up checks and bad input at start-up."""

import json
import shutil
import socket

import pytest

from gaafdex_app.server import ReviewApp, main
from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.hand import DEFAULT_URDF

SAMPLE_SCENES = sample_scenes_dir()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def scenes(tmp_path):
    shutil.copytree(SAMPLE_SCENES / "mouse_click", tmp_path / "scenes" / "mouse_click")
    return tmp_path / "scenes"


def test_another_host_needs_an_explicit_flag(capsys, scenes):
    assert main(["--scenes", str(scenes), "--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err
    assert "--allow-remote" in err and "no authentication" in err


def test_bad_scene_folder_is_a_clear_start_up_error(capsys, tmp_path):
    assert main(["--scenes", str(tmp_path / "nowhere"), "--port", str(free_port())]) == 2
    err = capsys.readouterr().err
    assert "nowhere" in err and "--scenes" in err
    (tmp_path / "empty").mkdir()
    assert main(["--scenes", str(tmp_path / "empty"), "--port", str(free_port())]) == 2
    assert "at least one capture folder" in capsys.readouterr().err


def test_missing_checkpoint_keeps_serving_with_the_reason(scenes, tmp_path, capsys):
    app = ReviewApp(scenes, checkpoint=tmp_path / "missing.json", out=tmp_path / "rev",
                    port=free_port(), verbose=False)
    try:
        assert app.url.startswith("http://127.0.0.1:")
        assert app.predictions.wait_loaded(60)  # the model loads while the page is served
        assert "missing" in app.startup_message and "no model" in app.startup_message
        assert app.predictions.model is None
        assert "missing" in capsys.readouterr().err
    finally:
        app.stop()


@pytest.mark.slow
def test_the_gesture_source_reaches_the_model(scenes, tmp_path):
    """``--gesture-from tool``: the app's model takes its gesture from the tool classifier
    where no tool is chosen (Predictor's ``gesture_from``)."""
    app = ReviewApp(scenes, out=tmp_path / "rev", port=free_port(), verbose=False,
                    prefetch=False, gesture_from="tool")
    try:
        assert app.predictions.wait_loaded(120)
        assert app.predictions.model is not None
        assert app.predictions.model.gesture_from == "tool"
    finally:
        app.stop()


def test_urdf_missing_a_joint_falls_back_to_the_bundled_hand(scenes, tmp_path, fake_predictor):
    urdf = DEFAULT_URDF.read_text()
    bad = tmp_path / "hand.urdf"
    bad.write_text(urdf.replace('name="R_thumb_proximal_yaw_joint"', 'name="R_thumb_yaw"'))
    app = ReviewApp(scenes, out=tmp_path / "rev", hand_urdf=bad, port=free_port(),
                    verbose=False, prefetch=False, predictor=fake_predictor)
    try:
        assert "hand.urdf" in app.startup_message
        assert "R_thumb_proximal_yaw_joint" in app.startup_message
        assert "bundled Inspire hand" in app.startup_message
        assert app.hand.urdf_path != bad
    finally:
        app.stop()


def test_two_captures_with_one_id_are_refused_at_start_up(scenes, capsys):
    shutil.copytree(scenes / "mouse_click", scenes / "mouse_click_2")
    assert main(["--scenes", str(scenes), "--port", str(free_port())]) == 2
    err = capsys.readouterr().err
    assert "capture_id" in err and "mouse_click_2" in err


def test_the_prefetch_fills_the_cache_in_the_background(scenes, tmp_path, fake_predictor):
    for k in range(3):
        shutil.copytree(scenes / "mouse_click", scenes / f"m{k}")
        meta = json.loads((scenes / f"m{k}/camera.json").read_text())
        (scenes / f"m{k}/camera.json").write_text(json.dumps(dict(meta, capture_id=f"m{k}")))
    app = ReviewApp(scenes, out=tmp_path / "rev", port=free_port(), verbose=False,
                    predictor=fake_predictor)
    try:
        import time

        end = time.monotonic() + 30
        while len(app.predictions) < 4 and time.monotonic() < end:
            time.sleep(0.05)
        assert sorted(fake_predictor.calls) == [("m0", "click"), ("m1", "click"),
                                                ("m2", "click"), ("mouse_click", "click")]
    finally:
        app.stop()


def test_a_bag_is_reviewed_frame_by_frame_and_records_name_its_frames(tmp_path,
                                                                      fake_predictor):
    from bags import write_bag

    from gaafdex_app.session import ReviewSession
    from gaafdex_core.capture import import_capture

    mug = import_capture(SAMPLE_SCENES / "real_blue_mug")
    bag = write_bag(tmp_path / "rec.bag", mug, frames=9, hz=10.0)
    app = ReviewApp(bag, out=tmp_path / "rev", port=free_port(), verbose=False,
                    predictor=fake_predictor, prefetch=False, bag_every=4)
    try:
        assert [s.capture_id for s in app.scenes] == [
            f"rec_{1_700_000_000_000_000_000 + k * 400_000_000}" for k in range(3)]
        session = ReviewSession(app.scenes, app.store, app.predictions, captures=app.captures)
        for index in range(3):  # the recording as a sequence: one record per frame
            session.open_scene(index, "hold")
            rec = session.accept()
            assert rec.capture_origin["bag"] == str(bag.resolve())
            assert rec.capture_origin["stamp_ns"] == int(app.scenes[index].capture_id[4:])
            assert abs(rec.capture_origin["time_s"] - 0.4 * index) < 1e-6
    finally:
        app.stop()
    folders = sorted(p.name for p in (tmp_path / "rev/bag_frames").iterdir())
    # a second start reads the cache, not the bag
    stamp = (tmp_path / "rev/bag_frames/.rec.imported.json").stat().st_mtime_ns
    app = ReviewApp(bag, out=tmp_path / "rev", port=free_port(), verbose=False,
                    predictor=fake_predictor, prefetch=False, bag_every=4)
    app.stop()
    assert (tmp_path / "rev/bag_frames/.rec.imported.json").stat().st_mtime_ns == stamp
    assert sorted(p.name for p in (tmp_path / "rev/bag_frames").iterdir()) == folders
