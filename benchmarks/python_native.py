#!/usr/bin/env python3
"""How fast the simulator steps from Python (issue 30): `mluas.Simulation` (the native module that
`pip install ./clients/python` builds) stepped one physics step a call, one step and its state a
call, and many steps a call (the GIL released), against the Rust core's own closed-loop step; each
the best of --repeats over a 100 s run of the paper's scenario (100,000 steps).

    pip install ./clients/python && python3 benchmarks/python_native.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import mluas


def rate(stepper, repeats: int) -> float:
    """Steps per second of wall time: the best of `repeats` whole runs."""
    best = 0.0
    for _ in range(repeats):
        sim = mluas.Simulation(duration=100.0)
        t0 = time.perf_counter()
        steps = stepper(sim)
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def one_a_call(sim) -> int:
    step = sim.step
    while step():
        pass
    return sim.steps


def one_and_state_a_call(sim) -> int:
    step, state = sim.step, sim.state
    while step():
        state()
    return sim.steps


def all_in_one_call(sim) -> int:
    return sim.step(10**9)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    for label, stepper in (("sim.step() a call", one_a_call), ("sim.step() and sim.state() a call", one_and_state_a_call),
                           ("sim.step(10**9): the whole run in one call", all_in_one_call)):
        print(f"{label}: {rate(stepper, a.repeats):,.0f} steps/s")
    t0 = time.perf_counter()
    mluas.run(duration=100.0, log_period=0.01)
    print(f"mluas.run(), 100 s sampled every 10 ms: {time.perf_counter() - t0:.3f} s")


if __name__ == "__main__":
    main()
