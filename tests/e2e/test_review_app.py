"""The review app in a real browser: Debian's Chromium driven by Playwright (software WebGL,
so clouds are small and waits patient).

Each test gets its own server and review folder and a fresh page, drives the page as a person
does (dropdowns, buttons, keys, clicks on the canvas) and checks what the page shows and what
the app writes to disk; it waits on those conditions, never for a fixed time. The model is the
fake predictor (tests/fakes.py), except in the one test about the real checkpoint.
"""

import hashlib
import json
import socket
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from gaafdex_core.hand import DEFAULT_URDF, load_hand
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT
from gaafdex_core.proposal import Grasp
from gaafdex_core.records import ReviewStore

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--use-angle=swiftshader"]
SCENES = ("drill_press_hold", "mouse_click")

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                reason="Debian's chromium is not installed (scripts/test.sh "
                                "installs it)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(cond, timeout=60.0, what="condition"):
    """Poll ``cond`` until it returns something other than None or False (returned), or fail
    after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value is not None and value is not False:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def start_app(scenes, out, predictor, **kw):
    from gaafdex_app.server import ReviewApp

    return ReviewApp(scenes, out=out, port=free_port(), max_points=20_000, prefetch=False,
                     verbose=False, predictor=predictor, **kw)


@pytest.fixture
def review(sample_scene_copies, tmp_path, fake_predictor):
    """A server over two sample scenes and a capture whose colour image is truncated, with
    a hand URDF that lacks a joint (the app says so and shows the bundled hand)."""
    scenes = sample_scene_copies(SCENES)
    broken = scenes / "zz_broken"
    broken.mkdir()
    meta = json.loads((scenes / "mouse_click/camera.json").read_text())
    (broken / "camera.json").write_text(json.dumps(dict(meta, capture_id="zz_broken")))
    (broken / "depth.png").write_bytes((scenes / "mouse_click/depth.png").read_bytes())
    (broken / "color.png").write_bytes(b"\x89PNG truncated")
    bad_urdf = tmp_path / "bad_hand.urdf"
    bad_urdf.write_text(DEFAULT_URDF.read_text().replace('name="R_pinky_proximal_joint"',
                                                         'name="R_pinky_joint_x"'))
    # the hand's link timeout: longer than the hand's 0.3 s, since on a loaded CI machine a
    # read of the simulated hand in this process has been seen to take longer
    app = start_app(scenes, tmp_path / "reviews", fake_predictor, hand_urdf=bad_urdf,
                    hand_timeout_s=2.0)
    yield app
    app.stop()


@pytest.fixture
def contexts(browser):
    """Browser contexts opened by a test, closed after it (each one renders continuously)."""
    opened = []
    yield opened
    for context in opened:
        context.close()


def open_page(contexts, browser, app):
    """A fresh page on the app, once its panel shows a proposal (Accept enabled)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    # a small window: software WebGL's cost grows faster than the canvas (measured on the 2-core
    # machine, a canvas screenshot took 6-19 s at 1280 x 800, ~1 s at 1024 x 640, 0.25 s here)
    context = browser.new_context(viewport={"width": 800, "height": 500}, accept_downloads=True)
    # patient actions: a click waits for the control to be stable, and with software WebGL
    # on a loaded 2-core CPU (two pages drawing at once) that took over 30 s in one CI run
    context.set_default_timeout(90_000)
    contexts.append(context)
    page = context.new_page()
    page.goto(app.url)
    page.get_by_role("button", name="Accept").wait_for(timeout=90_000)
    wait_until(lambda: page.get_by_role("button", name="Accept").is_enabled(),
               what="the first proposal")
    page.get_by_text("this record: draft", exact=False).wait_for(timeout=60_000)
    # viser's notice about software WebGL covers the top left of this small canvas, where
    # tests click on the cloud: closed, as a person would
    notice = page.get_by_role("alert").filter(has_text="Software WebGL rendering detected")
    try:
        notice.wait_for(timeout=15_000)
    except PlaywrightTimeout:
        return page  # not shown (hardware WebGL)
    notice.get_by_role("button").click()
    notice.wait_for(state="detached")
    return page


def canvas_pixels(page) -> np.ndarray:
    import cv2

    png = page.locator("canvas").first.screenshot()
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(int)


