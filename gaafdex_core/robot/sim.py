"""A simulated Inspire hand: the RH56 registers served over Modbus TCP by pymodbus's own
server, with fingers that move toward their set-points at the set speed and meet an object.

Physics (advanced to the clock on every request, in ≤ 2 ms steps): a channel moves toward
ANGLE_SET at ``SPEED_SET / 1000 · 1000 / full_range_s`` units a second. A bending channel with
a contact angle ``c`` feels ``stiffness · (c − angle)`` grams once it closes past ``c``; it
stops where that force reaches its FORCE_SET (STATUS 3, force reached). FORCE_ACT is that
force plus seeded Gaussian noise. An error bit (over-current, over-temperature, …) raised
from Python, by ``--fault``, or by writing the ERROR registers (the simulator's one write
that a real hand refuses) stops the channel until CLEAR_ERROR.

The contact angles come from a proposal (:func:`contact_angles`: where each finger of the
hand at the proposal's wrist pose first touches the capture's measured surface as it closes
from open) or are given directly.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.hand.controller import CONTROLLER_CHANNELS, CONTROLLER_MAX
from gaafdex_core.hand.model import InspireHand
from gaafdex_core.robot import inspire as reg

FIRST, LAST = reg.HAND_ID, reg.TEMP + 6
ERROR_KINDS = {name.replace(" ", "-"): bit for bit, name in reg.ERROR_BITS.items()}
#: contact angles when none are given: every finger meets the object at 600 (thumb at 700)
DEFAULT_CONTACT: dict[str, int | None] = {"little": 600, "ring": 600, "middle": 600,
                                          "index": 600, "thumb_bend": 700}


@dataclass
class SimConfig:
    """The simulated hand's physical parameters."""

    contact: dict[str, int | None] = field(default_factory=lambda: dict(DEFAULT_CONTACT))
    stiffness_g_per_unit: float = 8.0
    full_range_s: float = 0.8  # open → closed at speed 1000
    force_noise_g: float = 2.0
    temperature_c: int = 32
    device_id: int = 1
    seed: int = 0


