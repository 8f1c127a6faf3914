#!/usr/bin/env python3
"""Prints the four MAV telemetry streams of a chain over Zenoh (`mluas/v1/{chain}/mav/{i}/telemetry`),
one line per sample.

    python3 clients/examples/zenoh_subscriber.py [--connect tcp/127.0.0.1:7447] [--chain default] [--count 20]
"""

from __future__ import annotations

import argparse
import json
import queue

import zenoh


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the server's (or a router's) endpoint")
    ap.add_argument("--chain", default="default")
    ap.add_argument("--count", type=int, default=20, help="samples to print")
    args = ap.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    samples: queue.Queue = queue.Queue()
    with zenoh.open(conf) as session:
        session.declare_subscriber(f"mluas/v1/{args.chain}/mav/*/telemetry", lambda s: samples.put(s))
        for _ in range(args.count):
            s = samples.get(timeout=10)
            t = json.loads(s.payload.to_bytes())
            print(f"{s.key_expr}  t={t['sim_time']:.2f}  x={t['position']['x']:.3f} z={t['position']['z']:.3f}"
                  f"  thrust={t['thrust']:.2f} N", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
