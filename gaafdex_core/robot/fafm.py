"""FAFM: pre-shape the grasp's gesture, then close with force feedback until every finger is
stable (the paper's rule: the adjustment stops when the force's rate of change falls to
zero), within speed and force caps and a timeout; any error opens the hand.

The steps (:func:`fafm_grasp`):

1. Read the hand; a hand that reports an error is never driven.
2. Write SPEED_SET and FORCE_SET (the config's values, inside its caps).
3. Pre-shape: the gesture with the non-functional fingers opened by ``preshape_margin``
   units (the functional finger, which the wrist solve put on the contact, at its angle).
4. Close: every bending channel's set-point steps toward the gesture (and
   ``close_overshoot`` past it) at ``close_rate``, while FORCE_ACT is read at
   ``sample_hz``. A finger whose force passes ``contact_force_g`` has met the object: its
   set-point goes ``squeeze`` units past that angle and stays; it is *settled* when the
   least-squares slope of its force over ``settle_window_s`` is below ``settle_rate_g_s``
   (and it has reached its set-point or been stopped by the hand's force control); it stops
   at once at 95 % of ``force_limit``; a finger that reaches its target without touching is
   done too ("no contact").
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gaafdex_core.errors import InputError
from gaafdex_core.hand.controller import CONTROLLER_MAX
from gaafdex_core.robot.arm import DEFAULT_APPROACH_M, DEFAULT_T_FLANGE_HAND, pose_from_json
from gaafdex_core.robot.inspire import (
    BENDING,
    CHANNEL_FINGER,
    CHANNELS,
    HandDataError,
    HandError,
    HandFaultError,
    HandState,
    InspireClient,
    check_values,
)

FINGER_CHANNEL = {finger: ch for ch, finger in CHANNEL_FINGER.items()}


@dataclass
class ExecuteConfig:
    """How a grasp is executed (units: controller 0…1000, grams, seconds, metres)."""

    speed: int = 400
    max_speed: int = 600
    force_limit: int = 500
    max_force: int = 800
    preshape_margin: int = 200
    close_overshoot: int = 150
    close_rate: float = 300.0
    sample_hz: float = 100.0
    contact_force_g: float = 30.0
    squeeze: int = 25
    settle_window_s: float = 0.15
    settle_rate_g_s: float = 60.0
    preshape_timeout_s: float = 3.0
    timeout_s: float = 10.0
    approach_m: float = DEFAULT_APPROACH_M
    flange_to_hand: list[list[float]] = field(
        default_factory=lambda: DEFAULT_T_FLANGE_HAND.tolist())

    def check(self, source: str | None = None) -> ExecuteConfig:
        """Every value in range (a clear error naming the field otherwise)."""
        for f in fields(self):
            if f.name == "flange_to_hand":
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) \
                    or v < 0:
                raise InputError(source, f.name, "a number ≥ 0", v)
        for name, cap, top in (("speed", "max_speed", 1000), ("force_limit", "max_force", 1000)):
            if not 0 < getattr(self, cap) <= top:
                raise InputError(source, cap, f"1…{top}", getattr(self, cap))
            if not 0 < getattr(self, name) <= getattr(self, cap):
                raise InputError(source, name, f"1…{getattr(self, cap)} (its cap, {cap})",
                                 getattr(self, name))
        if self.close_rate <= 0 or self.timeout_s <= 0 or self.preshape_timeout_s <= 0:
            raise InputError(source, "close_rate/timeout_s/preshape_timeout_s",
                             "positive numbers",
                             [self.close_rate, self.timeout_s, self.preshape_timeout_s])
        if not 1 <= self.sample_hz <= 1000:
            raise InputError(source, "sample_hz", "1…1000 Hz (force feedback reads the hand "
                             "at least once a second)", self.sample_hz)
        pose_from_json(self.flange_to_hand, source, "flange_to_hand")
        return self


def load_execute_config(path: str | Path | None) -> ExecuteConfig:
    """The defaults, overridden by a YAML file's keys (unknown keys refused)."""
    if path is None:
        return ExecuteConfig().check()
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise InputError(path, None, "an existing YAML file", "no such file") from None
    except UnicodeDecodeError as err:
        raise InputError(path, None, "a UTF-8 text file", f"byte {err.start} is not UTF-8"
                         ) from None
    except IsADirectoryError:
        raise InputError(path, None, "a YAML file", "a folder") from None
    except yaml.YAMLError as err:
        raise InputError(path, None, "valid YAML", str(err)) from None
    names = {f.name for f in fields(ExecuteConfig)}
    if not isinstance(doc, dict) or set(doc) - names:
        bad = sorted(set(doc) - names) if isinstance(doc, dict) else doc
        raise InputError(path, None, f"a mapping of {', '.join(sorted(names))}", bad)
    return ExecuteConfig(**doc).check(str(path))


