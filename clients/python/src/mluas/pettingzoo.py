"""The swoop as a PettingZoo parallel environment: the four MAVs are the agents, one team.

Each agent ``mav_1`` .. ``mav_4`` acts with two values in [-1, 1], its thrust and its attitude
set-point: in ``mav_corrections`` mode (default) on top of what the AISMC's allocation gives it,
in ``direct`` mode instead of it. Each observes the chain (the 54 values of `mluas.gym`'s
observation) and which agent it is (a one-hot of 4); all share the team's reward.
"""

from __future__ import annotations

import functools
import os
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from . import _native
from .gym import MAX_SEED, OBS_LEN, config_text, overlay

AGENTS = ["mav_1", "mav_2", "mav_3", "mav_4"]


class SwoopParallelEnv(ParallelEnv):
    """``SwoopParallelEnv(config=None, *, mode="mav_corrections", duration=100.0, scale=None,
    weights=None, render_mode=None)``: the arguments of `mluas.gym.SwoopEnv`; ``scale`` has the
    8 values of the mode (thrusts, then attitudes)."""

    metadata = {"name": "mluas_swoop_v0", "render_modes": ["rgb_array"], "render_fps": 50, "is_parallelizable": True}

    def __init__(
        self,
        config: str | os.PathLike[str] | None = None,
        *,
        mode: str = "mav_corrections",
        duration: float = 100.0,
        scale: list[float] | None = None,
        weights: dict[str, float] | None = None,
        render_mode: str | None = None,
    ) -> None:
        if mode not in ("mav_corrections", "direct"):
            raise ValueError(f"mode: must be mav_corrections or direct: one MAV an agent (got {mode!r})")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: must be None or rgb_array (got {render_mode!r})")
        self._task = _native.SwoopTask(config_text(config), mode=mode, duration=duration, scale=scale, weights=weights)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._np_random, _ = seeding.np_random(None)
        self._identity = np.eye(len(AGENTS), dtype=np.float32)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (OBS_LEN + len(AGENTS),), np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _observe(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: np.concatenate([obs, self._identity[i]]) for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        """A new episode from rest, as `mluas.gym.SwoopEnv.reset` starts one (an option it does
        not know is ignored with a warning, as PettingZoo's API test expects)."""
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        episode = seed if seed is not None else int(self._np_random.integers(MAX_SEED))
        obs = self._task.reset(episode, overlay(options, strict=False))
        self.agents = list(self.possible_agents)
        return self._observe(obs), {a: {"seed": episode} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        """One control tick with every live agent's action (thrust, attitude)."""
        joint = np.zeros(8)
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise ValueError(f"actions.{agent}: missing (every agent acts each step)")
            a = np.asarray(actions[agent], dtype=np.float64)
            if a.shape != (2,):
                raise ValueError(f"actions.{agent}: must have shape (2,) (got {a.shape})")
            if not np.isfinite(a).all():
                raise ValueError(f"actions.{agent}: must be finite (got {a.tolist()})")
            joint[i], joint[4 + i] = a
        obs, reward, terminated, truncated, info = self._task.step(joint)
        agents = self.agents
        if terminated or truncated:
            self.agents = []
        return (
            self._observe(obs),
            {a: reward for a in agents},
            {a: terminated for a in agents},
            {a: truncated for a in agents},
            {a: info for a in agents},
        )

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._task.render(640, 360)

    def close(self) -> None:
        pass


def parallel_env(**kwargs: Any) -> SwoopParallelEnv:
    """PettingZoo's usual constructor name."""
    return SwoopParallelEnv(**kwargs)
