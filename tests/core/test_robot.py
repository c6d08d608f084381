"""Execution on the hand, against the simulated Inspire hand served on loopback by pymodbus's
own server: the client's reads and writes, FAFM closing, faults, unreachable hands,
range checks, the arm's flange target, and the CLI."""

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from conftest import SAMPLE_SCENES
from scipy.spatial.transform import Rotation

from gaafdex_core.capture import import_capture
from gaafdex_core.cli import main
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import point_cloud
from gaafdex_core.grasp import propose_grasp
from gaafdex_core.hand import controller_units, get_gesture, load_hand
from gaafdex_core.proposal import GraspProposal
from gaafdex_core.robot.arm import DEFAULT_T_FLANGE_HAND, arm_target, ur_pose, ur_pose_matrix
from gaafdex_core.robot.fafm import ExecuteConfig, fafm_grasp, load_execute_config
from gaafdex_core.robot.inspire import (
    BENDING,
    CHANNELS,
    HandError,
    HandFaultError,
    HandURL,
    InspireClient,
)
from gaafdex_core.robot.sim import SimConfig, SimServer, SimulatedHand, contact_angles

# The loopback link's request timeout in tests that are not about it: on a loaded CI
# machine a read of the simulated hand has been seen to take longer than the hand's 0.3 s.
LINK_S = 2.0


def gesture_units(gid: int) -> dict[str, int]:
    return controller_units(load_hand(), get_gesture(gid).joints)


@pytest.fixture
def sim():
    """A simulated hand whose fingers meet an object 60 units before the gesture 6 closes,
    the functional index (its tip put on the surface by the wrist solve) 10 units after."""
    units = gesture_units(6)
    contact = {ch: min(1000, units[ch] + 60) for ch in BENDING}
    contact["index"] = units["index"] - 10
    server = SimServer(SimulatedHand(SimConfig(contact=contact)), port=0).start()
    yield server
    server.stop()


def test_an_angle_set_point_is_read_back_after_the_motion(sim):
    with InspireClient(sim.url, timeout_s=LINK_S) as hand:
        assert hand.hand_id == 1
        hand.set_speeds(dict.fromkeys(CHANNELS, 1000))
        hand.set_angles({"middle": 900, "thumb_rotation": 300})
        assert hand.read_set_points()["angle"]["middle"] == 900
        end = time.monotonic() + 3
        while time.monotonic() < end:
            s = hand.read_state()
            if s.angle["middle"] == 900 and s.angle["thumb_rotation"] == 300:
                break
        assert s.angle["middle"] == 900 and s.angle["thumb_rotation"] == 300
        assert s.angle["index"] == 1000  # -1: the others left as they were
        assert hand.read_set_points()["angle"]["index"] == 1000


def test_fafm_stops_each_finger_at_its_contact_with_the_simulators_force(sim):
    units = gesture_units(6)
    cfg = ExecuteConfig()
    with InspireClient(sim.url, timeout_s=LINK_S) as hand:
        out = fafm_grasp(hand, units, "index", cfg)
    assert out.result == "stable", out.message
    assert out.sample_hz >= 50
    assert out.time_to_stable_s is not None and 0 < out.time_to_stable_s < cfg.timeout_s
    for ch in BENDING:
        f = out.fingers[ch]
        true = sim.hand.true_force(ch)
        assert f.reason in ("settled", "force limit"), (ch, f)
        assert true > cfg.contact_force_g and abs(f.force_g - true) <= 0.1 * true, (ch, f, true)
        contact = sim.hand.config.contact[ch]
        assert f.contact_angle is not None and abs(f.contact_angle - contact) <= 30, (ch, f)
        assert contact - 80 <= f.angle <= contact  # stopped past the contact, not through it


def test_a_raised_error_bit_stops_the_grasp_and_opens_the_hand(sim):
    threading.Timer(0.4, sim.hand.raise_error, ("ring", "over-current")).start()
    with InspireClient(sim.url, timeout_s=LINK_S) as hand:
        out = fafm_grasp(hand, gesture_units(6), "index", ExecuteConfig())
        assert out.result == "fault" and "ring: over-current" in out.message
        assert hand.read_set_points()["angle"] == dict.fromkeys(CHANNELS, 1000)
        with pytest.raises(HandFaultError, match="ring: over-current"):
            hand.read_state()
        writes = sim.hand.writes
        again = fafm_grasp(hand, gesture_units(6), "index", ExecuteConfig())
        assert again.result == "fault"
        # a hand that reports an error is never driven: only the opening write was sent
        assert sim.hand.writes == writes + 1
        hand.clear_errors()
        assert not any(hand.read_state().error.values())


