#!/usr/bin/env python3
"""A mission script with the Python client (`pip install ./clients/python`): send the chain to an
object, report each phase and pick as it happens, and print how the run ended.

    python3 clients/examples/mission.py [--url http://127.0.0.1:8080] [--object 12.5,0.5]
"""

from __future__ import annotations

import argparse

from mluas import Client


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", default="http://127.0.0.1:8080")
    ap.add_argument("--object", default="12.5,0.5", help="x_o,z_o, m")
    ap.add_argument("--speed", type=float, default=0.25, help="cruise speed v_h, m/s")
    ap.add_argument("--altitude", type=float, default=7.0, help="cruise altitude A_z, m")
    args = ap.parse_args()
    x, z = (float(v) for v in args.object.split(","))
    with Client(args.url) as sim:
        active = sim.send_mission(object=(x, z), cruise_speed=args.speed, altitude=args.altitude)
        print(f"mission: object at x={x} z={z}, swoop from t={active['swoop_start']:.1f} s")
        for ev in sim.events(timeout=600):
            if ev.name == "phase_change":
                print(f"t={ev.data['t']:6.2f} s  phase {ev.data['to']}")
            elif ev.name in ("pick", "miss"):
                print(f"t={ev.data['t']:6.2f} s  {ev.name} hook {ev.data['hook']}")
            elif ev.name == "exit":
                print(f"run {ev.data['status']['status']}")
                return 0 if ev.data["status"]["status"] == "completed" else 1
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
