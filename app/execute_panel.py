"""One tab's Execute panel: the open record's grasp sent to an Inspire hand (FAFM closing, from
:mod:`gaafdex_core.robot`), with live force and angle plots and the outcome saved in the
record.

The app never connects unless the operator types a hand URL and presses Connect. Stop (also
Escape) is always enabled: during a pre-shape or grasp it stops the loop, which opens the
hand; otherwise it holds the hand where it is. An unreachable hand is a message in the page;
the rest of the app keeps working. The hand's requests run on a worker thread, never under
the tab's lock, so Stop is heard while a grasp runs.
"""

from __future__ import annotations

import logging
import threading
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from gaafdex_core.errors import InputError
from gaafdex_core.hand import controller_units
from gaafdex_core.robot.fafm import (
    ExecuteConfig,
    GraspOutcome,
    StoppedError,
    fafm_grasp,
    open_hand,
    preshape,
)
from gaafdex_core.robot.inspire import BENDING, HandError, HandState, InspireClient

if TYPE_CHECKING:
    from gaafdex_app.view import ClientView

log = logging.getLogger(__name__)
PLOT_SECONDS = 6.0
PLOT_HZ = 10.0
COLOURS = {"little": "#e8a33d", "ring": "#2cc3d0", "middle": "#3366e6", "index": "#33bf4d",
           "thumb_bend": "#e63333"}


