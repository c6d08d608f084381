"""The review app in a real browser: Debian's Chromium driven by Playwright (software WebGL,
so clouds are small and waits patient)."""

import hashlib
import json
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--use-angle=swiftshader"]
from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.hand import DEFAULT_URDF
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT

SAMPLE_SCENES = sample_scenes_dir()
REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                reason="Debian's chromium is not installed (scripts/test.sh "
                                "installs it)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(cond, timeout=60.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    from gaafdex_app.server import ReviewApp

    root = tmp_path_factory.mktemp("app")
    scenes = root / "scenes"
    for name in ("drill_press_hold", "mouse_click"):
        shutil.copytree(SAMPLE_SCENES / name, scenes / name)
    broken = scenes / "zz_broken"
    shutil.copytree(scenes / "mouse_click", broken)
    (broken / "color.png").write_bytes(b"\x89PNG truncated")
    # a hand URDF that lacks a joint: the app says so and shows the bundled hand
    urdf = DEFAULT_URDF.read_text()
    bad_urdf = root / "bad_hand.urdf"
    bad_urdf.write_text(urdf.replace('name="R_pinky_proximal_joint"', 'name="R_pinky_joint_x"'))
    app = ReviewApp(scenes, out=root / "reviews", hand_urdf=bad_urdf, port=free_port(),
                    max_points=20_000, prefetch=False, verbose=False)
    yield app
    app.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def open_page(browser, app):
    before = set(app.views)
    context = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
    page = context.new_page()
    page.goto(app.url)
    page.get_by_role("button", name="Accept").wait_for(timeout=90_000)
    new = wait_until(lambda: set(app.views) - before, what="the tab's view")
    view = app.views[new.pop()]
    wait_until(lambda: view.session.state is not None and view.cloud_handle is not None,
               what="the first proposal")
    return page, view


def canvas_pixels(page) -> np.ndarray:
    import cv2

    png = page.locator("canvas").first.screenshot()
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


def choose(page, label, option):
    page.get_by_role("combobox", name=label).click()
    page.get_by_role("option", name=option, exact=True).click()


@pytest.fixture(scope="module")
def first(browser, app):
    return open_page(browser, app)