def wait_for_drawing(page, before=None, what="the canvas to change"):
    """The canvas once it differs from ``before`` (or from blank) by more than noise."""
    def changed():
        img = canvas_pixels(page)
        if before is None:
            return img if img.std() > 20 else None
        return img if np.abs(img - before).mean() > 0.5 else None
    return wait_until(changed, timeout=90, what=what)


def value(page, label: str) -> str:
    return page.get_by_role("combobox", name=label).input_value()


def text_input(page, label: str):
    """A viser text field by its label (viser does not tie the two together)."""
    return page.get_by_text(label, exact=True).locator(
        "xpath=ancestor::div[.//input][1]").locator("input").first


def choose(page, label, option):
    page.get_by_role("combobox", name=label).click()
    page.get_by_role("option", name=option, exact=True).click()


def object_points(view, obj) -> np.ndarray:
    """The displayed cloud points of an object candidate (world frame)."""
    px = view.cloud.pixels
    return view.cloud.points[obj.mask[px[:, 1], px[:, 0]]]


def steady_camera(view, hold: float = 1.5) -> None:
    """Wait until the page has reported the same camera pose for ``hold`` seconds (a pose
    the server set is echoed by the page after its next frame, which with software WebGL on
    a loaded CPU can take seconds)."""
    def pose():
        cam = view.client.camera
        return np.concatenate([np.asarray(cam.position), np.asarray(cam.wxyz)])

    last, since = pose(), time.monotonic()

    def still():
        nonlocal last, since
        now = pose()
        if not np.allclose(now, last, atol=1e-6):
            last, since = now, time.monotonic()
        return time.monotonic() - since >= hold
    wait_until(still, what="the camera at rest")


def on_screen(page, view, p_world) -> np.ndarray:
    """Where world points (3,) or (N, 3) are drawn on the page, (2,) or (N, 2): the tab's
    camera (viser's: OpenCV axes, vertical field of view) projected onto the canvas."""
    import viser.transforms as vtf

    cam = view.client.camera
    R = vtf.SO3(np.asarray(cam.wxyz)).as_matrix()
    p = (np.asarray(p_world, np.float64) - np.asarray(cam.position)) @ R
    box = page.locator("canvas").first.bounding_box()
    f = box["height"] / 2 / np.tan(cam.fov / 2)
    centre = np.array([box["x"] + box["width"] / 2, box["y"] + box["height"] / 2])
    return centre + f * p[..., :2] / p[..., 2:3]


def scene_id(page_or_label) -> str:
    """The capture id of the open scene (or of a Scene label)."""
    label = page_or_label if isinstance(page_or_label, str) else value(page_or_label, "Scene")
    return label.split(" · ")[0]


def saved(app, scene_label: str, task: str) -> dict | None:
    """The record the app wrote for a scene (by its dropdown label) × task, if any."""
    path = app.store.path(f"{scene_id(scene_label)}__{task}")
    return json.loads(path.read_text()) if path.exists() else None