def preshape_units(gesture: Mapping[str, int], functional_finger: str, margin: int
                   ) -> dict[str, int]:
    """The gesture with every bending channel but the functional finger's opened by
    ``margin`` units (clipped at 1000)."""
    keep = FINGER_CHANNEL[functional_finger]
    return {ch: (int(gesture[ch]) if ch == keep or ch not in BENDING
                 else min(CONTROLLER_MAX, int(gesture[ch]) + margin)) for ch in CHANNELS}


def planned_writes(gesture: Mapping[str, int], functional_finger: str, cfg: ExecuteConfig
                   ) -> list[tuple[str, dict[str, int]]]:
    """The register writes a grasp begins with, and the close set-points it steps toward
    (what ``--dry-run`` prints); every value range-checked."""
    pre = preshape_units(gesture, functional_finger, cfg.preshape_margin)
    target = {ch: max(0, int(gesture[ch]) - cfg.close_overshoot) for ch in BENDING}
    plan = [("SPEED_SET", dict.fromkeys(CHANNELS, cfg.speed)),
            ("FORCE_SET", dict.fromkeys(CHANNELS, cfg.force_limit)),
            ("ANGLE_SET", pre), ("ANGLE_SET", target)]
    for name, values in plan:
        check_values({"SPEED_SET": "speed", "FORCE_SET": "force"}.get(name, "angle"), values,
                     register=name)
    return plan


@dataclass
class FingerOutcome:
    """How one finger ended: its angle, force, when, and why it stopped."""

    angle: int
    force_g: float
    time_s: float
    reason: str  # settled | force limit | no contact | unfinished
    contact_angle: int | None = None


