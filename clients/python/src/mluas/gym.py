"""The swoop as Gymnasium environments: ``mluas/Swoop-v0``, one chain, and its vector form, N chains
stepped together in Rust on threads.

``import mluas.gym`` registers ``mluas/Swoop-v0``::

    import gymnasium as gym
    import mluas.gym  # noqa: F401

    env = gym.make("mluas/Swoop-v0", mode="corrections")
    envs = gym.make_vec("mluas/Swoop-v0", num_envs=1024, vectorization_mode="vector_entry_point")

One step is one control tick (``control_period`` of the config, 1 ms by default). The observation,
the actions' modes and the reward are the docs' *Gymnasium* page; `OBSERVATION` names the parts.
"""

from __future__ import annotations

import json
import os
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _native

#: The observation's parts in order, each a name and its length (54 in all).
OBSERVATION: list[tuple[str, int]] = list(_native.OBSERVATION)
OBS_LEN = sum(n for _, n in OBSERVATION)

#: Options of ``reset(options=...)`` besides ``config``: where each goes in the config file.
SHORTHANDS: dict[str, tuple[str, ...]] = {
    "wind": ("wind",),
    "faults": ("faults",),
    "tracker": ("tracker",),
    "object_masses": ("mission", "object_masses"),
    "object_motions": ("mission", "object_motions"),
}

#: The largest seed an episode takes (2^53 - 1: every JSON reader reads it exactly).
MAX_SEED = 2**53 - 1


def config_text(config: str | os.PathLike[str] | None) -> str | None:
    """A config as its TOML text: a path (``pathlib.Path``) is read, a string is the text itself."""
    if isinstance(config, os.PathLike):
        with open(config, encoding="utf-8") as f:
            return f.read()
    return config


def overlay(options: dict[str, Any] | None, *, strict: bool = True) -> str | None:
    """``reset``'s options as the JSON overlay of the config the native task merges and validates:
    ``config`` (a dict of the config file's tables and keys) and the shorthands of `SHORTHANDS`.
    Another key is refused, or with ``strict=False`` ignored with a warning."""
    if not options:
        return None
    out: dict[str, Any] = {}
    for key, value in options.items():
        if key == "config":
            if not isinstance(value, dict):
                raise ValueError("options.config: must be a dict of the config file's tables and keys")
            _merge(out, value)
        elif key in SHORTHANDS:
            *tables, name = SHORTHANDS[key]
            node = out
            for t in tables:
                node = node.setdefault(t, {})
            node[name] = value
        else:
            message = f"options.{key}: is not an option ({', '.join(['config', *SHORTHANDS])})"
            if strict:
                raise ValueError(message)
            warnings.warn(f"{message}: ignored", stacklevel=3)
    try:
        return json.dumps(out, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"options: must hold finite numbers, strings, lists and dicts ({e})") from None


def _merge(into: dict[str, Any], other: dict[str, Any]) -> None:
    for k, v in other.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        else:
            into[k] = v


def _observation_space() -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, (OBS_LEN,), np.float32)


