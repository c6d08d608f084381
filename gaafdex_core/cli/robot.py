"""``gaafdex hand sim`` and ``gaafdex execute``: a simulated Inspire hand on Modbus TCP, and a
reviewed grasp sent to a hand (FAFM closing) with the arm's flange target."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.cli.common import positive_number, positive_seconds, print_json
from gaafdex_core.errors import InputError


@dataclass
class GraspFile:
    """A proposal or a record read for execution: its grasp and where its world is."""

    path: Path
    kind: str  # proposal | record
    grasp: Any  # gaafdex_core.proposal.Grasp
    T_world_camera: np.ndarray
    capture_path: str | None


def read_grasp_file(path: Path) -> GraspFile:
    """A proposal JSON (``gaafdex predict --out``) or a correction record."""
    from gaafdex_core.capture import read_capture_meta
    from gaafdex_core.io import read_json
    from gaafdex_core.proposal import GraspProposal
    from gaafdex_core.records import CorrectionRecord

    obj = read_json(path)
    if isinstance(obj, dict) and "record_id" in obj:
        rec = CorrectionRecord.from_json(obj, source=str(path))
        T = np.eye(4)
        if rec.capture_path and Path(rec.capture_path, "camera.json").exists():
            T = read_capture_meta(rec.capture_path).T_world_camera
        return GraspFile(path, "record", rec.grasp, T, rec.capture_path)
    prop = GraspProposal.from_json(obj, source=str(path))
    T_wc = np.asarray(prop.grasp.T_world_hand) @ np.linalg.inv(np.asarray(prop.T_camera_hand))
    return GraspFile(path, "proposal", prop.grasp, T_wc, None)


def _base_world(args: argparse.Namespace, src: GraspFile) -> tuple[np.ndarray, str]:
    """``T_base_world`` and what it came from."""
    from gaafdex_core.io import read_json
    from gaafdex_core.robot.arm import pose_from_json

    if not args.base_camera:
        return np.eye(4), "the capture's world (T_world_camera is the hand–eye calibration)"
    obj = read_json(Path(args.base_camera))
    value = obj.get("T_base_camera") if isinstance(obj, dict) else obj
    T_bc = pose_from_json(value, args.base_camera, "T_base_camera")
    return T_bc @ np.linalg.inv(src.T_world_camera), f"T_base_camera from {args.base_camera}"


def cmd_execute(args: argparse.Namespace) -> int:
    from gaafdex_core.hand import controller_units, load_hand
    from gaafdex_core.robot.arm import arm_target
    from gaafdex_core.robot.fafm import fafm_grasp, load_execute_config, planned_writes
    from gaafdex_core.robot.inspire import InspireClient

    cfg = load_execute_config(args.config)
    src = read_grasp_file(Path(args.grasp))
    T_bw, base = _base_world(args, src)
    g = src.grasp
    arm = arm_target(load_hand(), g.joints, g.functional_finger, g.T_world_hand,
                     T_base_world=T_bw, T_flange_hand=np.asarray(cfg.flange_to_hand),
                     approach_m=cfg.approach_m).to_json()
    units = controller_units(load_hand(), g.joints)
    plan = planned_writes(units, g.functional_finger, cfg)
    report: dict[str, Any] = {"grasp": str(src.path), "kind": src.kind, "base": base,
                              "arm": arm, "gesture_units": units,
                              "functional_finger": g.functional_finger}
    dry = args.dry_run or not args.hand
    if dry:
        report["dry_run"] = [{"register": name, "values": values} for name, values in plan]
    else:
        with InspireClient(args.hand, timeout_s=args.timeout) as client:
            outcome = fafm_grasp(client, units, g.functional_finger, cfg)
        report["execution"] = outcome.to_json()
        if outcome.result == "interrupted":
            print(f"gaafdex: stopped (Ctrl+C): {outcome.message}")
            return 130
    if args.out:
        from gaafdex_core.io import write_json

        write_json(Path(args.out), report)
    if args.json:
        print_json(report)
        return 0 if dry or report["execution"]["result"] == "stable" else 1
    _print_report(report, cfg.sample_hz, cfg.close_rate)
    return 0 if dry or report["execution"]["result"] == "stable" else 1


def _print_report(report: dict[str, Any], hz: float, rate: float) -> None:
    arm = report["arm"]
    fmt = ", ".join
    print(f"{report['grasp']} ({report['kind']}), functional finger "
          f"{report['functional_finger']}; base frame: {report['base']}")
    print("flange target   (UR pose x y z rx ry rz): "
          + fmt(f"{v:+.4f}" for v in arm["ur_pose"]))
    print(f"approach, {arm['approach_m']:g} m back: "
          + fmt(f"{v:+.4f}" for v in arm["ur_pose_approach"]))
    if "dry_run" in report:
        print("dry run: the writes a grasp begins with (no hand is contacted)")
        for i, w in enumerate(report["dry_run"]):
            what = "close toward" if i == 3 else "write"
            print(f"  {what} {w['register']}: " + fmt(f"{c} {v}" for c, v in w["values"].items()))
        print(f"  (the close steps at {rate:g} units/s, reading FORCE_ACT at {hz:g} Hz; each "
              "finger stops when its force settles)")
        return
    ex = report["execution"]
    print(f"{ex['result']}: {ex['message'] or 'every finger stable'}; pre-shape "
          f"{ex['preshape_s']:.2f} s, close {ex['close_s']:.2f} s, "
          f"{ex['samples']} samples at {ex['sample_hz']:.0f} Hz")
    for ch, f in ex["fingers"].items():
        print(f"  {ch:14s} angle {f['angle']:4d}  force {f['force_g']:6.0f} g  "
              f"{f['time_s']:5.2f} s  {f['reason']}")
    if ex["time_to_stable_s"] is not None:
        print(f"time to a stable grasp: {ex['time_to_stable_s']:.2f} s")


def _parse_contacts(items: list[str]) -> dict[str, int | None]:
    from gaafdex_core.robot.inspire import BENDING

    out: dict[str, int | None] = {}
    for item in items:
        ch, sep, value = item.partition("=")
        if not sep or ch not in BENDING:
            raise InputError(None, "--contact", f"CHANNEL=UNITS with a channel among "
                             f"{', '.join(BENDING)}", item)
        if value == "none":
            out[ch] = None
            continue
        try:
            units = int(value)
        except ValueError:
            raise InputError(None, f"--contact {ch}", "an integer 0…1000 or none", value) \
                from None
        if not 0 <= units <= 1000:
            raise InputError(None, f"--contact {ch}", "an integer 0…1000 or none", value)
        out[ch] = units
    return out


def _parse_fault(item: str) -> tuple[str, str, float]:
    from gaafdex_core.robot.inspire import CHANNELS
    from gaafdex_core.robot.sim import ERROR_KINDS

    expected = (f"CHANNEL:KIND@SECONDS, a channel among {', '.join(CHANNELS)} and a kind "
                f"among {', '.join(ERROR_KINDS)}")
    head, _, at = item.partition("@")
    ch, _, kind = head.partition(":")
    try:
        t = float(at)
    except ValueError:
        raise InputError(None, "--fault", expected, item) from None
    if ch not in CHANNELS or kind not in ERROR_KINDS or not t >= 0:
        raise InputError(None, "--fault", expected, item)
    return ch, kind, t


def sim_contacts(args: argparse.Namespace) -> tuple[dict[str, int | None], str]:
    """The simulator's contact angles and where they came from."""
    from gaafdex_core.capture import import_capture
    from gaafdex_core.geometry import point_cloud
    from gaafdex_core.hand import load_hand
    from gaafdex_core.robot.sim import DEFAULT_CONTACT, contact_angles

    contact = dict(DEFAULT_CONTACT)
    origin = "fixed defaults"
    if args.proposal:
        src = read_grasp_file(Path(args.proposal))
        capture_dir = args.capture or src.capture_path
        if not capture_dir:
            raise InputError(args.proposal, None, "a record naming its capture, or --capture "
                             "DIR beside a proposal", "a proposal without --capture")
        capture = import_capture(Path(capture_dir))
        T_camera_hand = np.linalg.inv(capture.T_world_camera) @ src.grasp.T_world_hand
        contact = contact_angles(load_hand(), src.grasp.joints, T_camera_hand,
                                 point_cloud(capture, stride=2).points)
        origin = f"where the fingers first touch {capture_dir} at {args.proposal}'s wrist pose"
    contact.update(_parse_contacts(args.contact or []))
    return contact, origin


