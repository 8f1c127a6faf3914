#!/usr/bin/env python3
"""Lockstep profile: where one exchange's instructions go, on the server and in the controller,
counted by callgrind (exact and repeatable, whatever else the machine does; user space only: the
kernel's share of a send, a receive and a wake-up is not in it, and is what the wall-clock figures
of benchmarks/lockstep.py add on top).

The server (`serve --controller external --free-running`, UDP lockstep only) and the Rust UDP PD
controller (server/examples/lockstep_udp_pd.rs, in --encoding: JSON or the binary layout) both run
under callgrind. After a warm-up both
profiles are zeroed, the pair runs for --seconds, and both are dumped; the exchanges in that window
are the calls of the UDP transport's request sink counted in the server's profile. Printed: the
instructions per exchange of each process, and the functions that take the most of them
(inclusive: a function's own and its callees'), per exchange. Then the Python controller's share
(clients/examples/udp_pd_controller.py), timed with timeit on requests the server sent: reading
one (JSON, binary), the PD law, and writing the answer (JSON, binary).

    cargo build --release --bin mluas-server --examples
    python3 benchmarks/lockstep_profile.py [--seconds 20] [--top 25] [--encoding json|binary]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))
CONTROLLER = BIN.parent / "examples" / "lockstep_udp_pd"
# The UDP transport's request sink: called once per request the loop sends.
SINK = re.compile(r"lockstep_udp::Sink as .*RequestSink>::send")


def callgrind(out: Path, *cmd: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--dump-instr=no",
                             *cmd], **kw)


def control(pid: int, what: str) -> None:
    subprocess.run(["callgrind_control", what, str(pid)], check=True, capture_output=True, timeout=120)


def dumped(out: Path) -> Path:
    """The profile dumped by `callgrind_control --dump` (the file named `out` is the final one)."""
    parts = sorted(out.parent.glob(out.name + ".*"), key=lambda p: p.stat().st_mtime)
    if not parts:
        raise SystemExit(f"no dump of {out}")
    return parts[-1]


def calls_of(profile: Path, pattern: re.Pattern) -> int:
    """Calls, in the profile, of the functions whose name matches `pattern` (from its `cfn=` and
    `calls=` lines; callgrind names a function once, as `(id) name`, then by `(id)` alone)."""
    names: dict[str, str] = {}
    total, target = 0, None
    for line in profile.read_text(errors="replace").splitlines():
        m = re.match(r"c?fn=\((\d+)\)(?: (.*))?$", line)
        if m:
            if m.group(2) is not None:
                names[m.group(1)] = m.group(2)
            target = names.get(m.group(1), "") if line.startswith("cfn=") else None
            continue
        if line.startswith("calls=") and target is not None and pattern.search(target):
            total += int(line.split("=", 1)[1].split()[0])
    return total


def inclusive(profile: Path) -> tuple[int, list[tuple[int, str]]]:
    """The profile's total instructions and every function's inclusive count, largest first."""
    text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(profile)],
                          check=True, capture_output=True, text=True).stdout
    total = int(re.search(r"^([\d,]+) .*PROGRAM TOTALS", text, re.M).group(1).replace(",", ""))
    rows = []
    for line in text.splitlines():
        m = re.match(r"^\s*([\d,]+) \([^)]*\)\s+\S*?:(.*?)(?: \[[^]]*\])?$", line) or \
            re.match(r"^\s*([\d,]+)\s+\S*?:(.*?)(?: \[[^]]*\])?$", line)
        if m:
            rows.append((int(m.group(1).replace(",", "")), m.group(2).strip()))
    return total, rows


def short(name: str, width: int = 110) -> str:
    name = re.sub(r"::h[0-9a-f]{16}$", "", name)
    return name if len(name) <= width else name[: width - 1] + "…"


def report(title: str, profile: Path, exchanges: int, top: int) -> None:
    total, rows = inclusive(profile)
    print(f"{title}: {total / exchanges:,.0f} instructions per exchange ({total:,} for {exchanges:,})")
    for n, name in rows[:top]:
        print(f"  {n / exchanges:>9,.0f}  {short(name)}")


def python_costs() -> None:
    """The Python controller's work per exchange, µs (timeit, best of 5), on a request the server sent."""
    sys.path.insert(0, str(ROOT / "clients" / "examples"))
    import lockstep_binary
    from pd_law import pd_law

    srv = subprocess.Popen([str(BIN), "serve", "--http-listen", "127.0.0.1:0", "--no-zenoh", "--no-mavlink",
                            "--lockstep-udp-listen", "127.0.0.1:0", "--controller", "external", "--free-running"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        host, port = json.loads(srv.stdout.readline())["lockstep_udp"].removeprefix("udp://").rsplit(":", 1)
        got = {}
        for hello in (json.dumps({"seq": 0, "u": [0.0] * 5, "controller": "profile"}).encode(),
                      lockstep_binary.write_command(0, [0.0] * 5, "profile")):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.settimeout(5)
                s.sendto(hello, (host, int(port)))
                data = s.recv(65536)
                got[lockstep_binary.is_binary(data)] = data
    finally:
        srv.kill()
        srv.wait()
    text, raw = got[False], got[True]
    req = json.loads(text)
    u = pd_law(req)
    costs = {
        f"json.loads of the request ({len(text)} B)": lambda: json.loads(text),
        f"lockstep_binary.read_request of the request ({len(raw)} B)": lambda: lockstep_binary.read_request(raw),
        "pd_law (clients/examples/pd_law.py)": lambda: pd_law(req),
        "json.dumps of the answer, encoded": lambda: json.dumps({"seq": 1, "u": u, "controller": "profile"}).encode(),
        "lockstep_binary.write_command of the answer": lambda: lockstep_binary.write_command(1, u, "profile"),
    }
    print("Python controller, per exchange (timeit, best of 5):")
    for what, f in costs.items():
        n = 20_000
        best = min(timeit.repeat(f, number=n, repeat=5)) / n
        print(f"  {best * 1e6:>7.1f} us  {what}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--encoding", choices=("json", "binary"), default="binary")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        srv_out, ctl_out = Path(tmp) / "server.out", Path(tmp) / "controller.out"
        srv = callgrind(srv_out, str(BIN), "serve", "--http-listen", "127.0.0.1:0", "--no-zenoh", "--no-mavlink",
                        "--lockstep-udp-listen", "127.0.0.1:0", "--controller", "external", "--free-running",
                        "--duration", "100000", stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        ready = json.loads(srv.stdout.readline())
        udp = ready["lockstep_udp"].removeprefix("udp://")
        ctl = callgrind(ctl_out, str(CONTROLLER), udp, "100000", a.encoding, stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL)
        try:
            time.sleep(10)  # both started and exchanging
            for p in (srv, ctl):
                control(p.pid, "--zero")
            time.sleep(a.seconds)
            for p in (srv, ctl):
                control(p.pid, "--dump")
        finally:
            ctl.kill()
            srv.kill()
            ctl.wait()
            srv.wait()
        server, controller = dumped(srv_out), dumped(ctl_out)
        exchanges = calls_of(server, SINK)
        if exchanges == 0:
            raise SystemExit("no exchange in the window")
        print(f"{exchanges} exchanges in {a.seconds:.0f} s under callgrind, {a.encoding}")
        report("server (mluas-server serve, every thread)", server, exchanges, a.top)
        report("controller (examples/lockstep_udp_pd)", controller, exchanges, a.top)
    python_costs()


if __name__ == "__main__":
    main()
