"""Takes the app screenshots in docs/ with the real app and Debian's Chromium (headless):
two synthetic scenes, a real single-object capture, and the real GraspNet tabletop.

.venv/bin/python scripts/app_screenshots.py   # the second and last need ../shared
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from playwright.sync_api import sync_playwright

from gaafdex_app.server import SAMPLE_SCENES, ReviewApp
from gaafdex_core.capture import import_capture, save_capture

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--use-angle=swiftshader"]
REFERENCE_HAND = "../shared/reference/inspire_hand/inspire_hand_right.urdf"
GRASPNET = Path("../shared/reference/rgbd/graspnet_scene")
SHOTS = [("docs/review_app.jpg", "drill_press_hold", "press", None),
         ("docs/review_app_kettle.jpg", "kettle_click_hold", "click", REFERENCE_HAND),
         ("docs/review_app_real_mug.jpg", "real_blue_mug", "hold", None),
         ("docs/review_app_graspnet.jpg", "graspnet_scene", "hold", None)]


def scenes_for(scene: str, out: str) -> Path:
    """The bundled sample scenes, or the GraspNet tabletop imported into a capture folder."""
    if scene != "graspnet_scene":
        return SAMPLE_SCENES
    folder = Path(out) / "scenes"
    save_capture(import_capture(GRASPNET), folder / scene)
    return folder


def shoot(path: str, scene: str, task: str, hand_urdf: str | None, port: int) -> None:
    out = tempfile.mkdtemp(prefix="gaafdex_shots_")
    app = ReviewApp(scenes_for(scene, out), out=out, port=port, max_points=60_000,
                    prefetch=False, verbose=False, hand_urdf=hand_urdf)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.goto(app.url)
            page.get_by_role("button", name="Accept").wait_for(timeout=90_000)
            while not app.views:
                time.sleep(0.2)
            view = next(iter(app.views.values()))
            index = next(i for i, e in enumerate(app.scenes) if e.capture_id == scene)
            with view._lock:
                view._open(index, task)
            time.sleep(10)  # software WebGL: let a few frames render
            close = page.locator(".mantine-Notification-closeButton")
            if close.count():
                close.first.click()
            time.sleep(2)
            png = page.screenshot()
            cv2.imwrite(path, cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR),
                        [cv2.IMWRITE_JPEG_QUALITY, 88])
            browser.close()
    finally:
        app.stop()
        shutil.rmtree(out, ignore_errors=True)
    print("wrote", path)


if __name__ == "__main__":
    for i, shot in enumerate(SHOTS):
        shoot(*shot, port=8131 + i)