class SimulatedHand:
    """The hand's state and registers (thread-safe: the server's loop and Python callers)."""

    def __init__(self, config: SimConfig | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or SimConfig()
        for ch in self.config.contact:
            if ch not in reg.BENDING:
                raise ValueError(f"contact angle for {ch!r}: not a bending channel")
        for name in ("stiffness_g_per_unit", "full_range_s"):
            v = getattr(self.config, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(None, name, "a finite number > 0", v)
        if not (math.isfinite(self.config.force_noise_g) and self.config.force_noise_g >= 0):
            raise InputError(None, "force_noise_g", "a finite number ≥ 0",
                             self.config.force_noise_g)
        self._clock = clock
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(self.config.seed)
        self._t = clock()
        n = 6
        self.angle = [float(CONTROLLER_MAX)] * n
        self.angle_set = [CONTROLLER_MAX] * n
        self.force_set = [1000] * n
        self.speed_set = [1000] * n
        self.error = [0] * n
        self.status = [2] * n
        self.writes = 0

    # -- physics --------------------------------------------------------------------------
    def true_force(self, channel: str) -> float:
        """The force the finger exerts now (grams; no noise)."""
        with self._lock:
            self._advance(self._clock())
            return self._force(reg.CHANNELS.index(channel))

    def _force(self, i: int) -> float:
        c = self.config.contact.get(reg.CHANNELS[i])
        k = self.config.stiffness_g_per_unit
        return 0.0 if c is None else max(0.0, k * (c - self.angle[i]))

    def _advance(self, now: float) -> None:
        dt_total = max(0.0, now - self._t)
        self._t = now
        steps = max(1, int(np.ceil(dt_total / 0.002)))
        dt = dt_total / steps
        k = self.config.stiffness_g_per_unit
        for _ in range(steps if dt_total > 0 else 0):
            for i, ch in enumerate(reg.CHANNELS):
                if self.error[i]:
                    self.status[i] = 7
                    continue
                rate = self.speed_set[i] / 1000 * CONTROLLER_MAX / self.config.full_range_s
                a, target = self.angle[i], float(self.angle_set[i])
                if a > target:  # closing
                    new = max(target, a - rate * dt)
                    c = self.config.contact.get(ch)
                    stop = None if c is None else c - self.force_set[i] / k
                    if stop is not None and new <= stop:
                        new, self.status[i] = max(new, stop), 3
                    else:
                        self.status[i] = 1 if new > target else 2
                    self.angle[i] = new
                elif a < target:
                    self.angle[i] = min(target, a + rate * dt)
                    self.status[i] = 0 if self.angle[i] < target else 2

    def raise_error(self, channel: str, kind: str = "over-current") -> None:
        """Set an error bit on a channel (``over-current``, ``over-temperature``, …)."""
        with self._lock:
            self._advance(self._clock())
            self.error[reg.CHANNELS.index(channel)] |= 1 << ERROR_KINDS[kind]

    # -- registers ------------------------------------------------------------------------
    def registers(self) -> dict[int, int]:
        """Every register the hand has, by address, as a read sees it now."""
        with self._lock:
            self._advance(self._clock())
            return self._registers()

    def _registers(self) -> dict[int, int]:
        out = {reg.HAND_ID: self.config.device_id, reg.CLEAR_ERROR: 0}
        hot = [self.config.temperature_c + (40 if e >> 1 & 1 else 0) for e in self.error]
        noise = self._rng.normal(0.0, self.config.force_noise_g, 6)
        groups = {reg.ANGLE_SET: self.angle_set, reg.FORCE_SET: self.force_set,
                  reg.SPEED_SET: self.speed_set, reg.ANGLE_ACT: [round(a) for a in self.angle],
                  reg.FORCE_ACT: [round(self._force(i) + noise[i]) & 0xFFFF for i in range(6)],
                  reg.ERROR: self.error, reg.STATUS: self.status, reg.TEMP: hot}
        for start, values in groups.items():
            out.update({start + i: int(v) for i, v in enumerate(values)})
        return out

    def _write(self, address: int, values: list[int]) -> bool:
        """Apply a write request; False (nothing changed) when any value is out of range or
        a register is not writable. −1 (0xFFFF) leaves a set-point as it is."""
        targets = {reg.ANGLE_SET: self.angle_set, reg.FORCE_SET: self.force_set,
                   reg.SPEED_SET: self.speed_set, reg.ERROR: self.error}
        plan: list[tuple[list[int], int, int]] = []
        for j, v in enumerate(values):
            a = address + j
            if a == reg.CLEAR_ERROR:
                plan.append((self.error, -1, v))
                continue
            start = next((s for s in targets if s <= a < s + 6), None)
            if start is None:
                return False
            if v != 0xFFFF and not (0 <= v <= 1000 or start == reg.ERROR):
                return False
            plan.append((targets[start], a - start, v))
        for target, i, v in plan:
            if i < 0:
                if v:
                    self.error[:] = [0] * 6
            elif v != 0xFFFF:
                target[i] = v
        self.writes += 1
        return True

    async def on_request(self, function_code: int, start_address: int, address: int,
                         count: int, current: list[int], set_values: Any) -> Any:
        """The device action pymodbus calls: bring the registers up to date before each request."""
        from pymodbus.constants import ExcCodes

        with self._lock:
            self._advance(self._clock())
            if set_values is not None:
                values = [int(v) for v in set_values]
                if not self._write(address, values):
                    return ExcCodes.ILLEGAL_VALUE
            regs = self._registers()
            if set_values is not None:  # what the runtime stores is what we keep
                for j in range(len(set_values)):
                    set_values[j] = regs[address + j]
            for a, v in regs.items():
                current[a - start_address] = v
        return None


class SimServer:
    """:class:`SimulatedHand` served over Modbus TCP on a background thread."""

    def __init__(self, hand: SimulatedHand | None = None, *, host: str = "127.0.0.1",
                 port: int = 5020) -> None:
        self.hand = hand or SimulatedHand()
        self.host, self.port = host, port
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        """The hand URL a client connects to."""
        return f"tcp://{self.host}:{self.port}?id={self.hand.config.device_id}"

    def _device(self) -> Any:
        from pymodbus.simulator import DataType, SimData, SimDevice

        return SimDevice(self.hand.config.device_id,
                         simdata=[SimData(FIRST, count=LAST - FIRST,
                                          datatype=DataType.REGISTERS)],
                         action=self.hand.on_request)

    def serve_forever(self, on_ready: Callable[[SimServer], None] | None = None) -> None:
        """Serve on this thread until interrupted (what ``gaafdex hand sim`` does)."""
        self.start()
        if on_ready is not None:
            on_ready(self)
        assert self._thread is not None
        try:
            while self._thread.is_alive():
                self._thread.join(0.5)
        finally:
            self.stop()

    async def _serve(self) -> None:
        from pymodbus.server import ModbusTcpServer

        self._loop = asyncio.get_running_loop()
        self._server = ModbusTcpServer(self._device(), address=(self.host, self.port))
        await self._server.serve_forever(background=True)  # listening (raises if it cannot)
        sockets = getattr(self._server.transport, "sockets", None) or []
        if sockets:  # port 0 asks the system for a free port
            self.port = int(sockets[0].getsockname()[1])
        self._ready.set()
        await self._server.serving

    def start(self) -> SimServer:
        """Serve on a background thread; returns once the port is listening."""
        def run() -> None:
            try:
                asyncio.run(self._serve())
            except BaseException as err:  # reported to start()'s caller
                self._error = err
                self._ready.set()
        self._thread = threading.Thread(target=run, name="inspire-sim", daemon=True)
        self._thread.start()
        if not self._ready.wait(10) or self._error is not None:
            raise RuntimeError(f"simulated hand on {self.host}:{self.port} did not start: "
                               f"{self._error}")
        return self

    def stop(self) -> None:
        """Stop serving and join the thread."""
        if self._loop is not None and self._server is not None:
            fut = asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop)
            try:
                fut.result(5)
            except Exception:  # a server already gone is stopped
                pass
        if self._thread is not None:
            self._thread.join(5)

    def __enter__(self) -> SimServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# -- where the fingers meet the measured surface ----------------------------------------
def _finger_links(hand: InspireHand) -> dict[str, list[str]]:
    """The links each bending channel moves (thumb rotation moves none on its own)."""
    links = {v.link for v in hand.visuals()}
    return {ch: sorted(lk for lk in links if lk.startswith(f"R_{finger}_"))
            for ch, finger in reg.CHANNEL_FINGER.items()}


def contact_angles(hand: InspireHand, joints: Mapping[str, float], T_camera_hand: np.ndarray,
                   points_camera: np.ndarray, *, gap_m: float = 0.004, step: int = 10,
                   points_per_link: int = 150) -> dict[str, int | None]:
    """Per bending channel, the angle (0…1000) at which its finger, closing from open with
    the others at ``joints`` and the hand at ``T_camera_hand``, first comes within ``gap_m``
    of the measured points; None when it closes fully without touching."""
    from scipy.spatial import cKDTree

    from gaafdex_core.hand.surface import hand_parts
    from gaafdex_core.meshes import surface_samples

    pts = np.asarray(points_camera, dtype=np.float64)
    T_hand_camera = np.linalg.inv(np.asarray(T_camera_hand, dtype=np.float64))
    pts_hand = pts @ T_hand_camera[:3, :3].T + T_hand_camera[:3, 3]
    pts_hand = pts_hand[np.linalg.norm(pts_hand, axis=1) < 0.35]
    out: dict[str, int | None] = dict.fromkeys(reg.BENDING)
    if len(pts_hand) == 0:
        return out
    tree = cKDTree(pts_hand)
    poses0 = hand.link_poses(joints)
    local: dict[str, np.ndarray] = {}
    for part in hand_parts(hand, joints):
        p = surface_samples([part], points_per_link)
        inv = np.linalg.inv(poses0[part.name])
        local.setdefault(part.name, np.empty((0, 3)))
        local[part.name] = np.vstack([local[part.name], p @ inv[:3, :3].T + inv[:3, 3]])
    joint_of = dict(CONTROLLER_CHANNELS)
    for ch, links in _finger_links(hand).items():
        joint = joint_of[ch]
        lo, hi = hand.limits(joint)
        for units in range(CONTROLLER_MAX, -1, -step):
            q = dict(joints, **{joint: hi - units / CONTROLLER_MAX * (hi - lo)})
            poses = hand.link_poses(q)
            moved = [local[lk] @ poses[lk][:3, :3].T + poses[lk][:3, 3]
                     for lk in links if lk in local]
            if moved and tree.query(np.vstack(moved), k=1)[0].min() < gap_m:
                out[ch] = units
                break
    return out