def test_page_loads_and_the_canvas_renders(first, app):
    page, view = first
    time.sleep(4)  # a few software-rendered frames
    img = canvas_pixels(page)
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert img.std() > 20  # not a blank canvas
    assert len(np.unique(img.reshape(-1, 3) // 16, axis=0)) > 40
    # bad input is reported in the page, and the rest works
    page.get_by_text("unreadable capture zz_broken").wait_for(timeout=10_000)
    page.get_by_text("showing the bundled Inspire hand", exact=False).first.wait_for()
    assert view.session.capture.capture_id == "drill_press_hold"


def test_choosing_a_task_changes_the_heatmap_and_the_hand(first):
    page, view = first
    task = view.session.task
    other = next(t for t in ("press", "hold") if t != task)
    colors = view.cloud_handle.colors.copy()
    wrist = np.asarray(view.session.state.T_world_hand).copy()
    joints = dict(view.session.state.joints)
    time.sleep(2)
    shot = canvas_pixels(page)
    choose(page, "Task", other)
    wait_until(lambda: view.session.task == other and view.session.state is not None,
               what=f"task {other}")
    assert not np.array_equal(view.cloud_handle.colors, colors)  # the heatmap changed
    moved = not np.allclose(view.session.state.T_world_hand, wrist)
    assert moved or view.session.state.joints != joints  # the hand changed
    assert np.allclose(view.wrist.position, view.session.state.T_world_hand[:3, 3])
    time.sleep(4)
    after = canvas_pixels(page)
    assert np.abs(after.astype(int) - shot.astype(int)).mean() > 0.5  # the page shows it
    assert page.get_by_role("combobox", name="Task").input_value() == other


def test_accept_writes_a_record(first, app):
    page, view = first
    page.get_by_role("button", name="Accept").click()
    rid = f"{view.session.capture.capture_id}__{view.session.task}"
    path = app.store.path(rid)
    rec = json.loads(wait_until(
        lambda: path.exists() and '"accepted"' in path.read_text() and path.read_text(),
        what="the record"))
    assert rec["status"] == "accepted" and rec["task"] == view.session.task
    assert rec["capture_id"] == "drill_press_hold" and rec["tool"] == "drill"
    assert rec["schema_version"] == 2 and rec["revision"] >= 1 and rec["utc_time"]
    assert rec["heatmap_source"] == "model" and rec["heatmap_path"]
    assert Path(rec["capture_path"]).name == "drill_press_hold"
    assert rec["grasp"] == rec["proposed"]
    assert len(rec["grasp"]["joints"]) == 6 and len(rec["grasp"]["T_world_hand"]) == 4
    assert rec["model"].startswith("GAAF-Dex") and rec["operator"].startswith("operator")
    weights = (DEMO_CHECKPOINT.with_suffix(".safetensors")).read_bytes()
    assert rec["checkpoint"].endswith(f"sha256:{hashlib.sha256(weights).hexdigest()[:12]}")
    page.get_by_text("Reviewed 1 / 3", exact=False).wait_for(timeout=10_000)


def test_export_downloads_a_parquet_file(first, app, tmp_path):
    page, _ = first
    with page.expect_download(timeout=30_000) as info:
        page.get_by_role("button", name="Export").click()
    target = tmp_path / "download.parquet"
    info.value.save_as(target)
    rows = pq.read_table(target).to_pylist()
    saved = [r for r in app.store.all() if r.status != "draft"]
    assert [r["record_id"] for r in rows] == [r.record_id for r in saved]
    for row, rec in zip(rows, saved, strict=True):
        assert row["status"] == rec.status and row["gesture_id"] == rec.grasp.gesture_id
        assert row["contact_camera"] == pytest.approx(rec.grasp.contact_camera)
        assert json.loads(row["joints_json"]) == pytest.approx(rec.grasp.joints)
    assert target.read_bytes() == (app.store.root / "export" / "corrections.parquet").read_bytes()


def test_a_second_browser_has_its_own_panel(first, browser, app):
    page1, view1 = first
    page2, view2 = open_page(browser, app)
    assert view2 is not view1
    scene1 = page1.get_by_role("combobox", name="Scene").input_value()
    choose(page2, "Scene", next(lbl for lbl in view2._label_to_index
                                if lbl.startswith("mouse_click")))
    wait_until(lambda: view2.session.capture.capture_id == "mouse_click", what="scene switch")
    assert view1.session.capture.capture_id == "drill_press_hold"
    time.sleep(1)
    assert page1.get_by_role("combobox", name="Scene").input_value() == scene1
    assert page2.get_by_role("combobox", name="Scene").input_value().startswith("mouse_click")
    gesture1 = view1.session.state.gesture_id
    label1 = page1.get_by_role("combobox", name="Gesture").input_value()
    other = next(g for g in view2.gesture_labels
                 if not g.startswith(f"{view2.session.state.gesture_id} ·"))
    choose(page2, "Gesture", other)
    wait_until(lambda: view2.gesture_dd.value == other and view2.session.state.gesture_id
               == int(other.split(" ")[0]), what="gesture change")
    time.sleep(1)
    assert view1.session.state.gesture_id == gesture1
    assert page1.get_by_role("combobox", name="Gesture").input_value() == label1
    assert page2.get_by_role("combobox", name="Gesture").input_value() == other


def test_keyboard_shortcuts_accept_and_next(first, app):
    page, view = first
    wait_until(lambda: view.session.state is not None, what="an open record")
    here = (view.session.scene_index, view.session.task)
    rid = f"{view.session.capture.capture_id}__{view.session.task}"
    page.get_by_text("GAAF-Dex review").click()  # focus the page, not the cloud
    page.keyboard.press("Shift+A")
    wait_until(lambda: app.store.status(rid) == "accepted", what="Shift+A accepting")
    page.keyboard.press("Shift+N")
    wait_until(lambda: (view.session.scene_index, view.session.task) != here,
               what="Shift+N opening the next unreviewed")
    assert app.store.status(f"{view.session.capture.capture_id}__{view.session.task}") in (
        None, "draft")


def test_a_click_on_the_cloud_moves_the_contact(first, app):
    page, view = first
    wait_until(lambda: view.session.state is not None, what="an open record")
    before = view.session.state.contact_pixel
    rid = f"{view.session.capture.capture_id}__{view.session.task}"
    time.sleep(2)
    box = page.locator("canvas").first.bounding_box()
    # the camera looks at the contact: a click beside the centre lands on the cloud nearby
    page.mouse.click(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.55)
    wait_until(lambda: view.session.state.contact_pixel != before
               and view.session.state.heatmap_source == "corrected", what="the contact moving")
    s = view.session
    assert np.linalg.norm(s.fingertip_world() - s.contact_world()) < 1e-6  # the hand followed
    assert np.allclose(view.contact.position, s.contact_world(), atol=1e-4)
    rec = json.loads(wait_until(lambda: '"corrected"' in app.store.path(rid).read_text()
                                and app.store.path(rid).read_text(), what="the saved click"))
    assert rec["grasp"]["fingertip_pixel"] == list(s.state.contact_pixel)
    assert rec["heatmap_path"] and (app.store.root / rec["heatmap_path"]).exists()
