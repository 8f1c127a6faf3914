#!/usr/bin/env python3
"""How fast the swoop steps as a learning environment (issue 30), and beside it, in the same run,
RotorPy's own quadrotor environment on the same machine:

- `mluas/Swoop-v0` from `gymnasium.make` (its wrappers) and bare `mluas.gym.SwoopEnv`, stepped
  from a Python loop, one control tick (1 ms) a step, --steps steps from one reset;
- `mluas.gym.SwoopVectorEnv` of --envs chains on 1 thread and on 2, --repeats windows of
  --seconds each, the two interleaved (so a slow spell of the machine falls on both), their
  medians and the scaling from 1 to 2;
- with --rotorpy, RotorPy's `QuadrotorEnv` single and batched to --envs (benchmarks/rotorpy_env.py),
  in the venv of benchmarks/requirements-rotorpy.txt, which it makes at target/rotorpy-venv when
  missing (PyPI's torch with its CUDA packages, about 6 GB).

    pip install ./clients/python gymnasium && python3 benchmarks/learning.py [--rotorpy]
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import mluas.gym

ROOT = Path(__file__).resolve().parent.parent
REQUIREMENTS = ROOT / "benchmarks" / "requirements-rotorpy.txt"


def one_env(env: gym.Env, steps: int) -> float:
    """Steps per second of one environment stepped `steps` times from a Python loop."""
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, np.float32)
    step = env.step
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def window(envs: mluas.gym.SwoopVectorEnv, seconds: float) -> float:
    """Env-steps per second of `envs` stepped for `seconds`."""
    actions = np.zeros((envs.num_envs, envs.single_action_space.shape[0]), np.float32)
    calls, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        envs.step(actions)
        calls += 1
    return envs.num_envs * calls / elapsed


def vector(num_envs: int, seconds: float, repeats: int) -> dict[int, list[float]]:
    """Each thread count's env-steps per second in `repeats` windows, the counts interleaved."""
    batches = {threads: mluas.gym.SwoopVectorEnv(num_envs, threads=threads) for threads in (1, 2)}
    for envs in batches.values():
        envs.reset(seed=0)
        window(envs, 0.1)
    rates: dict[int, list[float]] = {threads: [] for threads in batches}
    for _ in range(repeats):
        for threads, envs in batches.items():
            rates[threads].append(window(envs, seconds))
    return rates


def rotorpy_python(venv: Path) -> Path:
    """The rotorpy venv's Python, made from the pinned requirements when missing or stale."""
    python, stamp = venv / "bin" / "python", venv / ".requirements.sha256"
    want = hashlib.sha256(REQUIREMENTS.read_bytes()).hexdigest()
    if not python.exists() or not stamp.exists() or stamp.read_text().strip() != want:
        print(f"making {venv} from {REQUIREMENTS.relative_to(ROOT)} (about 6 GB) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-r",
                        str(REQUIREMENTS)], check=True)
        stamp.write_text(want)
    return python


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--rotorpy", action="store_true", help="RotorPy's QuadrotorEnv beside ours")
    p.add_argument("--rotorpy-venv", type=Path, default=ROOT / "target" / "rotorpy-venv")
    a = p.parse_args()
    made = gym.make("mluas/Swoop-v0")
    print(f"mluas/Swoop-v0 from gymnasium.make, one env: {one_env(made, a.steps):,.0f} steps/s", flush=True)
    bare = mluas.gym.SwoopEnv()
    print(f"mluas.gym.SwoopEnv, one env: {one_env(bare, a.steps):,.0f} steps/s", flush=True)
    medians = {}
    for threads, rates in vector(a.envs, a.seconds, a.repeats).items():
        medians[threads] = float(np.median(rates))
        print(f"mluas.gym.SwoopVectorEnv, {a.envs} envs on {threads} thread{'s' * (threads > 1)}: "
              f"{medians[threads]:,.0f} env-steps/s (median of {a.repeats}, {min(rates):,.0f}..{max(rates):,.0f})",
              flush=True)
    print(f"scaling from 1 to 2 threads: {medians[2] / medians[1]:.2f}x (each step 1 ms of sim time)", flush=True)
    if a.rotorpy:
        python = rotorpy_python(a.rotorpy_venv)
        script = ROOT / "benchmarks" / "rotorpy_env.py"
        subprocess.run([str(python), str(script), "--envs", "1", str(a.envs), "--seconds", str(2 * a.seconds)],
                       check=True)


if __name__ == "__main__":
    main()
