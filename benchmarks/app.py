"""Review-app benchmark: server-side scene and task switch times, the bytes a browser receives
for each, and the time from Accept to the record on disk.

A real websocket client (the viser protocol, as a browser speaks it) is connected and counts
every byte the server sends it. Model inference is excluded: every proposal is computed
before timing starts. Targets: a scene switch within 50 ms server-side at 640×480, a task
switch sending at most a third of a scene switch's bytes.

    python benchmarks/app.py [--repeat 10] [--max-points 100000]
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path

import msgspec
import viser
import websockets

from gaafdex_app.server import SAMPLE_SCENES, ReviewApp
from gaafdex_core.capture import load_capture_folder


class ByteCounter:
    """A websocket client in a thread that counts the bytes it receives."""

    def __init__(self, url: str) -> None:
        self.url = url.replace("http://", "ws://")
        self.total = 0
        self.last_message = time.monotonic()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()

    async def _run(self) -> None:
        proto = websockets.Subprotocol(f"viser-v{viser.__version__}")
        async with websockets.connect(self.url, subprotocols=[proto],
                                      max_size=None) as ws:
            # viser counts a client as connected once it reports its camera, as a page does
            await ws.send(msgspec.msgpack.encode({
                "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
                "position": (0.0, 0.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
                "image_height": 800, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
                "up_direction": (0.0, 0.0, 1.0)}))
            while not self._stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    continue
                self.total += len(msg)
                self.last_message = time.monotonic()

    def settle(self, quiet_s: float = 0.5, timeout_s: float = 20.0) -> None:
        """Wait until nothing has arrived for ``quiet_s``."""
        time.sleep(quiet_s)  # what the server queued may not have arrived yet
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if time.monotonic() - self.last_message > quiet_s:
                return
            time.sleep(0.05)

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--max-points", type=int, default=100_000)
    ap.add_argument("--profile", action="store_true", help="print a profile of one scene switch")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="gaafdex_app_bench_"))
    app = ReviewApp(SAMPLE_SCENES, out=out, port=0, max_points=args.max_points,
                    prefetch=False, verbose=False)
    try:
        pairs = []
        for entry in app.scenes:  # inference excluded: every proposal computed up front
            cap = load_capture_folder(entry.folder)
            for task in entry.tasks:
                app.predictions.get(cap, task)
                pairs.append(entry.capture_id)
        counter = ByteCounter(app.url)
        t_end = time.monotonic() + 60
        while not app.views and time.monotonic() < t_end:
            time.sleep(0.1)
        view = next(iter(app.views.values()))
        counter.settle()
        multi = [i for i, e in enumerate(app.scenes) if len(e.tasks) >= 2]
        scene_ms, scene_bytes, task_ms, task_bytes, accept_ms = [], [], [], [], []
        rgb_bytes = []
        for r in range(args.repeat):
            index = multi[r % len(multi)]
            if index == view.session.scene_index:
                index = multi[(r + 1) % len(multi)]
            before = counter.total
            t0 = time.perf_counter()
            with view._lock:
                if args.profile and r == 1:
                    import cProfile
                    import pstats

                    prof = cProfile.Profile()
                    prof.runcall(view._open, index)
                    pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
                else:
                    view._open(index)
            scene_ms.append(1000 * (time.perf_counter() - t0))
            counter.settle()
            scene_bytes.append(counter.total - before)
            other = next(t for t in app.scenes[index].tasks if t != view.session.task)
            before = counter.total
            t0 = time.perf_counter()
            view.task_dd.value = other  # the panel's own callback, as a browser's change
            task_ms.append(1000 * (time.perf_counter() - t0))
            counter.settle()
            task_bytes.append(counter.total - before)
            view.color_dd.value = "RGB"  # a task switch in RGB mode: no colours to send
            counter.settle()
            before = counter.total
            view.task_dd.value = next(t for t in app.scenes[index].tasks if t != other)
            counter.settle()
            rgb_bytes.append(counter.total - before)
            view.task_dd.value = other
            view.color_dd.value = "Heatmap over RGB"
            counter.settle()
            path = app.store.path(f"{view.session.capture.capture_id}__{other}")
            t0 = time.perf_counter()
            view.on_accept()
            assert path.exists() and '"accepted"' in path.read_text()
            accept_ms.append(1000 * (time.perf_counter() - t0))
        counter.stop()
        cap = load_capture_folder(app.scenes[multi[0]].folder)
        shown = len(view.cloud.points) if view.cloud is not None else 0
        med = statistics.median
        print(f"review app, {cap.width}×{cap.height} captures, {shown} points drawn "
              f"(cap {args.max_points}), {args.repeat} repeats, medians; viser "
              f"{viser.__version__}\n")
        print("| step | server-side ms | bytes sent | target |")
        print("| --- | --- | --- | --- |")
        print(f"| scene switch (load → cloud → sent) | {med(scene_ms):.1f} | "
              f"{med(scene_bytes):,.0f} | ≤ 50 ms |")
        ratio = med(task_bytes) / med(scene_bytes)
        print(f"| task switch (cached proposal) | {med(task_ms):.1f} | {med(task_bytes):,.0f} "
              f"| ≤ ⅓ of a scene switch's bytes: {ratio:.3f} |")
        print(f"| task switch, RGB colour mode | – | {med(rgb_bytes):,.0f} | – |")
        print(f"| Accept → record on disk | {med(accept_ms):.1f} | – | – |")
    finally:
        app.stop()
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