def cmd_hand_sim(args: argparse.Namespace) -> int:
    import threading

    from gaafdex_core.robot.sim import SimConfig, SimServer, SimulatedHand

    faults = [_parse_fault(f) for f in args.fault or []]
    contact, origin = sim_contacts(args)
    hand = SimulatedHand(SimConfig(contact=contact, stiffness_g_per_unit=args.stiffness,
                                   seed=args.seed))
    server = SimServer(hand, host=args.host, port=args.port)

    def ready(s: SimServer) -> None:
        print(json.dumps({"url": s.url, "contact": contact, "contact_from": origin}))
        print(f"simulated Inspire hand on {s.url} (Ctrl+C to stop)", flush=True)
        for ch, kind, t in faults:
            threading.Timer(t, hand.raise_error, (ch, kind)).start()

    try:
        server.serve_forever(on_ready=ready)
    except KeyboardInterrupt:
        pass
    except RuntimeError as err:
        raise InputError(None, "--port", "a free port to listen on", str(err)) from None
    return 0


def add_hand_sim_parser(hand_sub: argparse._SubParsersAction) -> None:
    """``gaafdex hand sim``."""
    sim = hand_sub.add_parser("sim", help="a simulated Inspire hand on Modbus TCP")
    sim.add_argument("--host", default="127.0.0.1", help="default 127.0.0.1 (loopback only)")
    sim.add_argument("--port", type=int, default=5020, help="default 5020 (0: any free port)")
    sim.add_argument("--proposal", metavar="P.json", help="contact angles from this proposal "
                     "or record: where each finger first touches the measured surface")
    sim.add_argument("--capture", help="the proposal's capture (a record names its own)")
    sim.add_argument("--contact", nargs="*", metavar="CH=UNITS",
                     help="contact angles by channel (0…1000, or none)")
    sim.add_argument("--stiffness", type=positive_number, default=8.0,
                     help="grams per unit (default 8)")
    sim.add_argument("--fault", nargs="*", metavar="CH:KIND@S",
                     help="raise an error bit after S seconds, e.g. index:over-current@2")
    sim.add_argument("--seed", type=int, default=0, help="the force noise's seed")
    sim.set_defaults(func=cmd_hand_sim)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The subcommands of this module."""
    ex = sub.add_parser("execute", help="send a proposal or record to the Inspire hand "
                        "(FAFM closing) and print the arm's flange target")
    ex.add_argument("grasp", help="a proposal JSON (gaafdex predict --out) or a record")
    ex.add_argument("--hand", metavar="URL",
                    help="tcp://HOST:PORT or rtu:///dev/ttyUSB0?baud=115200&id=1 "
                    "(without it: a dry run)")
    ex.add_argument("--dry-run", action="store_true", help="print the writes, send nothing")
    ex.add_argument("--config", help="execute config YAML (speeds, forces, caps, timeouts, "
                    "the flange mount)")
    ex.add_argument("--base-camera", metavar="FILE.json",
                    help="T_base_camera (4×4) when the capture's world is not the robot base")
    ex.add_argument("--timeout", type=positive_seconds, default=0.3,
                    help="seconds per Modbus request (default 0.3)")
    ex.add_argument("--out", help="also write the report JSON here")
    ex.add_argument("--json", action="store_true")
    ex.set_defaults(func=cmd_execute)