@dataclass
class GraspOutcome:
    """A whole execution: per finger, the times, the result, the samples' rate."""

    url: str
    result: str  # stable | no contact | timeout | fault | stopped | interrupted | error
    fingers: dict[str, FingerOutcome]
    preshape_s: float
    close_s: float
    time_to_stable_s: float | None
    samples: int
    sample_hz: float
    message: str = ""
    success: bool | None = None  # the operator's mark
    #: whether the open command reached the hand after a grasp that did not end stable
    #: (False: the hand may still be closed; None: the grasp held, nothing was opened)
    opened: bool | None = None

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (what a record's ``execution`` holds)."""
        return asdict(self)


class StoppedError(Exception):
    """The operator (or Ctrl+C) stopped the grasp."""


def _slope(hist: deque[tuple[float, float]]) -> float:
    t = np.array([h[0] for h in hist])
    f = np.array([h[1] for h in hist])
    t = t - t.mean()
    return float((t * (f - f.mean())).sum() / max((t * t).sum(), 1e-12))


def fafm_grasp(client: InspireClient, gesture: Mapping[str, int], functional_finger: str,
               cfg: ExecuteConfig, *, on_sample: Callable[[HandState], None] | None = None,
               stop: threading.Event | None = None) -> GraspOutcome:
    """Pre-shape and close ``gesture`` (controller units by channel) on the hand, with force
    feedback; the hand is opened on any error, timeout or stop (the outcome says which)."""
    plan = planned_writes(gesture, functional_finger, cfg)
    period = 1.0 / cfg.sample_hz
    t_start = time.monotonic()
    fingers: dict[str, FingerOutcome] = {}
    preshape_s = close_s = 0.0
    sample = _Sampler(client, stop or threading.Event(), on_sample)

    def outcome(result: str, message: str = "", was_opened: bool | None = None
                ) -> GraspOutcome:
        stable = [f.time_s for f in fingers.values()]
        done = result == "stable"
        return GraspOutcome(str(client.url), result, fingers, preshape_s, close_s,
                            preshape_s + max(stable, default=0.0) if done else None,
                            sample.count,
                            sample.count / max(time.monotonic() - t_start, 1e-9), message,
                            opened=was_opened)

    t1: float | None = None  # when the close began
    deadline = t_start + cfg.timeout_s  # the whole grasp's, pre-shape included

    def opened(result: str, why: str) -> GraspOutcome:
        """Open the hand, then the outcome: why it ended, and whether the open arrived."""
        nonlocal preshape_s, close_s
        if t1 is None:
            preshape_s = time.monotonic() - t_start
        elif not close_s:
            close_s = time.monotonic() - t1
        ok, said = open_hand(client)
        return outcome(result, f"{why}; {said}", ok)

    try:
        s, contact = _preshape(client, plan, cfg, sample, deadline)
        preshape_s = time.monotonic() - t_start
        target = plan[3][1]
        cmd = {ch: float(s.angle[ch]) for ch in BENDING}
        phase = dict.fromkeys(BENDING, "closing")
        hist = {ch: deque[tuple[float, float]]() for ch in BENDING}
        t1 = next_t = time.monotonic()
        while len(fingers) < len(BENDING):
            now = time.monotonic()
            if now >= deadline:
                for ch in BENDING:
                    if ch not in fingers:
                        fingers[ch] = FingerOutcome(s.angle[ch], float(s.force[ch]), now - t1,
                                                    "unfinished", contact[ch])
                close_s = now - t1
                return opened("timeout", f"no stable grasp within {cfg.timeout_s:g} s")
            s = sample()
            moving = [ch for ch in BENDING if ch not in fingers]
            for ch in moving:
                f, a = float(s.force[ch]), s.angle[ch]
                h = hist[ch]
                h.append((s.time, f))
                while h and s.time - h[0][0] > cfg.settle_window_s:
                    h.popleft()
                done = None
                if f >= 0.95 * cfg.force_limit:
                    done, cmd[ch] = "force limit", float(a)
                elif phase[ch] == "closing" and f >= cfg.contact_force_g:
                    phase[ch] = "squeezing"
                    contact[ch] = a if contact[ch] is None else contact[ch]
                    cmd[ch] = max(float(target[ch]), a - cfg.squeeze)
                    h.clear()
                    h.append((s.time, f))
                elif phase[ch] == "closing":
                    cmd[ch] = max(float(target[ch]), cmd[ch] - cfg.close_rate * period)
                    if cmd[ch] <= target[ch] and abs(a - target[ch]) <= 5:
                        done = "no contact"
                if (done is None and phase[ch] == "squeezing" and len(h) >= 3
                        and h[-1][0] - h[0][0] >= 0.8 * cfg.settle_window_s
                        and abs(_slope(h)) < cfg.settle_rate_g_s
                        and (abs(a - cmd[ch]) <= 5 or s.status[ch] == 3)):
                    done = "settled"
                if done:
                    fingers[ch] = FingerOutcome(a, f, s.time - t1, done, contact[ch])
            client.set_angles({ch: round(cmd[ch]) for ch in moving})
            next_t += period
            # never sleep past the deadline, whatever the sampling period
            time.sleep(max(0.0, min(next_t, deadline) - time.monotonic()))
        close_s = time.monotonic() - t1
        if all(f.reason == "no contact" for f in fingers.values()):
            return opened("no contact", "no finger touched the object: nothing is held")
        return outcome("stable")
    except (HandFaultError, HandDataError) as err:  # an error bit, or a reading no hand sends
        return opened("fault", str(err))
    except StoppedError as err:
        return opened("stopped", str(err))
    except HandError as err:
        return opened("error", str(err))
    except KeyboardInterrupt:
        return opened("interrupted", "interrupted (Ctrl+C)")
    except Exception as err:  # a bug of ours or of a library: the hand still opens first
        logging.getLogger(__name__).exception("FAFM grasp failed")
        return opened("error", f"internal error: {type(err).__name__}: {err}")


class _Sampler:
    """One reading of the hand per call (counted), after checking for a stop."""

    def __init__(self, client: InspireClient, stop: threading.Event,
                 on_sample: Callable[[HandState], None] | None) -> None:
        self.client, self.stop, self.on_sample, self.count = client, stop, on_sample, 0

    def __call__(self) -> HandState:
        if self.stop.is_set():
            raise StoppedError("stopped by the operator")
        s = self.client.read_state()
        self.count += 1
        if self.on_sample is not None:
            self.on_sample(s)
        return s


def _preshape(client: InspireClient, plan: list[tuple[str, dict[str, int]]],
              cfg: ExecuteConfig, sample: Callable[[], HandState], deadline: float
              ) -> tuple[HandState, dict[str, int | None]]:
    """Steps 1–3: a faulted hand refused, speeds and forces written, the pre-shape reached
    (or its timeout); returns the last state and where fingers met the object meanwhile."""
    client.read_state()  # a faulted hand is never driven
    for name, values in plan[:2]:
        (client.set_speeds if name == "SPEED_SET" else client.set_forces)(values)
    pre = plan[2][1]
    client.set_angles(pre)
    contact: dict[str, int | None] = dict.fromkeys(BENDING)
    end = min(time.monotonic() + cfg.preshape_timeout_s, deadline)
    while True:
        s = sample()
        for ch in BENDING:  # a finger may meet the object while pre-shaping
            if contact[ch] is None and s.force[ch] >= cfg.contact_force_g:
                contact[ch] = s.angle[ch]
        if time.monotonic() >= end or all(
                abs(s.angle[ch] - pre[ch]) <= 8 or s.status[ch] == 3 for ch in CHANNELS):
            return s, contact
        time.sleep(max(0.0, min(1.0 / cfg.sample_hz, end - time.monotonic())))


def preshape(client: InspireClient, gesture: Mapping[str, int], functional_finger: str,
             cfg: ExecuteConfig, *, on_sample: Callable[[HandState], None] | None = None,
             stop: threading.Event | None = None) -> HandState:
    """The pre-shape alone (steps 1–3; the app's Pre-shape button). Anything that goes wrong
    once it has begun — a stop, an error bit, a reply that does not decode, a timeout, an
    exception, Ctrl+C — opens the hand, then raises (the message says whether it opened)."""
    plan = planned_writes(gesture, functional_finger, cfg)
    sample = _Sampler(client, stop or threading.Event(), on_sample)
    try:
        return _preshape(client, plan, cfg, sample, time.monotonic() + cfg.timeout_s)[0]
    except BaseException as err:
        _, said = open_hand(client)
        if isinstance(err, Exception):
            err.args = (f"{err}; {said}",)
        raise


def open_hand(client: InspireClient, tries: int = 2) -> tuple[bool, str]:
    """Send the open command (twice at most); whether it arrived, in a few words. A failure
    here is never raised: the first failure is the one reported, with this beside it."""
    last: BaseException | None = None
    for _ in range(tries):
        try:
            client.open()
            return True, "the hand was opened"
        except (HandError, OSError, ValueError) as err:
            last = err
        except KeyboardInterrupt as err:  # a second Ctrl+C: try once more all the same
            last = err
    return False, (f"THE HAND MAY STILL BE CLOSED: the open command did not reach it "
                   f"({type(last).__name__}: {last}); open it before touching it")
