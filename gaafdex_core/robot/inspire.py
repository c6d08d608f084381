"""The Inspire RH56 hand over Modbus (RTU over RS-485, or TCP): its register map and one typed
client (pymodbus) that reads the hand's state and writes angles, speeds and forces.

Every register group holds six 16-bit values in the controller's channel order (little,
ring, middle, index, thumb bend, thumb rotation; :data:`CHANNELS`). Angles are 0…1000
(1000 = open), speeds 0…1000, force set-points 0…1000 grams; −1 (0xFFFF on the wire) leaves
a channel unchanged. Values travel in and out of the client as ``{channel: value}``
mappings, never as bare vectors; joint angles ↔ units go through
:mod:`gaafdex_core.hand.controller`.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from gaafdex_core.errors import InputError
from gaafdex_core.hand.controller import CONTROLLER_CHANNELS, CONTROLLER_MAX

CHANNELS: tuple[str, ...] = tuple(c for c, _ in CONTROLLER_CHANNELS)
#: The five channels that bend a finger (thumb rotation only turns the thumb).
BENDING: tuple[str, ...] = CHANNELS[:5]
#: The finger (as :data:`gaafdex_core.hand.FINGERS` names it) each bending channel closes.
CHANNEL_FINGER = {"little": "pinky", "ring": "ring", "middle": "middle", "index": "index",
                  "thumb_bend": "thumb"}

HAND_ID = 1000
CLEAR_ERROR = 1004
ANGLE_SET = 1486
FORCE_SET = 1498
SPEED_SET = 1522
ANGLE_ACT = 1546
FORCE_ACT = 1582
ERROR = 1606
STATUS = 1612
TEMP = 1618
#: one read from ANGLE_ACT through TEMP gives the whole state (78 registers)
STATE_FIRST, STATE_COUNT = ANGLE_ACT, TEMP + 6 - ANGLE_ACT
UNCHANGED = -1

#: ERROR bits of a channel (RH56 manual)
ERROR_BITS = {0: "locked rotor", 1: "over-temperature", 2: "over-current",
              3: "motor fault", 4: "communication fault"}
#: STATUS codes of a channel (RH56 manual)
STATUS_CODES = {0: "releasing", 1: "grasping", 2: "position reached", 3: "force reached",
                5: "current protection", 6: "locked rotor", 7: "fault"}
LIMITS = {"angle": (0, CONTROLLER_MAX), "speed": (0, 1000), "force": (0, 1000)}
#: What a reading may hold (RH56 manual; FORCE_ACT's bound is ours: three times the largest
#: set-point). Anything else is a fault of the hand or its link, never used.
READING_RANGES = {"ANGLE_ACT": (0, CONTROLLER_MAX), "FORCE_ACT": (-3000, 3000),
                  "ERROR": (0, 2 ** len(ERROR_BITS) - 1), "TEMP": (0, 120)}


class HandError(RuntimeError):
    """The hand cannot be reached or did not answer: the URL, what was asked, the timeout."""


class HandDataError(HandError):
    """The hand answered with something no hand sends: a short block of registers, a value
    outside its register's documented range, an unknown status code, a reply that does not
    decode. A fault of the hand or its link (never blamed on the user's input)."""


class HandFaultError(HandError):
    """The hand reports an error bit on a channel (it is never driven further)."""

    def __init__(self, url: str, errors: Mapping[str, int]) -> None:
        self.errors = {c: e for c, e in errors.items() if e}
        text = "; ".join(f"{c}: {describe_error(e)}" for c, e in self.errors.items())
        super().__init__(f"hand {url} reports an error: {text}")


def quiet_pymodbus() -> None:
    """Quiet pymodbus: it logs each failed request with a dump of the packets before it; our errors
    say what failed, so its logger shows only critical lines (unless the user set a level)."""
    log = logging.getLogger("pymodbus")
    if log.level == logging.NOTSET:
        log.setLevel(logging.CRITICAL)


def describe_error(bits: int) -> str:
    """An ERROR register's bits in words."""
    names = [name for bit, name in ERROR_BITS.items() if bits >> bit & 1]
    return ", ".join(names) or f"error code {bits}"


def to_signed(value: int) -> int:
    """A 16-bit register read as a signed integer."""
    return value - 0x10000 if value >= 0x8000 else value


def check_values(kind: str, values: Mapping[str, int | float], *, register: str
                 ) -> list[int]:
    """Six register values for ``kind`` (angle, speed, force) from a channel mapping
    (missing channels = −1, unchanged); out-of-range values raise :class:`InputError`
    naming the register and channel, before anything is written."""
    unknown = sorted(set(values) - set(CHANNELS))
    if unknown:
        raise InputError(None, register, f"channels among {', '.join(CHANNELS)}", unknown)
    lo, hi = LIMITS[kind]
    out = []
    for channel in CHANNELS:
        v = values.get(channel, UNCHANGED)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
            raise InputError(None, f"{register}.{channel}", f"an integer {lo}…{hi} or -1", v)
        iv = round(v)
        if iv != UNCHANGED and not lo <= iv <= hi:
            raise InputError(None, f"{register}.{channel}", f"an integer {lo}…{hi} or -1", v)
        out.append(iv & 0xFFFF)
    return out


@dataclass(frozen=True)
class HandURL:
    """Where the hand is: ``tcp://HOST:PORT?id=N`` or ``rtu://DEVICE?baud=B&id=N``."""

    scheme: str
    host: str  # TCP host, or the serial device path
    port: int  # TCP port (0 for RTU)
    baud: int
    device_id: int

    @classmethod
    def parse(cls, url: str) -> HandURL:
        """Parse a hand URL (a clear :class:`InputError` for anything else)."""
        expected = ("a hand URL: tcp://HOST:PORT[?id=N] or "
                    "rtu:///dev/ttyUSB0[?baud=115200&id=1]")
        try:
            parts = urlsplit(str(url))
            query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
        except ValueError:  # an unclosed [IPv6] bracket, …
            raise InputError(None, "hand URL", expected, url) from None
        unknown = sorted(set(query) - {"id", "baud"})
        if parts.scheme not in ("tcp", "rtu") or unknown:
            raise InputError(None, "hand URL", expected, url)
        try:
            device_id = int(query.get("id", 1))
            baud = int(query.get("baud", 115200))
            port = (parts.port or 502) if parts.scheme == "tcp" else 0
        except ValueError:
            raise InputError(None, "hand URL", expected, url) from None
        if not 0 <= device_id <= 247 or baud <= 0:
            raise InputError(None, "hand URL", "an id 0…247 and a positive baud rate", url)
        host = (parts.hostname or "") if parts.scheme == "tcp" else parts.path
        if not host:
            raise InputError(None, "hand URL", expected, url)
        return cls(parts.scheme, host, port, baud, device_id)

    def __str__(self) -> str:
        if self.scheme == "tcp":
            return f"tcp://{self.host}:{self.port}?id={self.device_id}"
        return f"rtu://{self.host}?baud={self.baud}&id={self.device_id}"


@dataclass(frozen=True)
class HandState:
    """One reading of the hand: per channel its angle (0…1000), force (grams, signed),
    error bits, status code and temperature (°C), and when it was read (monotonic s)."""

    angle: dict[str, int]
    force: dict[str, int]
    error: dict[str, int]
    status: dict[str, int]
    temperature: dict[str, int]
    time: float

    @classmethod
    def from_registers(cls, regs: list[int], t: float, url: str = "the hand") -> HandState:
        """The state from one read of :data:`STATE_COUNT` registers from :data:`STATE_FIRST`;
        a value outside its register's range is a :class:`HandDataError` naming it."""
        if len(regs) != STATE_COUNT:
            raise HandDataError(f"hand {url}: reading ANGLE_ACT…TEMP returned {len(regs)} "
                                f"registers, not {STATE_COUNT}: a fault of the hand or its link")

        def group(start: int, name: str, signed: bool = False) -> dict[str, int]:
            off = start - STATE_FIRST
            out = {}
            for ch, raw in zip(CHANNELS, regs[off:off + 6], strict=True):
                v = to_signed(raw) if signed else raw
                ok = (v in STATUS_CODES if name == "STATUS"
                      else READING_RANGES[name][0] <= v <= READING_RANGES[name][1])
                if not ok:
                    allowed = (f"one of the codes {sorted(STATUS_CODES)}" if name == "STATUS"
                               else "{}…{}".format(*READING_RANGES[name]))
                    raise HandDataError(f"hand {url}: {name}.{ch} reads {v}, outside its "
                                        f"range ({allowed}): a fault of the hand or its link")
                out[ch] = v
            return out
        return cls(group(ANGLE_ACT, "ANGLE_ACT"), group(FORCE_ACT, "FORCE_ACT", signed=True),
                   group(ERROR, "ERROR"), group(STATUS, "STATUS"), group(TEMP, "TEMP"), t)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {"angle": self.angle, "force": self.force, "error": self.error,
                "status": self.status, "temperature": self.temperature}


class InspireClient:
    """A connection to one Inspire hand. Use as a context manager, or call :meth:`close`.

    Every read of the state also reads the ERROR registers and raises :class:`HandFaultError`
    when one is set (``check=False`` to read a faulted hand); every write is range-checked
    first; every request has a short timeout named in the error when it expires.
    """

    def __init__(self, url: str | HandURL, *, timeout_s: float = 0.3) -> None:
        from pymodbus.client import ModbusSerialClient, ModbusTcpClient

        quiet_pymodbus()
        self.url = url if isinstance(url, HandURL) else HandURL.parse(url)
        self.timeout_s = float(timeout_s)
        u = self.url
        if u.scheme == "tcp":
            self._client: Any = ModbusTcpClient(u.host, port=u.port, timeout=self.timeout_s,
                                                retries=0, reconnect_delay=0)
        else:
            self._client = ModbusSerialClient(u.host, baudrate=u.baud, bytesize=8, parity="N",
                                              stopbits=1, timeout=self.timeout_s, retries=0,
                                              reconnect_delay=0)
        t0 = time.monotonic()
        if not self._client.connect():
            self._client.close()
            raise HandError(f"hand {u}: no connection within {self.timeout_s:g} s "
                            f"({time.monotonic() - t0:.2f} s: is it on, and the URL right?)")
        self.hand_id = self._read(HAND_ID, 1, "HAND_ID")[0]

    # -- the wire -------------------------------------------------------------------------
    def _request(self, verb: str, address: int, what: str, call: Callable[[], Any]) -> Any:
        """One Modbus request; whatever fails is a :class:`HandError` naming the hand, the
        register and why (a reply that does not decode: :class:`HandDataError`)."""
        from pymodbus.exceptions import ModbusException

        where = f"hand {self.url}: {verb} {what} (register {address})"
        try:
            rr = call()
        except ModbusException as err:
            raise HandError(f"{where} failed within the {self.timeout_s:g} s timeout: {err}"
                            ) from None
        except OSError as err:
            raise HandError(f"{where}: the link failed ({err})") from None
        except (ValueError, TypeError, IndexError, KeyError, struct.error) as err:
            raise HandDataError(f"{where}: the reply does not decode "
                                f"({type(err).__name__}: {err})") from None
        if rr.isError():
            raise HandError(f"{where}: {rr}")
        return rr

    def _read(self, address: int, count: int, what: str) -> list[int]:
        rr = self._request("reading", address, what, lambda: self._client.read_holding_registers(
            address, count=count, device_id=self.url.device_id))
        regs = list(getattr(rr, "registers", None) or [])
        if len(regs) != count or not all(isinstance(v, int) and 0 <= v <= 0xFFFF
                                         for v in regs):
            raise HandDataError(f"hand {self.url}: reading {what} (register {address}) "
                                f"returned {len(regs)} registers, not {count}: a fault of the "
                                "hand or its link")
        return regs

    def _write(self, address: int, values: list[int], what: str) -> None:
        self._request("writing", address, what, lambda: self._client.write_registers(
            address, values, device_id=self.url.device_id))

    # -- the hand -------------------------------------------------------------------------
    def read_state(self, *, check: bool = True) -> HandState:
        """Angles, forces, errors, status and temperatures in one request."""
        regs = self._read(STATE_FIRST, STATE_COUNT, "ANGLE_ACT…TEMP")
        state = HandState.from_registers(regs, time.monotonic(), str(self.url))
        if check and any(state.error.values()):
            raise HandFaultError(str(self.url), state.error)
        return state

    def read_set_points(self) -> dict[str, dict[str, int]]:
        """The angle, force and speed set-points as the hand holds them."""
        out = {}
        for name, addr in (("angle", ANGLE_SET), ("force", FORCE_SET), ("speed", SPEED_SET)):
            values = self._read(addr, 6, f"{name.upper()}_SET")
            lo, hi = LIMITS[name]
            for ch, v in zip(CHANNELS, values, strict=True):
                if not lo <= v <= hi:
                    raise HandDataError(f"hand {self.url}: {name.upper()}_SET.{ch} reads {v}, "
                                        f"outside its range ({lo}…{hi}): a fault of the hand "
                                        "or its link")
            out[name] = dict(zip(CHANNELS, values, strict=True))
        return out

    def set_angles(self, angles: Mapping[str, int | float]) -> None:
        """Write ANGLE_SET (channels not given stay as they are)."""
        self._write(ANGLE_SET, check_values("angle", angles, register="ANGLE_SET"),
                    "ANGLE_SET")

    def set_speeds(self, speeds: Mapping[str, int | float]) -> None:
        """Write SPEED_SET (channels not given stay as they are)."""
        self._write(SPEED_SET, check_values("speed", speeds, register="SPEED_SET"),
                    "SPEED_SET")

    def set_forces(self, forces: Mapping[str, int | float]) -> None:
        """Write FORCE_SET, grams (channels not given stay as they are)."""
        self._write(FORCE_SET, check_values("force", forces, register="FORCE_SET"),
                    "FORCE_SET")

    def clear_errors(self) -> None:
        """Write CLEAR_ERROR."""
        self._write(CLEAR_ERROR, [1], "CLEAR_ERROR")

    def open(self) -> None:
        """Every channel to 1000 (open; the thumb unrotated)."""
        self.set_angles(dict.fromkeys(CHANNELS, CONTROLLER_MAX))

    def stop(self) -> None:
        """Hold every channel where it is now (its actual angle becomes its set-point)."""
        self.set_angles(self.read_state(check=False).angle)

    def close(self) -> None:
        """Close the connection."""
        self._client.close()

    def __enter__(self) -> InspireClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
