#!/usr/bin/env python3
"""Dashboard cost benchmark: do ten open dashboards move the real-time loop?

One `mluas-server serve` in real time, measured side by side in one run: IDLE seconds with nothing
but this script's one poll a second, then the same seconds with ten dashboards open. A dashboard
costs the server what its page asks for: the page and its five files once (fetched here, with
their ETags revalidated, as a reload does), one `GET /api/v1/mission`, and one event stream at the
page's 25 Hz; the browser's own drawing runs on the viewer's machine, not the server's, so it is
left out (ten headless browsers on the server's two cores would measure the browsers). Printed per
phase: the real-time factor of each second (min and max), the overrun rate and the lateness p99.

    cargo build --release --bin mluas-server && python3 benchmarks/dashboards.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import threading
import time
import urllib.request

from load import BINARY, phase, sse_reader

DASHBOARDS = 10
RATE_HZ = 25  # the page's `state` rate (server/dashboard/app.js)
FILES = ["/", "/dashboard/app.js", "/dashboard/style.css", "/dashboard/vendor/uPlot.iife.min.js",
         "/dashboard/vendor/uPlot.min.css", "/api/v1/mission"]


def open_page(url: str) -> int:
    """Fetches what a page load fetches, then revalidates it as a reload does; the bytes received."""
    n = 0
    for path in FILES:
        with urllib.request.urlopen(url + path, timeout=5) as r:
            body, tag = r.read(), r.headers.get("etag")
        n += len(body)
        if tag:
            req = urllib.request.Request(url + path, headers={"If-None-Match": tag})
            try:
                urllib.request.urlopen(req, timeout=5)
            except urllib.error.HTTPError as e:
                assert e.code == 304, e
    return n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=int, default=30, help="seconds measured in each phase")
    args = ap.parse_args()
    proc = subprocess.Popen([str(BINARY), "serve", "--http-listen", "127.0.0.1:0", "--no-zenoh", "--no-mavlink"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = json.loads(proc.stdout.readline())["http"]
        time.sleep(2)  # past the start
        idle = phase(url, args.seconds)
        page = sum(open_page(url) for _ in range(DASHBOARDS))
        stop, counts = threading.Event(), [0] * DASHBOARDS
        for k in range(DASHBOARDS):
            threading.Thread(target=sse_reader, args=(url, stop, counts, k, RATE_HZ), daemon=True).start()
        time.sleep(1)
        events0 = sum(counts)
        open_ = phase(url, args.seconds)
        events = sum(counts) - events0
        stop.set()
        for name, p in (("idle", idle), (f"{DASHBOARDS} dashboards", open_)):
            print(f"{name}: RTF per second {p['rtf_min']:.5f}..{p['rtf_max']:.5f}, overruns {p['overruns']} of "
                  f"{p['ticks']} ticks ({100 * p['overrun_rate']:.3f} %), lateness p99 since start {p['p99_us']:.0f} us")
        print(f"{DASHBOARDS} page loads: {page / 1024:.0f} KiB; {events / args.seconds:.0f} state events/s streamed")
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    main()