def test_page_loads_and_the_canvas_renders(browser, contexts, review):
    page = open_page(contexts, browser, review)
    img = wait_for_drawing(page, what="a drawn cloud")
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert len(np.unique(img.reshape(-1, 3) // 16, axis=0)) > 40
    assert value(page, "Scene").startswith("drill_press_hold")
    page.get_by_text("showing the bundled Inspire hand", exact=False).first.wait_for()
    # an unreadable capture is reported in the page when chosen, and the rest works
    choose(page, "Scene", "zz_broken · 0/1 reviewed")
    page.get_by_text("color.png", exact=False).first.wait_for(timeout=30_000)
    wait_until(lambda: value(page, "Scene").startswith("drill_press_hold"),
               what="the open scene kept")
    page.get_by_role("combobox", name="Scene").click()
    page.get_by_role("option", name="zz_broken · unreadable").wait_for(timeout=30_000)
    page.get_by_role("option", name="mouse_click · 0/1 reviewed").click()
    wait_until(lambda: value(page, "Task") == "click", what="the mouse scene's task")
    assert page.get_by_role("button", name="Accept").is_enabled()


def test_choosing_a_task_changes_the_heatmap_and_the_hand(browser, contexts, review):
    page = open_page(contexts, browser, review)
    task = value(page, "Task")
    other = next(t for t in ("press", "hold") if t != task)
    gesture = value(page, "Gesture")
    shot = wait_for_drawing(page, what="a drawn cloud")
    choose(page, "Task", other)
    wait_until(lambda: value(page, "Gesture") != gesture, what="the hand's gesture to change")
    assert value(page, "Task") == other
    wait_for_drawing(page, shot, what="the heatmap and the hand redrawn")


def test_accept_writes_a_record(browser, contexts, review):
    page = open_page(contexts, browser, review)
    scene, task = value(page, "Scene"), value(page, "Task")
    page.get_by_role("button", name="Accept").click()
    page.get_by_text("Reviewed 1 / 4", exact=False).wait_for(timeout=30_000)
    rec = wait_until(lambda: saved(review, scene, task), what="the record")
    assert rec["status"] == "accepted" and rec["task"] == task
    assert rec["capture_id"] == "drill_press_hold" and rec["tool"] == "drill"
    assert rec["schema_version"] == 5 and rec["revision"] >= 1 and rec["utc_time"]
    assert rec["heatmap_source"] == "model" and rec["heatmap_path"]
    assert Path(rec["capture_path"]).name == "drill_press_hold"
    assert rec["grasp"] == rec["proposed"]
    assert value(page, "Gesture").startswith(f"{rec['grasp']['gesture_id']} ·")
    assert rec["model"] == "fake model" and rec["operator"].startswith("operator")


def test_export_downloads_a_parquet_file(browser, contexts, review, tmp_path):
    page = open_page(contexts, browser, review)
    page.get_by_role("button", name="Reject").click()  # no reason: refused in the page
    page.get_by_text("a reason", exact=False).first.wait_for(timeout=30_000)
    text_input(page, "Reject reason").fill("heat on the chuck")
    page.get_by_role("button", name="Reject").click()
    page.get_by_text("Reviewed 1 / 4", exact=False).wait_for(timeout=30_000)
    with page.expect_download(timeout=30_000) as info:
        page.get_by_role("button", name="Export").click()
    target = tmp_path / "download.parquet"
    info.value.save_as(target)
    rows = pq.read_table(target).to_pylist()
    store = ReviewStore(review.store.root)
    final = [r for r in store.all() if r.status != "draft"]
    assert [r["record_id"] for r in rows] == [r.record_id for r in final]
    assert rows[0]["status"] == "rejected" and rows[0]["reject_reason"] == "heat on the chuck"
    assert rows[0]["contact_pixel"] == list(final[0].grasp.contact_pixel)
    assert target.read_bytes() == (store.root / "export" / "corrections.parquet").read_bytes()


def test_a_second_browser_has_its_own_panel(browser, contexts, review):
    page1, page2 = open_page(contexts, browser, review), open_page(contexts, browser, review)
    scene1, gesture1 = value(page1, "Scene"), value(page1, "Gesture")
    page2.get_by_role("combobox", name="Scene").click()
    page2.get_by_role("option", name="mouse_click · 0/1 reviewed").click()
    wait_until(lambda: value(page2, "Task") == "click", what="the scene switch")
    gesture2 = value(page2, "Gesture")
    # the scene's tool gave the gesture (FAH's table), and the panel says so
    page2.get_by_text("Gesture from the tool, mouse", exact=False).wait_for(timeout=60_000)
    page2.get_by_role("combobox", name="Gesture").click()
    other = next(o for o in page2.get_by_role("option").all_inner_texts()
                 if o.strip() and o.strip() != gesture2)
    page2.get_by_role("option", name=other.strip(), exact=True).click()
    rec = wait_until(lambda: saved(review, "mouse_click", "click"), what="page 2's edit")
    assert rec["grasp"]["gesture_id"] == int(other.split(" ")[0])
    assert value(page2, "Gesture") == other.strip()
    page2.get_by_text("Gesture changed by you", exact=False).wait_for(timeout=60_000)
    assert value(page1, "Scene") == scene1 and value(page1, "Gesture") == gesture1
    assert page1.get_by_text("Gesture from", exact=False).count() == 1


def test_keyboard_shortcuts_accept_and_next(browser, contexts, review):
    page = open_page(contexts, browser, review)
    scene, task = value(page, "Scene"), value(page, "Task")
    page.get_by_text("GAAF-Dex review").click()  # focus the page, not the cloud
    page.keyboard.press("Shift+A")
    wait_until(lambda: (saved(review, scene, task) or {}).get("status") == "accepted",
               what="Shift+A accepting")
    page.keyboard.press("Shift+N")  # (the scene's label changes too: it counts the accept)
    here = wait_until(lambda: (now := (scene_id(page), value(page, "Task")))
                      != (scene_id(scene), task) and now, what="Shift+N opening the next")
    assert saved(review, *here) is None


def test_a_click_on_the_cloud_moves_the_contact(browser, contexts, review):
    page = open_page(contexts, browser, review)
    scene, task = value(page, "Scene"), value(page, "Task")
    wait_for_drawing(page, what="a drawn cloud")
    box = page.locator("canvas").first.bounding_box()
    # the camera looks at the contact: a click beside the centre lands on the cloud nearby
    page.mouse.click(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.55)
    rec = wait_until(lambda: (r := saved(review, scene, task)) and
                     r["heatmap_source"] == "corrected" and r, what="the contact moving")
    assert rec["grasp"]["contact_pixel"] != rec["proposed"]["contact_pixel"]
    assert rec["heatmap_path"] and (review.store.root / rec["heatmap_path"]).exists()
    grasp = Grasp.from_json(rec["grasp"])  # the hand followed: its fingertip is on the contact
    assert np.linalg.norm(grasp.fingertip_world(load_hand()) - grasp.contact_world) < 1e-6


def test_on_auto_the_tool_moves_the_grasp_to_that_tools_object(browser, contexts,
                                                              sample_scene_copies, tmp_path):
    from fakes import FakePredictor

    from gaafdex_core.capture import load_capture_folder

    model = FakePredictor(by_tool=True)  # takes the candidate it "recognises" as the tool
    app = start_app(sample_scene_copies(["drill_press_hold"]), tmp_path / "rev", model)
    try:
        page = open_page(contexts, browser, app)
        scene, task = value(page, "Scene"), value(page, "Task")
        assert value(page, "Object") == "auto (best for the task)"
        objects = app.predictions.objects(load_capture_folder(app.scenes[0].folder)).objects
        shot = wait_for_drawing(page, what="a drawn cloud")
        for tool in ("stapler", "drill"):  # press's tools: the fake takes 1, then 0
            choose(page, "Tool", tool)
            want = objects[FakePredictor.tool_choice(tool, len(objects))]
            rec = wait_until(lambda w=want, t=tool: (r := saved(app, scene, task))
                             and r["tool"] == t and r["object"]["id"] == w.id and r,
                             what=f"the record on the {tool}'s object")
            u, v = rec["grasp"]["contact_pixel"]
            assert want.mask[v, u]  # the contact, so the hand, on that object
            assert value(page, "Object") == "auto (best for the task)"
            shot = wait_for_drawing(page, shot, what=f"the heatmap on the {tool}'s object")
    finally:
        app.stop()


def test_an_object_chosen_by_dropdown_and_by_click_moves_the_grasp(browser, contexts, review,
                                                                    tmp_path):
    from gaafdex_core.capture import load_capture_folder

    page = open_page(contexts, browser, review)
    scene, task = value(page, "Scene"), value(page, "Task")
    # the candidates the app shows (the server's own, as the page lists them)
    objects = review.predictions.objects(load_capture_folder(review.scenes[0].folder)).objects
    assert value(page, "Object") == "auto (best for the task)" and value(page, "Tool") == "drill"
    shot = wait_for_drawing(page, what="a drawn cloud")
    # the dropdown: the second candidate (the fake's auto took the first, the largest)
    page.get_by_role("combobox", name="Object").click()
    labels = [o.strip() for o in page.get_by_role("option").all_inner_texts() if o.strip()]
    assert labels[:2] == ["auto (best for the task)", "whole image"]
    assert len(labels) == 2 + len(objects)
    last = objects[1]
    page.get_by_role("option", name=labels[3], exact=True).click()
    rec = wait_until(lambda: (r := saved(review, scene, task)) and r["object"] and
                     r["object"]["id"] == last.id and r, what="the record on the object")
    u, v = rec["grasp"]["contact_pixel"]
    assert last.mask[v, u] and rec["object"]["box"] == list(last.box)
    wait_for_drawing(page, shot, what="the heatmap and the hand on the object")
    # the tool: unknown, then back to the drill (the gesture follows it)
    choose(page, "Tool", "unknown")
    wait_until(lambda: saved(review, scene, task)["tool"] is None, what="the tool unknown")
    choose(page, "Tool", "drill")
    wait_until(lambda: saved(review, scene, task)["tool"] == "drill", what="the drill again")
    # a click on the cloud in "click selects" mode, on candidate 0 where the view shows it
    page.get_by_text("Click selects object", exact=True).click()
    view = next(iter(review.views.values()))
    wait_until(lambda: view.panel.click_selects.value, what="the server in click-selects mode")
    steady_camera(view)
    # a pixel of candidate 0 inside the canvas, near its middle but clear of the wrist's
    # gizmo (a click on a gizmo handle drags it instead of reaching the scene)
    box = page.locator("canvas").first.bounding_box()
    screen = on_screen(page, view, object_points(view, objects[0]))
    inside = ((screen[:, 0] > box["x"] + 10) & (screen[:, 0] < box["x"] + box["width"] - 10) &
              (screen[:, 1] > box["y"] + 10) & (screen[:, 1] < box["y"] + box["height"] - 10))
    assert inside.any(), "candidate 0 is not in the view"
    wrist = on_screen(page, view, view.wrist.position)
    screen = screen[inside]
    clear = screen[np.linalg.norm(screen - wrist, axis=1) > 80]
    assert len(clear), "candidate 0 is behind the wrist's gizmo"
    u, v = clear[np.argmin(np.linalg.norm(clear - np.median(screen, axis=0), axis=1))]
    page.mouse.click(float(u), float(v))
    rec = wait_until(lambda: (r := saved(review, scene, task))["object"]["id"] == 0 and r,
                     what="the clicked object chosen")
    u, v = rec["grasp"]["contact_pixel"]
    assert objects[0].mask[v, u]
    wait_until(lambda: value(page, "Object").startswith("0 ·"), what="the dropdown following")
    page.get_by_role("button", name="Accept").click()
    wait_until(lambda: saved(review, scene, task)["status"] == "accepted", what="accepted")
    with page.expect_download(timeout=30_000) as info:
        page.get_by_role("button", name="Export").click()
    info.value.save_as(tmp_path / "d.parquet")
    row = pq.read_table(tmp_path / "d.parquet").to_pylist()[0]
    assert row["object_id"] == 0 and row["object_box"] == list(objects[0].box)
    assert row["tool"] == "drill" and row["export_crop"] is not None


def test_the_real_checkpoint_is_named_in_the_page_and_the_records(browser, contexts, real_predictor,
                                                                 sample_scene_copies,
                                                                 tmp_path):
    app = start_app(sample_scene_copies(["mouse_click"]), tmp_path / "reviews",
                    real_predictor)
    try:
        page = open_page(contexts, browser, app)
        digest = hashlib.sha256(DEMO_CHECKPOINT.with_suffix(".safetensors").read_bytes()
                                ).hexdigest()[:12]
        page.get_by_text(f"sha256:{digest}", exact=False).first.wait_for(timeout=30_000)
        page.get_by_role("button", name="Accept").click()
        rec = wait_until(lambda: saved(app, "mouse_click", "click"), what="the record")
        assert rec["model"].startswith("GAAF-Dex") and rec["checkpoint"].endswith(digest)
    finally:
        app.stop()


def test_records_that_cannot_be_read_are_set_aside_and_the_rest_works(browser, contexts,
                                                                     review, fake_predictor):
    """A truncated record, one of an unknown schema and one whose capture id would leave
    the folder: the page says they were set aside; the rest is reviewed and exported."""
    from gaafdex_app.server import ReviewApp

    store = review.store
    assert review.predictions.wait_loaded(60)  # the first server has checked its records
    store.path("drill_press_hold__press").write_text('{"schema_version": 3, "grasp"')
    store.path("mouse_click__click").write_text(json.dumps({"schema_version": 42}))
    store.path("x__hold").write_text(json.dumps({"schema_version": 3, "record_id": "x__hold",
                                                 "capture_id": "../../x", "task": "hold"}))
    review.stop()
    app = ReviewApp(review.scenes[0].folder.parent, out=store.root, port=free_port(),
                    max_points=20_000, prefetch=False, verbose=False,
                    predictor=fake_predictor)
    try:
        page = open_page(contexts, browser, app)
        for rid in ("drill_press_hold__press", "mouse_click__click", "x__hold"):
            page.get_by_text(f"record {rid} could not be read", exact=False).first.wait_for(
                timeout=30_000)
        assert len(list(store.set_aside_dir.glob("*.json"))) == 3
        page.get_by_role("button", name="Accept").click()
        page.get_by_text("Reviewed 1 / 4", exact=False).wait_for(timeout=30_000)
        with page.expect_download(timeout=30_000) as info:
            page.get_by_role("button", name="Export").click()
        info.value.save_as(store.root / "download.parquet")
        rows = pq.read_table(store.root / "download.parquet").to_pylist()
        assert [r["status"] for r in rows] == ["accepted"]
    finally:
        app.stop()


def test_the_printed_url_with_a_token_opens_the_panel(browser, contexts, sample_scene_copies,
                                                      tmp_path, fake_predictor):
    app = start_app(sample_scene_copies(["mouse_click"]), tmp_path / "reviews", fake_predictor,
                    token="page-t0ken")
    try:
        page = open_page(contexts, browser, app)  # app.url carries the token
        assert value(page, "Task") == "click"
    finally:
        app.stop()


def plot_canvas(page, title: str):
    """The canvas of one of the Execute panel's uPlot charts, by its title."""
    return page.get_by_text(title, exact=True).locator(
        "xpath=ancestor::div[.//canvas][1]").locator("canvas").first


def test_the_execute_panel_grasps_with_the_simulated_hand(browser, contexts, review):
    from gaafdex_core.robot.sim import SimConfig, SimServer, SimulatedHand

    page = open_page(contexts, browser, review)
    scene, task = value(page, "Scene"), value(page, "Task")
    page.get_by_text("Execute", exact=True).click()
    page.get_by_role("button", name="Connect").wait_for(timeout=30_000)
    # an unreachable hand: a clear message naming the client's bound, and the app keeps
    # working (how soon it gives up is timed in tests/core/test_robot.py, not through a
    # software-rendered browser on a shared CPU)
    text_input(page, "Hand URL").fill("tcp://127.0.0.1:9")
    page.get_by_role("button", name="Connect").click()
    page.get_by_text("no connection within 2 s", exact=False).first.wait_for(timeout=10_000)
    assert not page.get_by_role("button", name="Grasp", exact=True).is_enabled()
    # the simulated hand: every finger meets the object 60 units before the gesture
    with SimServer(SimulatedHand(SimConfig(contact=dict.fromkeys(
            ("little", "ring", "middle", "index", "thumb_bend"), 980))), port=0) as sim:
        text_input(page, "Hand URL").fill(sim.url)
        page.get_by_role("button", name="Connect").click()
        page.get_by_text("Connected to", exact=False).wait_for(timeout=10_000)
        force = plot_canvas(page, "Force (g)")
        force.scroll_into_view_if_needed()
        before = force.screenshot()
        wait_until(lambda: page.get_by_role("button", name="Grasp", exact=True).is_enabled(),
                   what="Grasp enabled")
        page.get_by_role("button", name="Grasp", exact=True).click()
        rec = wait_until(lambda: (r := saved(review, scene, task)) and r.get("execution")
                         and r, timeout=60, what="the outcome in the record")
        assert rec["execution"]["result"] == "stable", rec["execution"]["message"]
        assert rec["execution"]["sample_hz"] >= 50 and rec["execution"]["success"] is None
        fingers = rec["execution"]["fingers"]
        assert set(fingers) == {"little", "ring", "middle", "index", "thumb_bend"}
        page.get_by_text("stable after", exact=False).wait_for(timeout=10_000)
        wait_until(lambda: force.screenshot() != before, what="the force plot to update")
        page.get_by_role("button", name="Mark success").click()
        wait_until(lambda: saved(review, scene, task)["execution"]["success"] is True,
                   what="the success mark")
        # the hand's pressing fingers are at their force (what the simulator reports)
        for ch, f in fingers.items():
            assert abs(f["force_g"] - sim.hand.true_force(ch)) <= 0.1 * sim.hand.true_force(ch)
        page.get_by_role("button", name="Accept").click()
        wait_until(lambda: saved(review, scene, task)["status"] == "accepted", what="accepted")
        assert sim.hand.angle_set != [1000] * 6  # the grasp holds while the tab is open
        page.close()  # a closed tab leaves no hand driven
        wait_until(lambda: sim.hand.angle_set == [1000] * 6, timeout=30,
                   what="the hand opened when its tab closed")
    rec = saved(review, scene, task)
    assert rec["execution"]["success"] is True and rec["arm"]["ur_pose"]


def test_a_real_capture_is_framed_with_the_hand_in_sight(browser, contexts, sample_scene_copies,
                                                         tmp_path, fake_predictor):
    scenes = sample_scene_copies(("real_blue_mug",))
    app = start_app(scenes, tmp_path / "rev", fake_predictor)
    try:
        page = open_page(contexts, browser, app)
        img = wait_for_drawing(page, what="the real capture's cloud")
        view = next(iter(app.views.values()))
        # the cloud covers most of the canvas, in many colours (not one flat quad)
        colours = img.reshape(-1, 3) // 8
        values, counts = np.unique(colours, axis=0, return_counts=True)
        assert counts.max() / counts.sum() < 0.5  # no single colour (the background) dominates
        assert len(values) > 300
        # the hand is on screen: its pixels disappear when it is hidden
        view.hand_view.urdf.show_visual = False
        hidden = wait_for_drawing(page, img, what="the view without the hand")
        changed = np.abs(hidden - img).sum(axis=2) > 60
        assert changed.mean() > 0.002, "the hand covers no pixels"
        ys, xs = np.nonzero(changed)
        h, w = changed.shape  # the hand's pixels are well inside the canvas, not at an edge
        assert 0.05 * w < xs.mean() < 0.95 * w and 0.05 * h < ys.mean() < 0.95 * h
        view.hand_view.urdf.show_visual = True
        shown = wait_for_drawing(page, hidden, what="the hand again")
        # the contact is drawn inside the canvas
        box = page.locator("canvas").first.bounding_box()
        u, v = on_screen(page, view, view.session.contact_world())
        assert box["x"] < u < box["x"] + box["width"] and box["y"] < v < box["y"] + box["height"]
        # "Frame grasp" then "Camera view": the view moves each time
        eye = np.asarray(view.client.camera.position)
        page.get_by_role("button", name="Frame grasp").click()
        wait_until(lambda: np.linalg.norm(np.asarray(view.client.camera.position) - eye) > 1e-3,
                   what="the grasp framed")
        framed = wait_for_drawing(page, shown, what="the framed grasp")
        page.get_by_role("button", name="Camera view").click()
        wait_until(lambda: np.linalg.norm(np.asarray(view.client.camera.position) - eye) < 1e-3,
                   what="the view through the camera again")
        wait_for_drawing(page, framed, what="the view through the camera")
    finally:
        app.stop()


def test_with_known_tools_the_registered_mesh_is_drawn_and_the_source_switches(
        browser, contexts, tmp_path, real_predictor):
    """Issue 34: with --tools, the drill's fitted mesh is drawn over its points, the panel
    names the fit, the proposal says "registered"; Map source "model" gives the model's."""
    from gaafdex_core.capture.folder import save_capture
    from gaafdex_core.data.synth.render_samples import render_scene_sample
    from gaafdex_core.data.synth.scanned import ScannedPart
    from gaafdex_core.geometry import transform_points
    from gaafdex_core.predict import Predictor

    scans = Path(__file__).parents[2] / "benchmarks" / "scans"
    for k in range(20):  # the first cluttered scene of seed 77 drawn with the scan
        cap, ego = render_scene_sample("drill", ("press", "hold"), np.random.default_rng([77, k]),
                                       "scan_drill", clutter=(3, 5), look="real",
                                       scans=(str(scans / "ycb_035_power_drill.yaml"),))
        if isinstance(ego.tool.parts[0], ScannedPart):
            break
    save_capture(cap, tmp_path / "scenes" / "scan_drill")
    app = start_app(tmp_path / "scenes", tmp_path / "rev", Predictor(tools=scans))
    try:
        page = open_page(contexts, browser, app)
        view = next(iter(app.views.values()))
        choose(page, "Task", "press")
        wait_until(lambda: view.session.task == "press" and view.session.proposal is not None
                   and view.session.proposal.map_source == "registered", what="registered")
        line = page.get_by_text("Map: registered ycb_035_power_drill")
        line.wait_for()
        assert "coverage" in line.inner_text()  # the fit from the mesh's side too
        assert view.registered.handle is not None
        shown = wait_for_drawing(page, what="the scene with the registered mesh")
        # the mesh covers pixels, and they lie over the drill's own points
        view.panel.registered_mesh.value = False
        wait_until(lambda: view.registered.handle is None, what="the mesh hidden")
        # the mesh's pixels change (it covers a small, dark object: the whole-canvas mean
        # of wait_for_drawing is too coarse here)
        changed = wait_until(lambda: (c := np.abs(canvas_pixels(page) - shown).sum(axis=2)
                                      > 60).mean() > 0.001 and c, what="the mesh's pixels")
        box = page.locator("canvas").first.bounding_box()
        ys, xs = np.nonzero(changed)
        drill_world = transform_points(cap.T_world_camera @ np.linalg.inv(
            ego.T_world_camera) @ ego.T_world_tool, np.zeros((1, 3)))[0]
        u, v = on_screen(page, view, drill_world)  # the drill's own origin, from its render
        scale = box["width"] / changed.shape[1]
        assert abs(np.median(xs) * scale + box["x"] - u) < 0.15 * box["width"]
        assert abs(np.median(ys) * scale + box["y"] - v) < 0.15 * box["height"]
        # back to the model's map: the proposal says so and the mesh is gone
        choose(page, "Map source", "model")
        wait_until(lambda: view.session.proposal.map_source == "model", what="the model's map")
        page.get_by_text("Map: the model's").wait_for()
        assert view.registered.handle is None
    finally:
        app.stop()


def test_most_doubtful_first_visits_scenes_in_confidence_order(browser, contexts,
                                                                sample_scene_copies, tmp_path):
    from gaafdex_core.confidence import PART_WORDS
    from tests.fakes import FakePredictor, one_part_calibration

    fake = FakePredictor(calibration=one_part_calibration())  # the fake's task score varies
    scenes = sample_scene_copies(("drill_press_hold", "mouse_click", "cup_hold"))
    app = start_app(scenes, tmp_path / "reviews", fake)
    try:
        app.prefetch()  # every pair proposed, so every pair has its confidence
        q = app.predictions
        pairs = [(e.capture_id, t) for e in app.scenes for t in e.review_tasks()]
        conf = {p: q.confidence(*p) for p in pairs}
        assert None not in conf.values()
        page = open_page(contexts, browser, app)
        first = (scene_id(page), value(page, "Task"))
        choose(page, "Queue order", "most doubtful first")
        page.get_by_text("queue: most doubtful first", exact=False).wait_for(timeout=60_000)
        doubtful = sorted(pairs, key=conf.__getitem__)
        start = doubtful.index(first)
        expected = doubtful[start + 1:] + doubtful[:start]
        visited = []
        (view,) = app.views.values()
        s = view.session

        def shown() -> tuple[str, str] | None:
            """The pair the page shows, once it is the session's open one."""
            now = (scene_id(page), value(page, "Task"))
            return now if now == (s.scenes[s.scene_index].capture_id, s.task) else None

        for _ in expected:
            before = wait_until(shown, what="the page showing the open pair")
            page.get_by_role("button", name="Next unreviewed").click()
            here = wait_until(lambda b=before: (now := shown()) is not None and now != b
                              and now, what="Next unreviewed opening the next")
            visited.append(here)
            prob = conf[here]
            text = page.get_by_text("Confidence", exact=False).first
            wait_until(lambda p=prob, t=text: f"{p:.2f}" in t.inner_text(),
                       what="the panel showing the open proposal's confidence")
            if prob < 0.5:  # below the average task score: the task is the weakest part
                assert PART_WORDS["task_probability"] in text.inner_text()
        assert visited == expected
    finally:
        app.stop()
