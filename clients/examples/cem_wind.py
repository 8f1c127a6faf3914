#!/usr/bin/env python3
"""A policy learned with numpy alone: a cross-entropy search over the gains of a residual on top of
the AISMC that lowers the chain's tracking error in a gusty headwind.

The residual is linear in what the chain observes: Δu = −(K_p e + K_d ė) + K_w w, per axis x, z,
Θ1..3 (K_p, K_d) and wind component (K_w: the air's x and z velocity into u_x and u_z), 12 gains.
Each generation flies the whole population at once in `mluas.gym.SwoopVectorEnv` (one chain a
candidate, on every core), scores each by its episode's tracking reward (−100 T Σ e²), and refits a
Gaussian to the best fifth. At the end the best mean is flown against the AISMC alone on seeds it
has not seen, and the RMS tracking errors are printed.

    python clients/examples/cem_wind.py [--generations 8] [--population 32] [--duration 20]
"""

from __future__ import annotations

import argparse

import numpy as np

from mluas.gym import SwoopVectorEnv

# A 6 m/s headwind with moderate Dryden turbulence (the chain flies along +x).
WIND = """
[wind]
mean_speed = 6.0
direction = 180.0
turbulence = "moderate"
"""
E, ED, WIND_OBS = slice(16, 21), slice(21, 26), slice(48, 50)  # in the observation (mluas.gym.OBSERVATION)
SCALE = np.array([5.0, 5.0, 1.0, 1.0, 1.0])  # the corrections mode's Δu of an action of 1: N, N, N·m


def actions(gains: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Each chain's action from its candidate's 12 gains (rows) and its observation (rows)."""
    kp, kd, kw = gains[:, :5], gains[:, 5:10], gains[:, 10:]
    du = -(kp * obs[:, E] + kd * obs[:, ED])
    du[:, :2] += kw * obs[:, WIND_OBS]
    return np.clip(du / SCALE, -1.0, 1.0).astype(np.float32)


def fly(envs: SwoopVectorEnv, gains: np.ndarray, seed: int | list[int]) -> tuple[np.ndarray, np.ndarray]:
    """One episode of each chain with its gains and seed (an int: chain i seeded seed + i): its
    tracking reward and its RMS error over x, z, Θ1..3."""
    obs, _ = envs.reset(seed=seed)
    n = envs.num_envs
    tracking, squares, ticks = np.zeros(n), np.zeros(n), np.zeros(n)
    live = np.ones(n, dtype=bool)
    while live.any():
        obs, _, terminated, truncated, info = envs.step(actions(gains, obs))
        tracking += np.where(live, info["tracking"], 0.0)
        squares += np.where(live, (obs[:, E].astype(np.float64) ** 2).sum(axis=1), 0.0)
        ticks += live
        tracking -= np.where(live & terminated, 1e3, 0.0)  # a failed episode scores badly
        live &= ~(terminated | truncated)
    return tracking, np.sqrt(squares / ticks)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--generations", type=int, default=8)
    p.add_argument("--population", type=int, default=32)
    p.add_argument("--duration", type=float, default=20.0, help="each episode, s of sim time")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    rng = np.random.default_rng(a.seed)
    envs = SwoopVectorEnv(a.population, WIND, mode="corrections", duration=a.duration)
    mean = np.zeros(12)
    std = np.concatenate([np.full(5, 20.0), np.full(5, 5.0), np.full(2, 1.0)])
    elite = max(2, a.population // 5)
    for g in range(a.generations):
        candidates = mean + std * rng.standard_normal((a.population, 12))
        candidates[0] = mean  # the current mean is always scored
        # Every candidate in the same gusts: a generation's seed for all.
        score, rms = fly(envs, candidates, seed=[1000 + g] * a.population)
        best = np.argsort(score)[-elite:]
        mean, std = candidates[best].mean(axis=0), candidates[best].std(axis=0) + 0.05
        print(f"generation {g + 1}: best tracking reward {score.max():.4f}, its RMS error {rms[best[-1]]:.4f}")
    # The learned mean against the AISMC alone (zero gains), on seeds not searched on.
    test = SwoopVectorEnv(8, WIND, mode="corrections", duration=a.duration)
    _, base = fly(test, np.zeros((8, 12)), seed=9000)
    _, learned = fly(test, np.tile(mean, (8, 1)), seed=9000)
    print(f"gains: {np.array2string(mean, precision=2)}")
    print(f"RMS tracking error on 8 unseen seeds: AISMC {base.mean():.4f}, AISMC + learned residual "
          f"{learned.mean():.4f} ({100 * (learned.mean() / base.mean() - 1):+.1f} %)")


if __name__ == "__main__":
    main()
