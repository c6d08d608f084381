"""Hostile pages (issues 10, 32): a page of another site or a websocket without the token
is refused at its handshake (HTTP 403) and receives no byte; nobody else drives the app."""

import pytest
from fakes import FakePredictor


def _handshake(url: str, origin: str | None, path: str = "") -> tuple[int | None, int]:
    """Connect to the app's websocket as a page of ``origin`` would (viser's protocol): the
    close code when the server closes it within 10 s (None: still open; an HTTP status when
    it refuses the handshake), and the bytes it sent meanwhile."""
    import asyncio

    import msgspec
    import viser
    import websockets

    received = 0

    async def run() -> int | None:
        nonlocal received
        proto = websockets.Subprotocol(f"viser-v{viser.__version__}")
        headers = {"Origin": origin} if origin else {}
        try:
            ws = await websockets.connect(url.replace("http://", "ws://") + path,
                                          subprotocols=[proto], additional_headers=headers,
                                          max_size=None)
        except websockets.InvalidStatus as refused:
            return refused.response.status_code
        async with ws:
            await ws.send(msgspec.msgpack.encode({
                "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
                "position": (0.0, 0.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
                "image_height": 800, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
                "up_direction": (0.0, 0.0, 1.0)}))
            try:
                async with asyncio.timeout(10):
                    while True:
                        received += len(await ws.recv())
            except TimeoutError:
                return None
            except websockets.ConnectionClosed as closed:
                return closed.rcvd.code if closed.rcvd else -1

    return asyncio.run(run()), received


def test_a_page_of_another_origin_is_refused(sample_scene_copies, tmp_path):
    import socket

    from gaafdex_app.server import ReviewApp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = ReviewApp(sample_scene_copies(["mouse_click"]), out=tmp_path / "rev", port=port,
                    prefetch=False, verbose=False, predictor=FakePredictor(),
                    allow_origins=["http://tools.lab.example:9000"])
    try:
        code, foreign = _handshake(app.url, "http://evil.example")
        assert code == 403 and foreign == 0 and app.views == {}  # refused before any byte
        code, own = _handshake(app.url, f"http://localhost:{port}")  # its own page
        assert code is None and own > 100_000  # it got the panel and the scene
        code, allowed = _handshake(app.url, "http://tools.lab.example:9000")
        assert code is None and allowed > 100_000
    finally:
        app.stop()


def test_with_a_token_only_the_printed_url_connects(sample_scene_copies, tmp_path):
    from urllib.parse import parse_qs, urlsplit

    from gaafdex_app.server import ReviewApp

    app = ReviewApp(sample_scene_copies(["mouse_click"]), out=tmp_path / "rev", port=0,
                    prefetch=False, verbose=False, predictor=FakePredictor(),
                    token="s3cret-t0ken")
    try:
        base = f"http://127.0.0.1:{app.server.get_port()}"
        ws = parse_qs(urlsplit(app.url).query)["websocket"][0]
        assert ws == base.replace("http", "ws") + "/?token=s3cret-t0ken"
        assert _handshake(base, None) == (403, 0)
        assert _handshake(base, None, "/?token=guess") == (403, 0)
        code, sent = _handshake(base, None, "/?token=s3cret-t0ken")
        assert code is None and sent > 100_000
    finally:
        app.stop()


def test_off_loopback_the_token_is_on_by_default(monkeypatch, sample_scene_copies, capsys):
    import gaafdex_app.server as server

    made = {}

    class StopError(Exception):
        pass

    def fake_app(*args, **kwargs):  # no server on a non-loopback address in a test
        made.update(kwargs)
        raise StopError

    monkeypatch.setattr(server, "ReviewApp", fake_app)
    scenes = sample_scene_copies(["mouse_click"])
    with pytest.raises(StopError):
        server.main(["--scenes", str(scenes), "--host", "0.0.0.0", "--allow-remote"])
    assert made["token"] and len(made["token"]) >= 16
    with pytest.raises(StopError):
        server.main(["--scenes", str(scenes)])
    assert made["token"] is None
    with pytest.raises(StopError):
        server.main(["--scenes", str(scenes), "--token", "mine"])
    assert made["token"] == "mine"


def test_tabs_that_close_while_their_view_is_built_leave_nothing(sample_scene_copies,
                                                                 tmp_path):
    import asyncio
    import time

    import msgspec
    import viser
    import websockets

    from gaafdex_app.server import ReviewApp

    class SlowModel(FakePredictor):  # a view takes as long to build as with the real model
        def predict(self, *args, **kwargs):
            time.sleep(0.3)
            return super().predict(*args, **kwargs)

    app = ReviewApp(sample_scene_copies(["mouse_click", "cup_hold"]), out=tmp_path / "rev",
                    port=0, prefetch=False, verbose=False, predictor=SlowModel())
    url = f"ws://127.0.0.1:{app.server.get_port()}"
    camera = {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
              "position": (0.0, 0.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
              "image_height": 800, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
              "up_direction": (0.0, 0.0, 1.0)}

    async def tab(delay: float) -> None:
        proto = websockets.Subprotocol(f"viser-v{viser.__version__}")
        async with websockets.connect(url, subprotocols=[proto], max_size=None) as ws:
            await ws.send(msgspec.msgpack.encode(camera))
            await asyncio.sleep(delay)  # closed while its view is being built

    async def rounds() -> None:
        for _ in range(3):
            await asyncio.gather(*(tab(0.01 * k) for k in range(10)))

    try:
        asyncio.run(rounds())
        # the builds under way end (one at a time: about 0.7 s each on the 2-core machine,
        # 30 of them), and none is kept; then nothing more comes
        end = time.monotonic() + 120
        while app._building and time.monotonic() < end:
            assert app.views == {}, f"{len(app.views)} views kept for closed tabs"
            time.sleep(0.2)
        assert not app._building, f"{len(app._building)} views still being built after 120 s"
        for _ in range(10):
            assert app.views == {}, f"{len(app.views)} views kept for closed tabs"
            time.sleep(0.2)
    finally:
        app.stop()