def test_stop_and_timeout_open_the_hand(sim):
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    with InspireClient(sim.url, timeout_s=LINK_S) as hand:
        out = fafm_grasp(hand, gesture_units(6), "index", ExecuteConfig(), stop=stop)
        assert out.result == "stopped"
        assert hand.read_set_points()["angle"] == dict.fromkeys(CHANNELS, 1000)
        out = fafm_grasp(hand, gesture_units(6), "index", ExecuteConfig(timeout_s=0.5))
        assert out.result == "timeout" and out.time_to_stable_s is None
        assert hand.read_set_points()["angle"] == dict.fromkeys(CHANNELS, 1000)


def test_out_of_range_values_are_refused_before_anything_is_written(sim):
    with InspireClient(sim.url, timeout_s=LINK_S) as hand:
        before = sim.hand.writes
        for call, bad, field in ((hand.set_angles, {"index": 1001}, "ANGLE_SET.index"),
                                 (hand.set_forces, {"little": -5}, "FORCE_SET.little"),
                                 (hand.set_speeds, {"ring": 2000}, "SPEED_SET.ring"),
                                 (hand.set_angles, {"wrist": 3}, "ANGLE_SET"),
                                 (hand.set_angles, {"index": float("nan")}, "ANGLE_SET.index")):
            with pytest.raises(InputError, match=field):
                call(bad)
        with pytest.raises(InputError, match="speed"):
            fafm_grasp(hand, gesture_units(6), "index", ExecuteConfig(speed=900).check())
        assert sim.hand.writes == before


