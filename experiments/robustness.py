#!/usr/bin/env python3
"""The robustness table: the AISMC against PD on the paper scenario under wind, gusts and faults.

Each case is a scenario file in `inputs/robustness/` (the paper scenario plus its `[wind]` and
`[[faults]]`), run headless by `mluas-server run` once per controller; the table reads each run's
`summary.json`. Deterministic: the same binary and files give the same table.

    cargo build --release --bin mluas-server && python3 experiments/robustness.py [--out docs/robustness.md]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import subprocess
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
BINARY = ROOT / "target" / "release" / "mluas-server"
CASES = [
    ("calm", "still air (drag only)"),
    ("wind_2ms", "steady headwind 2 m/s"),
    ("wind_5ms", "steady headwind 5 m/s"),
    ("turbulence_moderate", "moderate Dryden turbulence"),
    ("gust_at_pick", "1 − cos gust at the pick (4 m/s head, 2 m/s down)"),
    ("end_mav_half_thrust", "MAV 4 thrust × 0.5 from 52 s"),
    ("end_mav_dead", "MAV 4 motor dead from 52 s"),
    ("heavy_objects", "objects 50 % heavier than nominal"),
    ("position_dropout", "position dropout 48.5–50.5 s"),
]
CONTROLLERS = ["aismc", "pd"]


def run(case: str, controller: str, out: pathlib.Path) -> dict:
    config = ROOT / "inputs" / "robustness" / f"{case}.toml"
    subprocess.run(
        [str(BINARY), "run", "--config", str(config), "--controller", controller, "--out", str(out), "--no-plots"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return json.loads((out / "summary.json").read_text())


def exit_text(status: dict) -> str:
    name = status["status"]
    if name == "completed":
        return "completed"
    detail = status.get("reason") or status.get("body") or (f"MAV {status['mav']}" if "mav" in status else "")
    return f"**{name}** at {status['t']:.1f} s ({detail})".replace("|", "\\|")


def row(case: str, label: str, controller: str, s: dict) -> str:
    picks = len(s["picks"])
    swing = max(s["max_payload_swing"])
    return (
        f"| {label} | {controller.upper()} | {exit_text(s['exit_status'])} | {picks}/3 | "
        f"{s['max_z_error_after_first_pick']:.3f} | {math.degrees(swing):.1f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "robustness.md")
    args = parser.parse_args()
    rows = []
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for case, label in CASES:
            for controller in CONTROLLERS:
                s = run(case, controller, pathlib.Path(tmp) / case / controller)
                results[(case, controller)] = s
                rows.append(row(case, label, controller, s))
    table = "\n".join(
        [
            "| case | controller | exit | picks | max \\|e_z\\| after 1st pick (m) | max payload swing (deg) |",
            "|---|---|---|---|---|---|",
            *rows,
        ]
    )
    text = args.out.read_text() if args.out.exists() else ""
    start, end = "<!-- robustness table: begin -->", "<!-- robustness table: end -->"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        _, tail = rest.split(end, 1)
        text = f"{head}{start}\n{table}\n{end}{tail}"
    else:
        text = f"{start}\n{table}\n{end}\n"
    args.out.write_text(text)
    print(table)


if __name__ == "__main__":
    main()
