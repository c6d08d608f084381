"""Review-app benchmark: scene and task switch times and bytes, Accept → record on disk, start-up
time and memory for review folders of 10, 1,000 and 10,000 captures, memory over 200
scene switches, and memory over rounds of tabs closed while their views are built.

A real websocket client (the viser protocol, as a browser speaks it) is connected and counts
every byte the server sends it. The model is the demo checkpoint. Targets: a scene switch
within 50 ms server-side at 640×480 (inference excluded: those proposals are computed before
timing), a task switch sending at most a third of a scene switch's bytes, 10,000 captures
served within 5 s of start, memory bounded over 200 scene switches.

Large folders are made of linked copies of the sample scenes: each copy has its own
``camera.json`` (its own capture id) and symbolic links to the sample's images.

    python benchmarks/app.py [--repeat 10] [--sizes 10 1000 10000] [--switches 200]
    python benchmarks/app.py --proposals 10000 --switches 1000   # with precomputed proposals
    python benchmarks/app.py --only-tabs [--tab-rounds 5 --tabs 30]  # tabs closed mid-build
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import msgspec
import psutil
import viser
import websockets

from gaafdex_app.server import SAMPLE_SCENES, ReviewApp
from gaafdex_app.view import ClientView
from gaafdex_core.capture import is_capture_folder

#: what a page sends first: viser counts a client as connected once it reports its camera
CAMERA_MESSAGE = {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
                  "position": (0.0, 0.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
                  "image_height": 800, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
                  "up_direction": (0.0, 0.0, 1.0)}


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
            await ws.send(msgspec.msgpack.encode(CAMERA_MESSAGE))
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


def linked_folder(root: Path, count: int) -> Path:
    """``count`` captures: linked copies of the sample scenes, each with its own id."""
    samples = sorted(p for p in SAMPLE_SCENES.iterdir() if is_capture_folder(p))
    out = root / f"scenes_{count}"
    for i in range(count):
        src = samples[i % len(samples)]
        dst = out / f"{src.name}_{i:05d}"
        dst.mkdir(parents=True)
        meta = json.loads((src / "camera.json").read_text())
        (dst / "camera.json").write_text(json.dumps(dict(meta, capture_id=dst.name)))
        for name in ("color.png", "depth.png"):
            (dst / name).symlink_to(src / name)
    return out


def startup(scenes: Path, out: Path) -> dict[str, float]:
    """``gaafdex-review`` started as a person starts it: seconds until the page is served,
    until a connected browser has its first proposal drawn, and the server's memory then."""
    with socket.socket() as sock:  # a free port
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    exe = Path(sys.executable).with_name("gaafdex-review")
    t0 = time.monotonic()
    proc = subprocess.Popen([str(exe), "--scenes", str(scenes), "--out", str(out),
                             "--port", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        url = f"http://127.0.0.1:{port}"
        while True:
            try:
                with urllib.request.urlopen(url, timeout=1) as r:
                    if r.status == 200:
                        break
            except OSError:
                if proc.poll() is not None:
                    raise RuntimeError("gaafdex-review exited") from None
                time.sleep(0.02)
        serving = time.monotonic() - t0
        counter = ByteCounter(url)
        while counter.total < 200_000:  # the first scene's cloud and proposal have arrived
            time.sleep(0.02)
        counter.settle(0.3)
        first = counter.last_message - t0
        rss = psutil.Process(proc.pid).memory_info().rss / 2**20
        counter.stop()
        return {"serving_s": serving, "first_view_s": first, "rss_mb": rss}
    finally:
        proc.terminate()
        proc.wait(10)


def connect(app: ReviewApp) -> tuple[ByteCounter, ClientView]:
    """A counting client connected to ``app``, and its tab, once its first scene is sent."""
    counter = ByteCounter(app.url)
    t_end = time.monotonic() + 60
    while not app.views and time.monotonic() < t_end:
        time.sleep(0.1)
    view = next(iter(app.views.values()))
    counter.settle()
    return counter, view


def switch_table(app: ReviewApp, repeat: int) -> None:
    """Scene and task switch times and bytes, Accept → record (the original benchmark)."""
    multi = [i for i, e in enumerate(app.scenes) if len(e.tasks) >= 2]
    for i in multi:  # inference excluded: these proposals are computed up front
        for task in app.scenes[i].tasks:
            app.predictions.get(app.captures.get(app.scenes[i]), task)
    counter, view = connect(app)
    scene_ms, scene_bytes, task_ms, task_bytes, accept_ms, rgb_bytes = [], [], [], [], [], []
    for r in range(repeat):
        index = multi[r % len(multi)]
        if index == view.session.scene_index:
            index = multi[(r + 1) % len(multi)]
        before = counter.total
        t0 = time.perf_counter()
        with view._lock:
            view._open(index)
        scene_ms.append(1000 * (time.perf_counter() - t0))
        counter.settle()
        scene_bytes.append(counter.total - before)
        other = next(t for t in app.scenes[index].tasks if t != view.session.task)
        before = counter.total
        t0 = time.perf_counter()
        view.panel.task.value = other  # the panel's own callback, as a browser's change
        task_ms.append(1000 * (time.perf_counter() - t0))
        counter.settle()
        task_bytes.append(counter.total - before)
        view.panel.color.value = "RGB"  # a task switch in RGB mode: no colours to send
        counter.settle()
        before = counter.total
        view.panel.task.value = next(t for t in app.scenes[index].tasks if t != other)
        counter.settle()
        rgb_bytes.append(counter.total - before)
        view.panel.task.value = other
        view.panel.color.value = "Heatmap over RGB"
        counter.settle()
        path = app.store.path(f"{view.session.scene.capture_id}__{other}")
        t0 = time.perf_counter()
        view.on_accept()
        assert path.exists() and '"accepted"' in path.read_text()
        accept_ms.append(1000 * (time.perf_counter() - t0))
    counter.stop()
    cap = view.session.capture
    assert cap is not None and view.cloud is not None
    med = statistics.median
    print(f"review app, {cap.width}×{cap.height} captures, {len(view.cloud.points)} points "
          f"drawn, {repeat} repeats, medians; viser {viser.__version__}\n")
    print("| step | server-side ms | bytes sent | target |")
    print("| --- | --- | --- | --- |")
    print(f"| scene switch (load → cloud → sent) | {med(scene_ms):.1f} | "
          f"{med(scene_bytes):,.0f} | ≤ 50 ms |")
    ratio = med(task_bytes) / med(scene_bytes)
    print(f"| task switch (cached proposal) | {med(task_ms):.1f} | {med(task_bytes):,.0f} "
          f"| ≤ ⅓ of a scene switch's bytes: {ratio:.3f} |")
    print(f"| task switch, RGB colour mode | – | {med(rgb_bytes):,.0f} | – |")
    print(f"| Accept → record on disk | {med(accept_ms):.1f} | – | – |")


def memory_over_switches(app: ReviewApp, switches: int) -> None:
    """Resident memory while one tab opens ``switches`` different scenes in turn (each
    with a new proposal: the caches fill, then stay at their bounds)."""
    counter, view = connect(app)
    me = psutil.Process()
    rows = []
    t0 = time.perf_counter()
    for k in range(1, switches + 1):
        with view._lock:
            view._open(k % len(app.scenes))
        if k in (1, 10, 25, 50, 100, 150, switches):
            rows.append((k, me.memory_info().rss / 2**20, len(app.captures),
                         len(app.predictions)))
    seconds = time.perf_counter() - t0
    counter.stop()
    print(f"\nmemory over {switches} scene switches ({len(app.scenes)} captures, a new "
          f"proposal each, {seconds:.0f} s): caches hold ≤ {app.captures.capacity} captures, "
          f"≤ {app.predictions.capacity} proposals\n")
    print("| switches | resident MB | captures cached | proposals cached |")
    print("| --- | --- | --- | --- |")
    for k, rss, caps, props in rows:
        print(f"| {k} | {rss:.0f} | {caps} | {props} |")
    full = next((r for r in rows if r[3] == app.predictions.capacity), rows[-1])
    print(f"\nonce the caches are full (switch {full[0]}): {rows[-1][1] - full[1]:+.0f} MB "
          f"by switch {rows[-1][0]}")


def memory_over_edits(app: ReviewApp, edits: int) -> None:
    """Resident memory while one tab moves a joint slider ``edits`` times on one record
    (each a saved revision and an undo step)."""
    counter, view = connect(app)
    me = psutil.Process()
    slider = view.panel.sliders["R_index_proximal_joint"]
    lo, hi = app.hand.limits("R_index_proximal_joint")
    rows = []
    t0 = time.perf_counter()
    for k in range(1, edits + 1):
        slider.value = lo + (hi - lo) * (0.2 + 0.6 * (k % 97) / 97)  # the panel's callback
        if k in (1, 10, 100, 250, 500, 750, edits):
            rows.append((k, me.memory_info().rss / 2**20))
    seconds = time.perf_counter() - t0
    counter.stop()
    print(f"\nmemory over {edits} slider edits on one record ({seconds:.0f} s; the record "
          f"is at revision {view.session.revision})\n")
    print("| edits | resident MB |")
    print("| --- | --- |")
    for k, rss in rows:
        print(f"| {k} | {rss:.0f} |")
    print(f"\nfrom edit {rows[1][0]} to {rows[-1][0]}: {rows[-1][1] - rows[1][1]:+.0f} MB "
          "(target ± 50)")


def memory_over_closed_tabs(app: ReviewApp, rounds: int, tabs: int) -> None:
    """Resident memory over ``rounds`` of ``tabs`` tabs that connect at once and close while
    their views are being built (each after 0–0.3 s): nothing of theirs is kept."""
    me = psutil.Process()
    url = app.url.replace("http://", "ws://")

    async def tab(delay: float) -> None:
        proto = websockets.Subprotocol(f"viser-v{viser.__version__}")
        async with websockets.connect(url, subprotocols=[proto], max_size=None) as ws:
            await ws.send(msgspec.msgpack.encode(CAMERA_MESSAGE))
            await asyncio.sleep(delay)

    async def one_round() -> None:
        await asyncio.wait_for(asyncio.gather(*(tab(0.3 * k / tabs) for k in range(tabs))),
                               120)

    rows = [(0, me.memory_info().rss / 2**20, len(app.views))]
    for r in range(1, rounds + 1):
        asyncio.run(one_round())
        end = time.monotonic() + 120
        while app._building and time.monotonic() < end:  # the builds under way end
            time.sleep(0.2)
        rows.append((r, me.memory_info().rss / 2**20, len(app.views)))
    print(f"\nmemory over {rounds} rounds of {tabs} tabs closed while their views build\n")
    print("| round | resident MB | views held |")
    print("| --- | --- | --- |")
    for r, rss, views in rows:
        print(f"| {r} | {rss:.0f} | {views} |")
    print(f"\nfrom round 1 to {rounds}: {rows[-1][1] - rows[1][1]:+.0f} MB")


def linked_proposals(scenes: Path, out: Path) -> Path:
    """Precomputed proposals for every capture of a linked folder (``gaafdex predict
    --tasks hold press`` once per sample scene, then linked under each copy's id)."""
    from gaafdex_core.batch import capture_folders, item_paths, predict_folder
    from gaafdex_core.predict import Predictor

    base = out / "samples"
    predict_folder(Predictor(), capture_folders([SAMPLE_SCENES]), ("hold", "press"), base,
                   progress=False)
    for folder in sorted(scenes.iterdir()):
        sample = folder.name.rsplit("_", 1)[0]
        for task in ("hold", "press"):
            src_js, src_png = item_paths(base, sample, task)
            if not src_js.exists():
                continue
            js, png = item_paths(out, folder.name, task)
            js.parent.mkdir(parents=True, exist_ok=True)
            obj = json.loads(src_js.read_text())
            js.write_text(json.dumps(dict(obj, capture_id=folder.name)))
            png.symlink_to(src_png)
    return out


def memory_with_proposals(scenes: Path, work: Path, switches: int) -> None:
    """Resident memory over ``switches`` scene × task openings with precomputed proposals
    for every capture (``--proposals``): the proposal cache stays within its bytes."""
    props = linked_proposals(scenes, work / "props")
    app = ReviewApp(scenes, out=work / "rev_props", port=0, prefetch=False, verbose=False,
                    proposals=props)
    try:
        counter, view = connect(app)
        me = psutil.Process()
        rows = []
        for k in range(1, switches + 1):
            with view._lock:
                view._open(k % len(app.scenes), "hold" if k % 2 else "press")
            if k in (1, 10, 50, 100, 200, 500, switches):
                rows.append((k, me.memory_info().rss / 2**20, len(app.predictions),
                             app.predictions.cached_bytes / 2**20))
        counter.stop()
    finally:
        app.stop()
    print(f"\nmemory over {switches} openings with precomputed proposals for all "
          f"{len(app.scenes):,} captures (cache ≤ {app.predictions.capacity} proposals, "
          f"≤ {app.predictions.max_bytes / 2**20:.0f} MB of heatmaps)\n")
    print("| openings | resident MB | proposals cached | their heatmaps MB |")
    print("| --- | --- | --- | --- |")
    for k, rss, n, mb in rows:
        print(f"| {k} | {rss:.0f} | {n} | {mb:.0f} |")


@contextlib.contextmanager
def serving(scenes: Path, out: Path) -> Iterator[ReviewApp]:
    """A review server in this process (the demo model, no prefetch), stopped after."""
    app = ReviewApp(scenes, out=out, port=0, prefetch=False, verbose=False)
    try:
        yield app
    finally:
        app.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--sizes", type=int, nargs="*", default=[10, 1_000, 10_000])
    ap.add_argument("--switches", type=int, default=200)
    ap.add_argument("--slider-edits", type=int, default=1000)
    ap.add_argument("--tab-rounds", type=int, default=5,
                    help="rounds of --tabs tabs closed while their views build (0: none)")
    ap.add_argument("--tabs", type=int, default=30)
    ap.add_argument("--only-tabs", action="store_true", help="only the closed-tabs rounds")
    ap.add_argument("--proposals", type=int, default=0, metavar="N",
                    help="only: memory with precomputed proposals for N linked captures")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="gaafdex_app_bench_"))
    if args.proposals:
        try:
            memory_with_proposals(linked_folder(work, args.proposals), work, args.switches)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        return
    if args.tab_rounds:
        with serving(SAMPLE_SCENES, work / "rev_tabs") as app:
            memory_over_closed_tabs(app, args.tab_rounds, args.tabs)
    if args.only_tabs:
        shutil.rmtree(work, ignore_errors=True)
        return
    try:
        with serving(SAMPLE_SCENES, work / "rev") as app:
            switch_table(app, args.repeat)
        if args.slider_edits:
            with serving(SAMPLE_SCENES, work / "rev_edits") as app:
                memory_over_edits(app, args.slider_edits)
        folders = {n: linked_folder(work, n) for n in args.sizes}
        print("\nstart-up (`gaafdex-review --scenes DIR`, a new process, the demo model; a "
              "browser-like client connects once the page is served)\n")
        print("| captures | page served s | first proposal drawn s | resident MB | target |")
        print("| --- | --- | --- | --- | --- |")
        for n, folder in folders.items():
            r = startup(folder, work / f"rev_{n}")
            print(f"| {n:,} | {r['serving_s']:.2f} | {r['first_view_s']:.2f} | "
                  f"{r['rss_mb']:.0f} | {'served ≤ 5 s' if n == 10_000 else '–'} |")
        if args.switches:
            biggest = folders[max(folders)] if folders else SAMPLE_SCENES
            with serving(biggest, work / "rev_switch") as app:
                memory_over_switches(app, args.switches)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
