"""The review server and the ``gaafdex-review`` command: scenes, model, store, one view per tab.

Bad input never stops the server once it runs: an unreadable capture is listed as such, a
missing or broken checkpoint leaves the clouds viewable with the reason in the page, and a
hand URDF that lacks an Inspire joint falls back to the bundled hand with a message.
"""

from __future__ import annotations

import argparse
import asyncio
import hmac
import secrets
import sys
import threading
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlencode, urlsplit

import viser

from gaafdex_app.predictions import AUTO, PredictionCache, ProposalModel, default_tool
from gaafdex_app.scenes import DEFAULT_MAX_POINTS, CaptureCache, review_pairs, scan_scenes
from gaafdex_app.view import ClientView
from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.capture.bag import bags_in
from gaafdex_core.capture.bag_import import frames_cache
from gaafdex_core.cli.common import OneLineParser, positive_int, positive_seconds
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.hand import InspireHand, load_hand
from gaafdex_core.records import ReviewStore
from gaafdex_core.robot.fafm import ExecuteConfig, load_execute_config
from gaafdex_core.taxonomy import GESTURE_FROM

SAMPLE_SCENES = sample_scenes_dir()
LOOPBACK = ("127.0.0.1", "localhost", "::1")


class ReviewApp:
    """Everything one server shares between its tabs; each tab gets a :class:`ClientView`."""

    def __init__(self, scenes: str | Path = SAMPLE_SCENES, *, checkpoint: str | Path | None = None,
                 out: str | Path = "reviews", hand_urdf: str | Path | None = None,
                 host: str = "127.0.0.1", port: int = 8080,
                 max_points: int = DEFAULT_MAX_POINTS, operator: str = "operator",
                 predictor: ProposalModel | None = None, prefetch: bool = True,
                 allow_origins: Sequence[str] = (), token: str | None = None,
                 execute_config: ExecuteConfig | None = None, hand_url: str = "",
                 hand_timeout_s: float = 0.3,
                 bag_every: int = 30, proposals: str | Path | None = None,
                 part_memory: str | Path | None = None,
                 tools: str | Path | Sequence[str | Path] | None = None,
                 gesture_from: str = "heads", verbose: bool = True) -> None:
        self.messages: list[str] = []
        self.extra_origins = tuple(o.rstrip("/") for o in allow_origins)
        self.token = token
        bags = bags_in(Path(scenes))
        if bags:  # a recording: its frames, picked every N-th, cached as capture folders
            scenes = frames_cache(bags, Path(out) / "bag_frames", every=bag_every)
        self.scenes = scan_scenes(Path(scenes))
        for entry in self.scenes:
            if entry.error:
                self._warn(f"unreadable capture {entry.folder.name}: {entry.error}")
        self.hand = self._load_hand(hand_urdf)
        self.store = ReviewStore(out)
        if proposals is not None and not Path(proposals).is_dir():
            raise InputError(proposals, "--proposals", "a folder written by gaafdex predict "
                             "--tasks … --out DIR", "no such folder")
        if tools is not None:  # a bad library stops the start, in one line (not the model)
            from gaafdex_core.known_tools import load_tool_library

            load_tool_library(tools)
        self.predictions = PredictionCache(None, hand=self.hand, loaded=False,
                                           precomputed=Path(proposals) if proposals else None)
        self.captures = CaptureCache()
        self.max_points = max_points
        self.operator = operator
        self.execute_config = execute_config or ExecuteConfig()
        self.hand_url = hand_url  # only shown in the Execute panel: nothing connects unasked
        self.hand_timeout_s = hand_timeout_s  # per Modbus request
        self.views: dict[int, ClientView] = {}
        self._views_lock = threading.Lock()
        self._building: set[int] = set()  # tabs whose view is being built
        self._gone: set[int] = set()  # … and that closed meanwhile
        self._export_lock = threading.Lock()
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server.gui.configure_theme(control_width="large")
        self.server.gui.main_panel.dock_right()  # the canvas beside the panel, not under it
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._guard_handshake()
        # the page is served at once; the records are checked and the model loads meanwhile
        # (tabs wait for both)
        self.part_memory = part_memory
        self.tools = tools
        self.gesture_from = gesture_from  # Predictor's: "heads" (the paper's) or "tool"
        threading.Thread(target=self._prepare, args=(predictor, checkpoint, prefetch),
                         daemon=True).start()

    @property
    def startup_message(self) -> str:
        """The warnings of start-up (and of loading the model), for the page."""
        return "\n\n".join(f"⚠ {m}" for m in self.messages)

    def _warn(self, message: str) -> None:
        self.messages.append(message)
        print(f"gaafdex-review: warning: {message}", file=sys.stderr)

    def _prepare(self, predictor: ProposalModel | None, checkpoint: str | Path | None,
                 prefetch: bool) -> None:
        """In the background: set aside the records that cannot be read (one pass over the
        records, which may be thousands), load the model, then prefetch."""
        for rid, why in self.store.set_aside_unreadable().items():
            self._warn(f"record {rid} could not be read and was set aside in "
                       f"{self.store.set_aside_dir} ({why})")
        self.predictions.scan_batch_confidences()  # the queue's order, before the model
        if predictor is None:
            from gaafdex_core.predict import Predictor

            try:
                predictor = Predictor(checkpoint, part_memory=self.part_memory,
                                      tools=self.tools, gesture_from=self.gesture_from)
            except Exception as err:  # tabs wait for the model: they must hear why not
                if not isinstance(err, InputError):
                    traceback.print_exc()
                why = f"no model ({err}): clouds are shown, proposals are not"
                self._warn(why)
                self.predictions.set_model(None, unavailable=why)
                return
        self.predictions.set_model(predictor)
        if prefetch:
            self.prefetch()

    def _load_hand(self, urdf: str | Path | None) -> InspireHand:
        if urdf is None:
            return load_hand()
        try:
            return load_hand(Path(urdf))
        except InputError as err:
            self._warn(f"{err}; showing the bundled Inspire hand instead")
            return load_hand()

    def allowed_origins(self) -> set[str]:
        """The page origins whose websockets may connect: this server's own (by its host,
        and by both loopback names on loopback) and ``--allow-origin``'s."""
        host, port = self.server.get_host(), self.server.get_port()
        hosts = {host, "127.0.0.1", "localhost", "[::1]"} if host in LOOPBACK else {host}
        return {f"http://{h}:{port}" for h in hosts} | set(self.extra_origins)

    def _refusal(self, client: viser.ClientHandle) -> str | None:
        """Why a new connection may not drive the app (None: it may): a page of another
        origin, or a missing or wrong ``--token``."""
        return self._refusal_of(*self._handshake(client))

    def _refusal_of(self, origin: str | None, path: str | None) -> str | None:
        if origin is not None and origin not in self.allowed_origins():
            return f"the page origin {origin} (--allow-origin lets it in)"
        if self.token is not None:
            given = parse_qs(urlsplit(path or "").query).get("token", [""])[0]
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return "a connection without the right token (open the printed URL)"
        return None

    def _connection(self, client: viser.ClientHandle) -> Any:
        """A client's websocket connection: viser 1.1.1 (pinned) keeps each by client id."""
        return self.server._websock_server._live_connections.get(client.client_id)

    def _handshake(self, client: viser.ClientHandle) -> tuple[str | None, str | None]:
        """The Origin header and the path of a client's websocket handshake."""
        request = getattr(self._connection(client), "request", None)
        if request is None:
            return None, None
        return request.headers.get("Origin"), request.path

    def _guard_handshake(self) -> bool:
        """Refuse a page of another origin, or a websocket without the token, at its HTTP
        handshake (403), so that nothing at all is sent to it: the websockets server that
        viser 1.1.1 runs keeps no public handle, so it is found by its port and its
        ``process_request`` wrapped. False when it cannot be found (then the refusal comes
        right after viser's handshake, in :meth:`_connect`)."""
        import gc
        import http

        from websockets.asyncio.server import Server

        port = self.server.get_port()
        found = [o for o in gc.get_objects() if isinstance(o, Server)
                 and any(sock.getsockname()[1] == port for sock in o.sockets)]
        if len(found) != 1:
            return False
        ws_server = found[0]
        inner = ws_server.process_request

        def process_request(connection: Any, request: Any) -> Any:
            if request.headers.get("Upgrade", "").lower() == "websocket":
                why = self._refusal_of(request.headers.get("Origin"), request.path)
                if why is not None:
                    print(f"gaafdex-review: refused {why}", file=sys.stderr)
                    return connection.respond(http.HTTPStatus.FORBIDDEN, f"refused: {why}\n")
            return inner(connection, request) if inner is not None else None
        ws_server.process_request = process_request
        return True

    def _connect(self, client: viser.ClientHandle) -> None:
        why = self._refusal(client)
        cid = client.client_id
        if why is not None:  # it gets no panel, and its connection is closed
            print(f"gaafdex-review: refused {why}", file=sys.stderr)
            connection = self._connection(client)
            loop = self.server._websock_server._background_event_loop
            if connection is not None and loop is not None:
                asyncio.run_coroutine_threadsafe(connection.close(1008, "refused"), loop)
            return
        with self._views_lock:
            if cid in self._gone:  # it closed before this callback ran
                self._gone.discard(cid)
                return
            self._building.add(cid)
        view = None
        try:
            view = ClientView(self, client)
        except Exception:  # a tab that closed mid-build makes viser's calls fail
            if cid not in self._gone:
                raise
        finally:
            with self._views_lock:
                self._building.discard(cid)
                gone = cid in self._gone
                self._gone.discard(cid)
                if view is not None and not gone:
                    self.views[cid] = view
        if gone and view is not None:  # it closed while its view was built: nothing kept
            view.execute.close()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._views_lock:
            view = self.views.pop(client.client_id, None)
            if view is None:  # still building (or not begun): _connect drops it
                self._gone.add(client.client_id)
                if len(self._gone) > 1000:  # refused tabs' ids, never built: bounded
                    self._gone -= set(sorted(self._gone)[:500]) - self._building
        if view is not None:  # a grasp running for the tab is stopped (the hand opens)
            view.execute.close()

    def prefetch(self) -> None:
        """Compute the first scene × task proposals in the background, as many as half the
        proposal cache holds (each capture decoded once, through the shared cache)."""
        for index, task in review_pairs(self.scenes)[: self.predictions.capacity // 2]:
            try:
                capture = self.captures.get(self.scenes[index])
                self.predictions.get(capture, task, AUTO, default_tool(capture, task))
            except InputError:
                continue

    @property
    def url(self) -> str:
        """The page to open (with ``--token``, a URL that carries it to the websocket)."""
        base = f"http://{self.server.get_host()}:{self.server.get_port()}"
        if self.token is None:
            return base
        ws = base.replace("http://", "ws://") + "/?" + urlencode({"token": self.token})
        return f"{base}/?{urlencode({'websocket': ws})}"

    def export(self) -> dict[str, Any]:
        """Export the store (one export at a time); returns the paths and the row count."""
        with self._export_lock:
            paths = export(self.store)
            import pyarrow.parquet as pq

            paths["count"] = pq.read_metadata(paths["parquet"]).num_rows
            if paths["skipped"]:
                names = ", ".join(list(paths["skipped"])[:5])
                paths["left_out"] = (f"{len(paths['skipped'])} records could not be read and "
                                     f"are not in the export ({names}; the reasons: "
                                     f"{paths['skipped_path']})")
            return paths

    def stop(self) -> None:
        self.server.stop()


def _port(text: str) -> int:
    """An argparse type: a TCP port."""
    if not text.isdigit() or not 0 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port 0 … 65535, got {text!r}")
    return int(text)


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="gaafdex-review", description=(
        "Review GAAF-Dex grasp proposals over RGB-D captures in the browser."))
    p.add_argument("--scenes", default=str(SAMPLE_SCENES),
                   help="a folder of capture folders (default: the bundled sample scenes), "
                   "or a bag / a folder of bags (ROS 1, ROS 2, RealSense)")
    p.add_argument("--proposals", metavar="DIR", help="precomputed proposals (gaafdex predict "
                   "FOLDER --tasks all --out DIR): read where there is one, the model "
                   "proposes the rest")
    p.add_argument("--every", type=positive_int, default=30,
                   help="bags: review every N-th colour frame (default 30), cached under "
                   "OUT/bag_frames")
    p.add_argument("--checkpoint", help="model checkpoint (default: the demo checkpoint)")
    p.add_argument("--tools", metavar="DIR", nargs="+", help="known tools' folders (gaafdex "
                   "tools check): a trusted fit of one chooses the object and draws its part "
                   "(docs/registration.md)")
    p.add_argument("--part-memory", metavar="FILE", help="ours: a part memory (gaafdex real "
                   "memory); where it holds the tool and task, its map instead of the heads'")
    p.add_argument("--gesture-from", default=GESTURE_FROM[0], choices=GESTURE_FROM,
                   help="with no tool chosen: the heads' gesture (default, the paper's) | tool "
                   "(ours: the gesture of the tool classifier's likeliest tool of the task)")
    p.add_argument("--out", default="reviews", help="where records and exports go")
    p.add_argument("--hand-urdf", help="another URDF with the Inspire joint names")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=_port, default=8080, help="0 … 65535 (0: any free one)")
    p.add_argument("--allow-remote", action="store_true",
                   help="needed to bind a host other than loopback (viser has no login)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL",
                   help="another page origin (scheme://host:port) whose browser tabs may "
                   "connect; by default only this server's own pages can")
    p.add_argument("--token", nargs="?", const="auto", metavar="TOKEN",
                   help="only pages opened with this token (in the printed URL) may connect; "
                   "'auto' or no value makes one; on by default with a --host other than "
                   "loopback, 'none' turns it off")
    p.add_argument("--max-points", type=int, default=DEFAULT_MAX_POINTS,
                   help="points drawn per cloud (the full cloud is kept for clicks)")
    p.add_argument("--operator", default="operator", help="name written into the records")
    p.add_argument("--hand", default="", metavar="URL",
                   help="an Inspire hand URL to fill in the Execute panel (it connects only "
                   "when Connect is pressed)")
    p.add_argument("--hand-timeout", type=positive_seconds, default=0.3, metavar="S",
                   help="seconds per Modbus request to the hand (default 0.3)")
    p.add_argument("--execute-config", metavar="YAML",
                   help="speeds, forces, caps and timeouts for executing grasps")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gaafdex-review`` until interrupted."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.token is not None and not args.token.strip():
        parser.error("argument --token: expected a token, 'none', or no value (one is made); "
                     "got ''")
    token = args.token or ("auto" if args.host not in LOOPBACK else "none")
    token = secrets.token_urlsafe(16) if token == "auto" else None if token == "none" else token
    if args.host not in LOOPBACK:
        if not args.allow_remote:
            print(f"gaafdex-review: error: --host {args.host} would let anyone on the network "
                  "edit the records (viser has no authentication); add --allow-remote to do "
                  "it anyway", file=sys.stderr)
            return 2
        print(f"gaafdex-review: WARNING: serving on {args.host}: "
              + ("anyone who can reach this port can edit the records" if token is None else
                 "anyone with the printed URL (its token) can edit the records"),
              file=sys.stderr)
    try:
        app = ReviewApp(args.scenes, checkpoint=args.checkpoint, out=args.out,
                        hand_urdf=args.hand_urdf, host=args.host, port=args.port,
                        allow_origins=args.allow_origin, token=token,
                        max_points=args.max_points, operator=args.operator,
                        execute_config=load_execute_config(args.execute_config),
                        hand_url=args.hand, hand_timeout_s=args.hand_timeout,
                        bag_every=args.every, proposals=args.proposals,
                        part_memory=args.part_memory, tools=args.tools,
                        gesture_from=args.gesture_from)
    except InputError as err:
        print(f"gaafdex-review: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # --out a file, read-only, in /proc, …
        if err.filename is None:
            raise
        print(f"gaafdex-review: error: {err.filename}: expected a folder the records can be "
              f"written to (--out {args.out}), got '{err.strerror or err}'", file=sys.stderr)
        return 2
    print(f"gaafdex-review: serving {len(app.scenes)} scenes at {app.url} "
          f"(records in {Path(args.out).resolve()}); Ctrl+C stops", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
