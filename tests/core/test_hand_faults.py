"""A hand that fails mid-grasp (issue 32): garbage, out-of-range values, a short block, a
trickling link, an exception, a timeout, Ctrl+C — the open command is the last thing sent,
every time, and the outcome names the fault; "stable" only when fingers touched.

The faults are injected between the client and the simulated hand served on loopback by
pymodbus: :class:`FaultyLink` passes every request to the real Modbus client and spoils the
replies from the ``after``-th state read on.
"""

import json
import struct
import time

import pytest
from pymodbus.exceptions import ModbusIOException
from test_robot import LINK_S, a_proposal

from gaafdex_core.cli import main
from gaafdex_core.errors import InputError
from gaafdex_core.hand import controller_units, get_gesture, load_hand
from gaafdex_core.robot.fafm import ExecuteConfig, fafm_grasp, load_execute_config, preshape
from gaafdex_core.robot.inspire import (
    ANGLE_SET,
    BENDING,
    STATE_FIRST,
    HandDataError,
    HandURL,
    InspireClient,
)
from gaafdex_core.robot.sim import SimConfig, SimServer, SimulatedHand

OPEN = (ANGLE_SET, [1000] * 6)


class FaultyLink:
    """The real pymodbus client, with the state replies spoiled in one way once ``after``
    angle commands were sent (1: the pre-shape's; more: the close loop's); every write is
    kept in order."""

    def __init__(self, inner, mode: str, after: int = 1, writes_fail: bool = False) -> None:
        self.inner, self.mode, self.after, self.writes_fail = inner, mode, after, writes_fail
        self.writes: list[tuple[int, list[int]]] = []
        self.failed = False

    def read_holding_registers(self, address, count, device_id):
        rr = self.inner.read_holding_registers(address, count=count, device_id=device_id)
        angle_writes = sum(a == ANGLE_SET for a, _ in self.writes)
        if address != STATE_FIRST or angle_writes < self.after:
            return rr
        self.failed = True
        mode = self.mode
        if mode == "short block":
            rr.registers = rr.registers[:10]
        elif mode == "angle 65535":
            rr.registers[0] = 65535
        elif mode == "angle 1500":
            rr.registers[3] = 1500
        elif mode == "garbage":
            rr.registers = [0xBEEF ^ (i * 977) & 0xFFFF for i in range(count)]
        elif mode == "undecodable":
            raise struct.error("unpack requires a buffer of 156 bytes")
        elif mode == "exception":
            raise RuntimeError("a bug in the transport")
        elif mode == "timeout":
            raise ModbusIOException(f"no response within {LINK_S:g} s")
        elif mode == "ctrl-c":
            raise KeyboardInterrupt
        elif mode == "trickle":
            time.sleep(0.2)
        return rr

    def write_registers(self, address, values, device_id):
        self.writes.append((address, list(values)))
        if self.writes_fail and self.failed:
            raise ModbusIOException(f"no response within {LINK_S:g} s")
        return self.inner.write_registers(address, values, device_id=device_id)

    def close(self):
        self.inner.close()


def gesture_units(gid: int = 6) -> dict[str, int]:
    return controller_units(load_hand(), get_gesture(gid).joints)


def contact_before(units: dict[str, int], by: int = 60) -> dict[str, int | None]:
    return {ch: min(1000, units[ch] + by) for ch in BENDING}


@pytest.fixture
def sim():
    server = SimServer(SimulatedHand(SimConfig(contact=contact_before(gesture_units()))),
                       port=0).start()
    yield server
    server.stop()


def faulty_client(sim, mode: str, **kw) -> tuple[InspireClient, FaultyLink]:
    client = InspireClient(sim.url, timeout_s=LINK_S)
    link = FaultyLink(client._client, mode, **kw)
    client._client = link
    return client, link


CASES = [("short block", "fault", "10 registers, not 78"),
         ("angle 65535", "fault", "ANGLE_ACT.little reads 65535, outside its range"),
         ("angle 1500", "fault", "ANGLE_ACT.index reads 1500"),
         ("garbage", "fault", "outside its range"),
         ("undecodable", "fault", "does not decode (error: unpack requires"),
         ("exception", "error", "internal error: RuntimeError: a bug in the transport"),
         ("timeout", "error", f"failed within the {LINK_S:g} s timeout"),
         ("ctrl-c", "interrupted", "interrupted (Ctrl+C)")]


