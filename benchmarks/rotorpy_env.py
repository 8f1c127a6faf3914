#!/usr/bin/env python3
"""RotorPy's own quadrotor environment (PyPI `rotorpy`, `rotorpy.learning.quadrotor_environments.
QuadrotorEnv`, batched in torch on the CPU) stepped from a Python loop, single and batched: the
comparison benchmarks/learning.py runs beside mluas's, in the venv of
benchmarks/requirements-rotorpy.txt. Set up as RotorPy's docstring sets it: hover initial states,
motor-speed commands, its default 100 Hz simulation rate and 10 s episodes (it resets them itself),
no wind; zero actions.

    <rotorpy venv>/bin/python benchmarks/rotorpy_env.py --envs 1 1024 --seconds 5

Prints one line a batch size: `rotorpy QuadrotorEnv, N envs: S env-steps/s (each 10 ms of sim time)`.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import torch

from rotorpy.learning.quadrotor_environments import QuadrotorEnv
from rotorpy.vehicles.crazyflie_params import quad_params


def make(num_envs: int) -> QuadrotorEnv:
    init_rotor_speed = 1788.53  # RotorPy's example hover speed for the Crazyflie, rad/s
    states = {
        "x": torch.zeros(num_envs, 3).double(),
        "v": torch.zeros(num_envs, 3).double(),
        "q": torch.tensor([0, 0, 0, 1]).repeat(num_envs, 1).double(),
        "w": torch.zeros(num_envs, 3).double(),
        "wind": torch.zeros(num_envs, 3).double(),
        "rotor_speeds": torch.tensor([init_rotor_speed] * 4).repeat(num_envs, 1).double(),
    }
    return QuadrotorEnv(num_envs, initial_states=states, control_mode="cmd_motor_speeds", quad_params=quad_params,
                        max_time=10, reset_options={"initial_states": "deterministic", "pos_bound": 0, "vel_bound": 0,
                                                     "params": "fixed"})


def rate(num_envs: int, seconds: float) -> tuple[float, float]:
    env = make(num_envs)
    env.reset(seed=0)
    action = np.zeros((num_envs, 4), dtype=np.float32)
    for _ in range(10):
        env.step(action)
    steps, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        env.step(action)
        steps += 1
    return num_envs * steps / elapsed, env.t_step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, nargs="+", default=[1, 1024])
    p.add_argument("--seconds", type=float, default=5.0)
    a = p.parse_args()
    warnings.simplefilter("ignore")
    for n in a.envs:
        r, dt = rate(n, a.seconds)
        print(f"rotorpy QuadrotorEnv, {n} envs: {r:,.0f} env-steps/s (each {dt * 1e3:.0f} ms of sim time), "
              f"torch {torch.__version__} on {torch.get_num_threads()} threads", flush=True)


if __name__ == "__main__":
    main()