def a_proposal(path):
    """A proposal on the drill sample scene (a heat spot mid-way through its valid depth)."""
    capture = import_capture(SAMPLE_SCENES / "drill_press_hold")
    heat = np.zeros((capture.height, capture.width), np.float32)
    ok = np.argwhere(np.isfinite(capture.depth_m))
    v, u = ok[len(ok) // 2]
    heat[v - 2:v + 3, u - 2:u + 3] = 1.0
    prop = propose_grasp(capture, heat, "press")
    prop.save(path)
    return capture, prop


def test_an_unreachable_hand_is_a_clear_error_within_two_seconds(tmp_path, capsys):
    for url in ("tcp://127.0.0.1:9", "rtu:///dev/gaafdex-no-such-port?baud=115200&id=1"):
        t = time.monotonic()
        with pytest.raises(HandError, match=r"no connection within 0\.3 s"):
            InspireClient(url)
        assert time.monotonic() - t < 2.0
    a_proposal(tmp_path / "p.json")
    t = time.monotonic()
    assert main(["execute", str(tmp_path / "p.json"), "--hand", "tcp://127.0.0.1:9"]) == 2
    assert time.monotonic() - t < 2.0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "hand tcp://127.0.0.1:9?id=1: no connection" in err


def test_hand_urls_are_parsed_or_refused_by_name():
    assert str(HandURL.parse("tcp://127.0.0.1:5020")) == "tcp://127.0.0.1:5020?id=1"
    u = HandURL.parse("rtu:///dev/ttyUSB0?baud=115200&id=2")
    assert (u.scheme, u.host, u.baud, u.device_id) == ("rtu", "/dev/ttyUSB0", 115200, 2)
    for bad in ("http://x:1", "tcp://:5020", "tcp://h:1?speed=3", "rtu:///dev/x?id=300"):
        with pytest.raises(InputError, match="hand URL"):
            HandURL.parse(bad)


def test_execute_configs_are_checked(tmp_path):
    path = tmp_path / "exec.yaml"
    path.write_text("speed: 700\nmax_speed: 600\n")
    with pytest.raises(InputError, match=r"exec.yaml: field 'speed'"):
        load_execute_config(path)
    path.write_text("sped: 100\n")
    with pytest.raises(InputError, match="sped"):
        load_execute_config(path)
    path.write_text("speed: 200\nforce_limit: 300\n")
    cfg = load_execute_config(path)
    assert (cfg.speed, cfg.force_limit, cfg.max_force) == (200, 300, 800)


def test_the_arm_target_composes_back_to_the_wrist_pose():
    rng = np.random.default_rng(0)
    hand = load_hand()
    g = get_gesture(0)
    for _ in range(5):
        T_world_hand = np.eye(4)
        T_world_hand[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T_world_hand[:3, 3] = rng.normal(0, 0.3, 3)
        T_base_world = np.eye(4)
        T_base_world[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T_base_world[:3, 3] = rng.normal(0, 0.5, 3)
        arm = arm_target(hand, g.joints, g.functional_finger, T_world_hand,
                         T_base_world=T_base_world, approach_m=0.1)
        np.testing.assert_allclose(arm.T_base_flange @ DEFAULT_T_FLANGE_HAND,
                                   T_base_world @ T_world_hand, atol=1e-9)
        back = arm.T_base_flange[:3, 3] - arm.T_base_flange_approach[:3, 3]
        np.testing.assert_allclose(back, 0.1 * arm.press_direction_base, atol=1e-12)
        for T in (arm.T_base_flange, arm.T_base_flange_approach):
            p = ur_pose(T)
            r = Rotation.from_rotvec(p[3:])
            np.testing.assert_allclose(r.as_matrix(), T[:3, :3], atol=1e-9)
            np.testing.assert_allclose(ur_pose_matrix(p), T, atol=1e-9)


def test_a_proposal_carries_its_arm_target_and_sim_contacts(tmp_path):
    capture, prop = a_proposal(tmp_path / "p.json")
    back = GraspProposal.from_json(json.loads(json.dumps(prop.to_json())))
    T = np.asarray(back.arm["T_base_flange"]) @ np.asarray(back.arm["T_flange_hand"])
    np.testing.assert_allclose(T, prop.grasp.T_world_hand, atol=1e-9)
    T_camera_hand = np.asarray(prop.T_camera_hand)
    contact = contact_angles(load_hand(), prop.grasp.joints, T_camera_hand,
                             point_cloud(capture, stride=2).points)
    func = {"index": "index"}[prop.grasp.functional_finger]
    units = controller_units(load_hand(), prop.grasp.joints)
    # the functional tip was put on the surface: its finger touches by the gesture's angle
    assert contact[func] is not None and contact[func] >= units[func] - 10


def test_execute_dry_run_and_against_the_simulator(tmp_path, capsys):
    path = tmp_path / "p.json"
    a_proposal(path)
    assert main(["execute", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert [w["register"] for w in rep["dry_run"]] == ["SPEED_SET", "FORCE_SET", "ANGLE_SET",
                                                       "ANGLE_SET"]
    assert rep["arm"]["ur_pose"] and "execution" not in rep
    units = rep["gesture_units"]
    contact = {ch: min(1000, units[ch] + 50) for ch in BENDING}
    with SimServer(SimulatedHand(SimConfig(contact=contact)), port=0) as server:
        assert main(["execute", str(path), "--hand", server.url, "--json",
                     "--timeout", str(LINK_S), "--out", str(tmp_path / "run.json")]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["execution"]["result"] == "stable"
    assert json.loads((tmp_path / "run.json").read_text())["execution"]["result"] == "stable"


def test_the_hand_sim_command_serves_contacts_from_a_proposal(tmp_path):
    a_proposal(tmp_path / "p.json")
    proc = subprocess.Popen([sys.executable, "-m", "gaafdex_core.cli", "hand", "sim",
                             "--port", "0", "--proposal", str(tmp_path / "p.json"),
                             "--capture", str(SAMPLE_SCENES / "drill_press_hold")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        info = json.loads(proc.stdout.readline())
        assert info["url"].startswith("tcp://127.0.0.1:") and "first touch" in info["contact_from"]
        assert info["contact"]["index"] is not None
        with InspireClient(info["url"], timeout_s=LINK_S) as hand:
            hand.set_angles({"index": 0})
            end = time.monotonic() + 5
            while time.monotonic() < end and (s := hand.read_state()).status["index"] != 3:
                time.sleep(0.02)
            assert s.status["index"] == 3  # stopped by the force set-point on the object
            assert s.angle["index"] < info["contact"]["index"] and s.force["index"] > 900
    finally:
        proc.terminate()
        proc.wait(10)
