#!/usr/bin/env python3
"""Lists the four MAVs a ground station sees and prints their positions, with pymavlink.

    python3 clients/examples/pymavlink_positions.py [--connect udpin:127.0.0.1:14550] [--count 8]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--connect", default="udpin:127.0.0.1:14550", help="a pymavlink connection string")
    ap.add_argument("--count", type=int, default=8, help="positions to print")
    ap.add_argument("--timeout", type=float, default=10.0, help="s to wait for the four vehicles")
    args = ap.parse_args()
    gcs = mavutil.mavlink_connection(args.connect, source_system=255, source_component=190)
    vehicles: set[int] = set()
    while len(vehicles) < 4:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=args.timeout)
        if hb is None:
            print(f"only saw vehicles {sorted(vehicles)}")
            return 1
        vehicles.add(hb.get_srcSystem())
    print("vehicles:", " ".join(str(v) for v in sorted(vehicles)))
    for _ in range(args.count):
        m = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=args.timeout)
        if m is None:
            return 1
        print(f"MAV {m.get_srcSystem()}: lat {m.lat / 1e7:.7f} lon {m.lon / 1e7:.7f} alt {m.relative_alt / 1000:.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
