"""The review command on hostile input (issue 32): an empty --token, an --out it cannot write,
a FIFO named like a record — one line and exit 2, or the record set aside; never a hang."""

import os
import threading
import time

import pytest
from fakes import FakePredictor

from gaafdex_app.server import ReviewApp, main
from gaafdex_core.records import ReviewStore


def test_an_empty_token_is_refused_not_turned_off(capfd):
    with pytest.raises(SystemExit) as stop:
        main(["--token", ""])
    err = capfd.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "--token" in err, err


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf"])
def test_a_hand_timeout_that_is_not_a_positive_time_is_refused(bad, capfd):
    with pytest.raises(SystemExit) as stop:
        main(["--hand-timeout", bad])
    err = capfd.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "--hand-timeout" in err, err


def test_an_unknown_gesture_source_is_refused(capfd):
    with pytest.raises(SystemExit) as stop:
        main(["--gesture-from", "tools"])
    err = capfd.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "--gesture-from" in err, err


@pytest.mark.parametrize("where", ["a file", "under a file", "proc"])
def test_an_out_it_cannot_write_is_one_line(where, sample_scene_copies, tmp_path, capfd):
    scenes = sample_scene_copies(["mouse_click"])
    (tmp_path / "f").write_text("x")
    out = {"a file": tmp_path / "f", "under a file": tmp_path / "f" / "rev",
           "proc": "/proc/gaafdex-review"}[where]
    assert main(["--scenes", str(scenes), "--out", str(out), "--port", "0"]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "expected a folder" in err, err


def test_a_fifo_named_like_a_record_is_set_aside_not_waited_on(sample_scene_copies, tmp_path):
    scenes = sample_scene_copies(["mouse_click"])
    store = ReviewStore(tmp_path / "rev")
    os.mkfifo(store.path("mouse_click__click"))
    started: dict = {}

    def start():
        started["app"] = ReviewApp(scenes, out=tmp_path / "rev", port=0, prefetch=False,
                                   verbose=False, predictor=FakePredictor())
    t = threading.Thread(target=start, daemon=True)
    t.start()
    t.join(30)
    if t.is_alive():  # unblock the reader so the test process can end
        with open(store.path("mouse_click__click"), "w") as fifo:
            fifo.write("{}")
        pytest.fail("the start-up waited on the FIFO")
    app = started["app"]
    try:
        end = time.monotonic() + 30  # the records are checked once the page is served
        while store.path("mouse_click__click").exists() and time.monotonic() < end:
            time.sleep(0.1)
        assert not store.path("mouse_click__click").exists()
        kept = list(store.set_aside_dir.glob("mouse_click__click.*.json"))
        assert len(kept) == 1 and "FIFO" in kept[0].with_suffix(".reason.txt").read_text()
    finally:
        app.stop()
