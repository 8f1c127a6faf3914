"""The `mluas` console script: the client's calls from a shell.

    mluas state                          # the state snapshot, as JSON
    mluas mission --object 12.5,0.5 --speed 0.25 --altitude 7 --wait
    mluas pause | resume | reset | step N
    mluas events [--rate HZ] [--count N]
    mluas campaign --config campaign.toml --out DIR [--ray [ADDRESS]] [--shards N]

`--url` (or `MLUAS_URL`) is the server, `--token` (or `MLUAS_API_TOKEN`) its bearer token. A refused
request prints the server's problem on stderr and exits 2; a wait that times out exits 3; a run that
ends with anything but `completed` exits 1.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from .client import Client, ProblemError, WaitTimeout


def _pair(text: str) -> tuple[float, float]:
    try:
        x, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Z in metres (got {text!r})") from None
    return x, z


def parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(prog="mluas", description="Script missions on a mluas-server.")
    p.add_argument("--url", default=os.environ.get("MLUAS_URL", "http://127.0.0.1:8080"))
    p.add_argument("--token", default=os.environ.get("MLUAS_API_TOKEN"))
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("state", help="print the state snapshot")
    m = sub.add_parser("mission", help="send a mission (missing fields keep the active values)")
    m.add_argument("--object", type=_pair, metavar="X,Z", help="object location x_o,z_o, m")
    m.add_argument("--speed", type=float, help="cruise speed v_h, m/s")
    m.add_argument("--altitude", type=float, help="cruise altitude A_z, m")
    m.add_argument("--wait", action="store_true", help="wait for the end of the run, print picks and status")
    m.add_argument("--timeout", type=float, default=300.0, help="how long --wait waits, s")
    for name in ("pause", "resume", "reset"):
        sub.add_parser(name, help=f"{name} the run")
    s = sub.add_parser("step", help="take N physics steps while paused")
    s.add_argument("steps", type=int, nargs="?", default=1)
    e = sub.add_parser("events", help="print server-sent events as JSON lines")
    e.add_argument("--rate", type=float, default=0.0, help="state events per second")
    e.add_argument("--count", type=int, help="stop after this many events")
    c = sub.add_parser("campaign", help="run a campaign's shards as Ray tasks and merge them")
    c.add_argument("--config", required=True, help="the campaign file")
    c.add_argument("--out", required=True, help="where the merged campaign goes")
    c.add_argument("--ray", nargs="?", const="", metavar="ADDRESS",
                   help="run on Ray: a cluster's address, or none for a local instance")
    c.add_argument("--shards", type=int, help="how many shards (default: one per CPU of the cluster)")
    c.add_argument("--jobs-per-shard", type=int, default=1, help="threads (and Ray CPUs) per shard")
    c.add_argument("--binary", help="the mluas-server to run (default: MLUAS_SERVER, or PATH)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Runs the command line; returns the exit status."""
    args = parser().parse_args(argv)
    if args.command == "campaign":
        return _campaign(args)
    with Client(args.url, token=args.token) as sim:
        try:
            return _run(sim, args)
        except ProblemError as e:
            print(json.dumps(e.problem), file=sys.stderr)
            return 2
        except WaitTimeout as e:
            print(e, file=sys.stderr)
            return 3


def _campaign(args: argparse.Namespace) -> int:
    from . import campaign

    if args.ray is None:
        # No Ray: the binary alone, on this machine's cores.
        cmd = [campaign.binary(args.binary), "campaign", "--config", args.config, "--out", args.out]
        return subprocess.run(cmd).returncode
    print(campaign.run_on_ray(args.config, args.out, address=args.ray or None, shards=args.shards,
                              jobs_per_shard=args.jobs_per_shard, server=args.binary))
    return 0


def _run(sim: Client, args: argparse.Namespace) -> int:
    if args.command == "state":
        print(json.dumps(sim.state()))
    elif args.command == "mission":
        print(json.dumps(sim.send_mission(args.object, args.speed, args.altitude)))
        if args.wait:
            run = sim.state()["run"]
            end = sim.wait_until(lambda s: s["run"] != run or s["mode"] == "ended", args.timeout, "the end of the run")
            picks = sum(p["attached"] for p in end["payloads"])
            status = (end["exit_status"] or {}).get("status")  # None: the run was reset meanwhile
            print(json.dumps({"exit_status": status, "picks": picks, "sim_time": end["sim_time"]}))
            return 0 if status == "completed" else 1
    elif args.command in ("pause", "resume", "reset"):
        print(json.dumps(getattr(sim, args.command)()))
    elif args.command == "step":
        print(json.dumps(sim.step(args.steps)))
    elif args.command == "events":
        for k, ev in enumerate(sim.events(rate=args.rate)):
            print(json.dumps({"event": ev.name, "data": ev.data}), flush=True)
            if args.count is not None and k + 1 >= args.count:
                break
    return 0


if __name__ == "__main__":
    sys.exit(main())