class ExecutePanel:
    """The Execute folder of one tab."""

    def __init__(self, view: ClientView, config: ExecuteConfig, default_url: str = "",
                 timeout_s: float = 0.3) -> None:
        self.view, self.config, self.timeout_s = view, config, timeout_s
        gui = view.client.gui
        self.client: InspireClient | None = None
        self._hand_lock = threading.Lock()  # one request at a time on the Modbus link
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        self._samples: list[HandState] = []
        self._last_plot = 0.0
        self.outcome: dict[str, Any] | None = None
        self._driven = False  # a motion command was sent and the hand not opened since
        with gui.add_folder("Execute", expand_by_default=False):
            self.url = gui.add_text("Hand URL", initial_value=default_url,
                                    hint="tcp://HOST:PORT or rtu:///dev/ttyUSB0?baud=115200")
            self.connect = gui.add_button("Connect")
            self.preshape = gui.add_button("Pre-shape", disabled=True)
            self.grasp = gui.add_button("Grasp", disabled=True)
            self.open = gui.add_button("Open", disabled=True)
            self.stop = gui.add_button("Stop", color="red")
            self.status = gui.add_markdown("Not connected: the app contacts a hand only "
                                           "when you press Connect.")
            empty = (np.zeros(2), *(np.zeros(2) for _ in BENDING))
            series = (viser.uplot.Series(label="s"), *(
                viser.uplot.Series(label=ch, stroke=COLOURS[ch], width=2) for ch in BENDING))
            self.force_plot = gui.add_uplot(empty, series, title="Force (g)", height=160)
            self.angle_plot = gui.add_uplot(empty, series, title="Angle (0 closed … 1000 open)",
                                            height=160)
            self.success = gui.add_button("Mark success", color="green", disabled=True)
            self.failure = gui.add_button("Mark failure", disabled=True)
        self.connect.on_click(lambda _: self._run(self.on_connect))
        self.preshape.on_click(lambda _: self._start(self._do_preshape))
        self.grasp.on_click(lambda _: self._start(self._do_grasp))
        self.open.on_click(lambda _: self._run(self.on_open))
        self.stop.on_click(lambda _: self._run(self.on_stop))
        self.success.on_click(lambda _: self._run(lambda: self.mark(True)))
        self.failure.on_click(lambda _: self._run(lambda: self.mark(False)))
        cmd = gui.add_command("Stop the hand", hotkey="escape", description="Escape")
        cmd.on_trigger(lambda _: self._run(self.on_stop))

    # -- plumbing -------------------------------------------------------------------------
    def _run(self, fn: Callable[[], None]) -> None:
        """Run a button's action; errors are messages in the page, never a crash."""
        try:
            fn()
        except (HandError, InputError) as err:
            self._say(f"**Hand:** {err}")
            self.view.notify("Hand", str(err), color="red")
        except Exception as err:  # keep serving; the operator sees what broke
            traceback.print_exc()
            self.view.notify("Internal error", f"{type(err).__name__}: {err}", color="red")

    def _say(self, text: str) -> None:
        self.status.content = text

    def _enable(self) -> None:
        busy = (self._worker is not None and self._worker.is_alive()
                and self._worker is not threading.current_thread())  # not: it is finishing
        connected = self.client is not None
        for b in (self.preshape, self.grasp):
            b.disabled = busy or not connected
        self.open.disabled = not connected
        self.connect.disabled = busy
        self.success.disabled = self.failure.disabled = self.outcome is None or busy

    def _start(self, job: Callable[[], None]) -> None:
        if self.client is None:
            self._say("Connect to a hand first.")
            return
        if self._worker is not None and self._worker.is_alive():
            return
        self._stop.clear()
        self._samples = []
        self._worker = threading.Thread(target=self._run, args=(job,), daemon=True)
        self._worker.start()
        self._enable()

    def _units(self) -> tuple[dict[str, int], str]:
        """The open record's grasp in controller units, and its functional finger."""
        state = self.view.session.state
        if state is None:
            raise InputError(None, "grasp", "an open record", "none")
        return (controller_units(self.view.app.hand, state.grasp.joints),
                state.grasp.functional_finger)

    def _on_sample(self, s: HandState) -> None:
        self._samples.append(s)
        if s.time - self._last_plot >= 1.0 / PLOT_HZ:
            self._last_plot = s.time
            self._plot()

    def _plot(self) -> None:
        if len(self._samples) < 2:
            return
        t0 = self._samples[0].time
        keep = [s for s in self._samples if s.time >= self._samples[-1].time - PLOT_SECONDS]
        t = np.array([s.time - t0 for s in keep])
        self.force_plot.data = (t, *(np.array([s.force[ch] for s in keep], float)
                                     for ch in BENDING))
        self.angle_plot.data = (t, *(np.array([s.angle[ch] for s in keep], float)
                                     for ch in BENDING))

    # -- actions --------------------------------------------------------------------------
    def on_connect(self) -> None:
        """Connect to the hand at the URL (an unreachable one is a message)."""
        url = self.url.value.strip()
        if not url:
            raise InputError(None, "Hand URL", "a hand URL (tcp://HOST:PORT or rtu://DEVICE)",
                             url)
        with self._hand_lock:
            if self.client is not None:
                self.client.close()
                self.client = None
            self._enable()
            self._say(f"Connecting to {url} …")
            try:
                self.client = InspireClient(url, timeout_s=self.timeout_s)
            finally:
                self._enable()
            state = self.client.read_state(check=False)
        faults = {c: e for c, e in state.error.items() if e}
        self._say(f"Connected to {self.client.url} (hand id {self.client.hand_id})"
                  + (f"; **it reports errors** {faults}: it will not be driven" if faults
                     else "; ready."))

    def _do_preshape(self) -> None:
        units, finger = self._units()
        assert self.client is not None
        with self._hand_lock:
            self._driven = True
            try:
                preshape(self.client, units, finger, self.config, on_sample=self._on_sample,
                         stop=self._stop)
                said = "Pre-shaped."
            except StoppedError as err:  # preshape opened the hand and says so
                said = f"Stopped: {err}."
        self._plot()
        self._say(said)
        self._enable()

    def _do_grasp(self) -> None:
        units, finger = self._units()
        assert self.client is not None
        self._say("Grasping …")
        with self._hand_lock:
            self._driven = True
            outcome = fafm_grasp(self.client, units, finger, self.config,
                                 on_sample=self._on_sample, stop=self._stop)
            self._driven = outcome.opened is not True
        self._plot()
        self._finish(outcome)

    def _finish(self, outcome: GraspOutcome) -> None:
        self.outcome = outcome.to_json()
        lines = [f"**{outcome.result}** {outcome.message}".strip()]
        if outcome.time_to_stable_s is not None:
            lines.append(f"stable after {outcome.time_to_stable_s:.2f} s "
                         f"({outcome.samples} samples at {outcome.sample_hz:.0f} Hz)")
        lines += [f"- {ch}: {f.angle} · {f.force_g:.0f} g · {f.time_s:.2f} s · {f.reason}"
                  for ch, f in outcome.fingers.items()]
        self._say("\n".join(lines))
        self._save()
        self._enable()

    def _save(self) -> None:
        """The outcome into the open record (under the tab's lock, like every edit)."""
        assert self.outcome is not None
        with self.view._lock:
            self.view.session.record_execution(dict(self.outcome))
            self.view.refresh()

    def mark(self, success: bool) -> None:
        """The operator's mark on the last execution."""
        if self.outcome is None:
            return
        self.outcome["success"] = success
        self._save()
        self.view.notify("Execution", "marked " + ("a success" if success else "a failure"))

    def on_open(self) -> None:
        """Open the hand."""
        if self.client is None:
            return
        if self._worker is not None and self._worker.is_alive():
            self._stop.set()  # the loop opens the hand
            return
        with self._hand_lock:
            self.client.open()
            self._driven = False
        self._say("Opened.")

    def on_stop(self) -> None:
        """Stop: end a running pre-shape or grasp (which opens the hand), else hold."""
        if self._worker is not None and self._worker.is_alive():
            self._stop.set()
            self._say("Stopping …")
            return
        if self.client is not None:
            with self._hand_lock:
                self.client.stop()
            self._say("Stopped: the hand holds where it is.")

    def close(self) -> None:
        """The tab closed: end a grasp (which opens the hand), open a hand this tab left
        driven (a pre-shape, a grasp that holds), and drop the connection."""
        self._stop.set()
        if self._worker is not None:
            self._worker.join(5)
        if self.client is None:
            return
        with self._hand_lock:
            if self._driven:
                ok, said = open_hand(self.client)
                self._driven = not ok
                if not ok:
                    log.warning("tab closed: %s", said)
            self.client.close()
