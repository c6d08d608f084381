"""Benchmark: the Inspire hand's Modbus link and FAFM closing, on the simulated hand.

``python benchmarks/hand.py [--repeats 500] [--seconds 2]`` serves the simulated hand on a
loopback TCP port (pymodbus's own server, in this process's background thread, as
``gaafdex hand sim`` does) and measures:

1. the round trip of one write + read back (ANGLE_SET written, then read): median and p95;
2. the rate at which the whole state (angles, forces, errors, status, temperatures: one
   78-register read) can be sampled, and the rate FAFM achieves at its 100 Hz target;
3. for each of the 14 gestures, the time to a stable grasp (pre-shape + close) with every
   finger meeting the object 60 units before its gesture angle (the functional finger 10
   units past it, where the wrist solve put its tip on the surface), at the default
   execute config (speed 400, close rate 300 units/s).

Prints the tables (Markdown). Loopback only: a real RS-485 link at 115200 baud adds about
15 ms per 78-register read (≈ 165 bytes on the wire), which caps sampling near 60 Hz.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from gaafdex_core.hand import controller_units, default_gestures, load_hand
from gaafdex_core.robot.fafm import FINGER_CHANNEL, ExecuteConfig, fafm_grasp
from gaafdex_core.robot.inspire import BENDING, InspireClient
from gaafdex_core.robot.sim import SimConfig, SimServer, SimulatedHand


def _units(joints: dict[str, float]) -> dict[str, int]:
    return controller_units(load_hand(), joints)


def latency(url: str, repeats: int) -> list[float]:
    """Seconds per write + read back."""
    out = []
    with InspireClient(url) as hand:
        for i in range(repeats):
            t = time.perf_counter()
            hand.set_angles({"middle": 900 + i % 50})
            hand.read_set_points()["angle"]["middle"]
            out.append(time.perf_counter() - t)
    return out


def sampling_rate(url: str, seconds: float) -> float:
    """Full-state reads per second, back to back."""
    with InspireClient(url) as hand:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            hand.read_state()
            n += 1
        return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    with SimServer(port=0) as server:
        lat = np.array(latency(server.url, args.repeats)) * 1000
        rate = sampling_rate(server.url, args.seconds)
    print("| measure (loopback TCP, simulated hand) | value |\n|---|---|")
    print(f"| write + read back, median | {np.median(lat):.2f} ms |")
    print(f"| write + read back, p95 | {np.percentile(lat, 95):.2f} ms |")
    print(f"| full-state reads, back to back | {rate:.0f} Hz |")
    cfg = ExecuteConfig()
    print("\n| gesture | functional | pre-shape s | close s | stable after s | FAFM rate Hz "
          "| result |\n|---|---|---|---|---|---|---|")
    times = []
    for g in default_gestures().values():
        units = _units(g.joints)
        contact: dict[str, int | None] = {ch: min(1000, units[ch] + 60) for ch in BENDING}
        func = FINGER_CHANNEL[g.functional_finger]
        contact[func] = max(0, units[func] - 10)
        with SimServer(SimulatedHand(SimConfig(contact=contact)), port=0) as server, \
                InspireClient(server.url) as hand:
            out = fafm_grasp(hand, units, g.functional_finger, cfg)
        if out.time_to_stable_s is not None:
            times.append(out.time_to_stable_s)
        stable = "–" if out.time_to_stable_s is None else f"{out.time_to_stable_s:.2f}"
        print(f"| {g.id} {g.name} | {g.functional_finger} | {out.preshape_s:.2f} | "
              f"{out.close_s:.2f} | {stable} | {out.sample_hz:.0f} | {out.result} |")
    if times:
        print(f"\nmedian time to a stable grasp: {statistics.median(times):.2f} s "
              f"({len(times)}/14 stable)")


if __name__ == "__main__":
    main()