class SwoopEnv(gym.Env):
    """One chain flying the swoop (``mluas/Swoop-v0``).

    ``SwoopEnv(config=None, *, mode="corrections", duration=100.0, scale=None, weights=None,
    render_mode=None, width=640, height=360)``: ``config`` is a server's configuration file (TOML
    text, or a ``pathlib.Path``; none: the paper's scenario); ``mode`` is ``corrections`` (Δu on
    top of the AISMC, 5 values), ``direct`` (each MAV's thrust and attitude set-point, 8) or
    ``mav_corrections`` (Δf_i and Δθ_i^d on top of the AISMC's allocation, 8); actions are in
    [-1, 1] (clipped) times ``scale``; ``weights`` sets the reward's terms (``tracking``,
    ``picks``, ``effort``, ``failure``); an episode is ``duration`` s of sim time.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        config: str | os.PathLike[str] | None = None,
        *,
        mode: str = "corrections",
        duration: float = 100.0,
        scale: list[float] | None = None,
        weights: dict[str, float] | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 360,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: must be None or rgb_array (got {render_mode!r})")
        self._task = _native.SwoopTask(
            config_text(config), mode=mode, duration=duration, scale=scale, weights=weights
        )
        self.mode = mode
        self.period = self._task.period
        self.render_mode = render_mode
        self._size = (width, height)
        self.observation_space = _observation_space()
        self.action_space = spaces.Box(-1.0, 1.0, (self._task.action_len,), np.float32)
        self.metadata = {**self.metadata, "render_fps": min(50, round(1.0 / self.period))}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A new episode from rest. ``seed`` seeds its noise, wind and tracker (as ``mluas-server
        run --seed``); without one, a seed is drawn from the environment's generator. ``options``
        changes this episode's config: ``wind``, ``faults``, ``tracker``, ``object_masses``,
        ``object_motions`` or any ``config`` keys. The info gives the episode's ``seed``."""
        super().reset(seed=seed)
        episode = seed if seed is not None else int(self.np_random.integers(MAX_SEED))
        obs = self._task.reset(episode, overlay(options))
        return obs, {"seed": episode}

    def step(self, action):
        """One control tick: ``(obs, reward, terminated, truncated, info)``; ``info`` has the
        reward's terms, ``picked``, ``t``, ``phase`` and, at the end, ``exit``."""
        return self._task.step(action)

    def render(self):
        """The side view as an RGB array (``height`` × ``width`` × 3), in ``rgb_array`` mode."""
        if self.render_mode != "rgb_array":
            return None
        return self._task.render(*self._size)

    def state(self) -> dict[str, Any]:
        """The whole state now, as `mluas.Simulation.state` gives it."""
        return self._task.state()


class SwoopVectorEnv(VectorEnv):
    """N chains flying the swoop together, stepped in Rust on ``threads`` threads (none: one per
    core), with Gymnasium's next-step autoreset: a chain whose episode ended is reset by the next
    ``step``, which ignores its action and gives its first observation (reward 0).

    ``SwoopVectorEnv(num_envs, config=None, *, mode="corrections", duration=100.0, scale=None,
    weights=None, threads=None)``; ``info`` holds each term of the reward and ``picked`` as arrays.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        config: str | os.PathLike[str] | None = None,
        *,
        mode: str = "corrections",
        duration: float = 100.0,
        scale: list[float] | None = None,
        weights: dict[str, float] | None = None,
        threads: int | None = None,
    ) -> None:
        self._batch = _native.SwoopBatch(
            num_envs, config_text(config), mode=mode, duration=duration, scale=scale, weights=weights, threads=threads
        )
        self.num_envs = num_envs
        self.threads = self._batch.threads
        self.single_observation_space = _observation_space()
        self.single_action_space = spaces.Box(-1.0, 1.0, (self._batch.action_len,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Every chain's new episode: chain i seeded ``seed + i`` (or ``seed[i]``; none: drawn),
        its later episodes seeded from it. ``options`` as `SwoopEnv.reset`'s, for every chain."""
        if isinstance(seed, (list, tuple, np.ndarray)):
            seeds = [int(s) for s in seed]
            super().reset(seed=None)
        else:
            super().reset(seed=seed)
            if seed is None:
                seeds = [int(s) for s in self.np_random.integers(MAX_SEED, size=self.num_envs)]
            else:
                seeds = [int(seed) + i for i in range(self.num_envs)]
        obs = self._batch.reset(seeds, overlay(options))
        return obs, {"seed": np.asarray(seeds, dtype=np.int64)}

    def step(self, actions):
        return self._batch.step(actions)


gym.register(
    id="mluas/Swoop-v0",
    entry_point="mluas.gym:SwoopEnv",
    vector_entry_point="mluas.gym:SwoopVectorEnv",
    disable_env_checker=False,
)

__all__ = ["MAX_SEED", "OBSERVATION", "OBS_LEN", "SwoopEnv", "SwoopVectorEnv"]