@pytest.mark.parametrize("mode, result, said", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("after", [1, 6], ids=["while pre-shaping", "while closing"])
def test_a_fault_mid_grasp_ends_with_the_open_command(sim, mode, result, said, after):
    client, link = faulty_client(sim, mode, after=after)
    with client:
        out = fafm_grasp(client, gesture_units(), "index", ExecuteConfig())
    assert link.failed and out.result == result, out.message
    assert (out.close_s > 0) == (after > 1)  # the close loop had begun, or not
    assert said in out.message and out.message.endswith("the hand was opened")
    assert out.opened is True and out.time_to_stable_s is None
    assert link.writes[-1] == OPEN  # the last command sent
    assert sim.hand.angle_set == [1000] * 6  # and the hand has it
    # the user's input is never blamed for the hand's reply
    assert "field 'ANGLE_SET" not in out.message


def test_the_preshape_alone_opens_the_hand_on_a_fault(sim):
    client, link = faulty_client(sim, "short block")
    with client, pytest.raises(HandDataError, match=r"10 registers.*the hand was opened"):
        preshape(client, gesture_units(), "index", ExecuteConfig())
    assert link.writes[-1] == OPEN and sim.hand.angle_set == [1000] * 6


def test_when_the_open_command_cannot_be_delivered_the_report_says_so(sim):
    client, link = faulty_client(sim, "timeout", after=6, writes_fail=True)
    with client:
        out = fafm_grasp(client, gesture_units(), "index", ExecuteConfig())
    assert out.result == "error" and out.opened is False
    assert "THE HAND MAY STILL BE CLOSED" in out.message
    assert link.writes[-2:] == [OPEN, OPEN]  # tried twice
    assert sim.hand.angle_set != [1000] * 6  # it really is still driven


def test_a_trickling_link_keeps_to_the_timeout(sim):
    client, link = faulty_client(sim, "trickle", after=1)
    t = time.monotonic()
    with client:
        out = fafm_grasp(client, gesture_units(), "index", ExecuteConfig(timeout_s=1.0))
    took = time.monotonic() - t
    assert out.result == "timeout" and out.opened is True, out.message
    assert took < 1.0 + 0.3 + 0.5  # the timeout, one slow request, the opening write
    assert link.writes[-1] == OPEN


def test_a_slow_sampling_rate_does_not_outlast_the_timeout(sim):
    t = time.monotonic()
    with InspireClient(sim.url, timeout_s=LINK_S) as client:
        out = fafm_grasp(client, gesture_units(), "index",
                         ExecuteConfig(sample_hz=1, timeout_s=0.6).check())
    assert out.result == "timeout" and time.monotonic() - t < 1.5
    assert sim.hand.angle_set == [1000] * 6
    with pytest.raises(InputError, match="field 'sample_hz'"):
        ExecuteConfig(sample_hz=0.01).check()


def test_a_grasp_that_touches_nothing_is_not_stable(tmp_path, capsys):
    with SimServer(SimulatedHand(SimConfig(contact=dict.fromkeys(BENDING))), port=0) as s, \
            InspireClient(s.url, timeout_s=LINK_S) as client:
        out = fafm_grasp(client, gesture_units(), "index", ExecuteConfig())
        assert out.result == "no contact" and out.time_to_stable_s is None
        assert {f.reason for f in out.fingers.values()} == {"no contact"}
        assert out.opened is True and s.hand.angle_set == [1000] * 6


def test_the_simulators_parameters_are_checked(capfd):
    for bad in ("0", "-8", "nan", "inf"):
        with pytest.raises(SystemExit) as exit_:
            main(["hand", "sim", "--stiffness", bad, "--port", "0"])
        assert exit_.value.code == 2
        err = capfd.readouterr().err
        assert err.count("\n") == 1 and "--stiffness" in err
    with pytest.raises(InputError, match="stiffness_g_per_unit"):
        SimulatedHand(SimConfig(stiffness_g_per_unit=0.0))


def test_a_busy_port_for_the_simulator_is_one_line(capfd):
    with SimServer(port=0) as busy:
        assert main(["hand", "sim", "--port", str(busy.port)]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "--port" in err, err


@pytest.mark.parametrize("url", ["tcp://[::1:5020", "tcp://h:99999", "tcp://h:x"])
def test_malformed_hand_urls_are_refused_by_name(url):
    with pytest.raises(InputError, match="hand URL"):
        HandURL.parse(url)


def test_execute_configs_that_are_not_text_are_refused(tmp_path):
    path = tmp_path / "exec.yaml"
    path.write_bytes(b"speed: \xff\xfe\n")
    with pytest.raises(InputError, match=r"exec\.yaml.*UTF-8"):
        load_execute_config(path)


def spoil(path, change) -> None:
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(obj))


def non_rigid(obj):
    obj["grasp"]["T_world_hand"][0][0] = 2.0


def all_zero(obj):
    obj["grasp"]["T_world_hand"] = [[0.0] * 4 for _ in range(4)]


def joint_as_text(obj):
    name = next(iter(obj["grasp"]["joints"]))
    obj["grasp"]["joints"][name] = "0.5"


EXECUTE_CASES = [
    (["--timeout", "-1"], None, "--timeout"), (["--timeout", "nan"], None, "--timeout"),
    (["--timeout", "inf"], None, "--timeout"), (["--hand", "tcp://[::1:5020"], None, "hand URL"),
    ([], non_rigid, "grasp.T_world_hand"), ([], all_zero, "grasp.T_world_hand"),
    ([], joint_as_text, "grasp.joint"), (["--config", "CONFIG"], None, "UTF-8"),
]


@pytest.mark.parametrize("extra, change, said", EXECUTE_CASES,
                         ids=["timeout-1", "timeout-nan", "timeout-inf", "ipv6-url", "non-rigid",
                              "all-zero-pose", "joint-as-text", "config-not-utf8"])
def test_bad_execute_input_is_one_line_and_exit_2(tmp_path, capfd, extra, change, said):
    path = tmp_path / "p.json"
    a_proposal(path)
    if change:
        spoil(path, change)
    (tmp_path / "c.yaml").write_bytes(b"speed: \xff\n")
    args = [a.replace("CONFIG", str(tmp_path / "c.yaml")) for a in extra]
    try:
        code = main(["execute", str(path), "--json", *args])
    except SystemExit as exit_:  # argparse's usage errors
        code = exit_.code
    err = capfd.readouterr().err
    assert code == 2 and err.count("\n") == 1 and said in err, err
