"""The swoop as learning environments (`mluas.gym`, `mluas.pettingzoo`): Gymnasium's and PettingZoo's
own checkers pass; the same seed gives the same episode bit for bit, and zero corrections fly what
`mluas-server run` flies; a failure terminates and time truncates; the vector env steps each chain
as the single env would, on any number of threads, and autoresets in the next step; bad actions,
configs and options raise exceptions naming the field and the interpreter goes on; the CEM example
lowers the tracking error under wind."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mluas
import mluas.gym
from conftest import ROOT
from mluas.gym import OBS_LEN, SwoopEnv, SwoopVectorEnv
from mluas.pettingzoo import SwoopParallelEnv
from test_native import TURBULENT, column, server_run

PROGRESS = OBS_LEN - 1


def fly(env: SwoopEnv, actions: np.ndarray) -> list[tuple]:
    return [env.step(a) for a in actions]


def wave(n: int, k: int) -> np.ndarray:
    t = np.arange(n)[:, None]
    return (0.5 * np.sin(0.01 * t + np.arange(k))).astype(np.float32)


@pytest.mark.parametrize("mode", ["corrections", "direct", "mav_corrections"])
def test_gymnasiums_checker_passes_in_every_mode(mode):
    env = gym.make("mluas/Swoop-v0", mode=mode, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        check_env(env)
    # Its only remarks: the observation is unbounded (positions and rates are).
    assert all("infinity" in str(w.message) for w in seen), [str(w.message) for w in seen]
    assert env.action_space.shape == ({"corrections": 5}.get(mode, 8),)
    assert env.observation_space.shape == (54,) and env.observation_space.dtype == np.float32


def test_registered_for_make_and_make_vec():
    env = gym.make("mluas/Swoop-v0", duration=1.0)
    obs, info = env.reset(seed=3)
    assert obs.shape == (54,) and info == {"seed": 3}
    envs = gym.make_vec("mluas/Swoop-v0", num_envs=4, vectorization_mode="vector_entry_point", duration=1.0)
    obs, _ = envs.reset(seed=3)
    assert obs.shape == (4, 54) and envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_the_same_seed_gives_the_same_episode_bit_for_bit_and_another_seed_another():
    actions = wave(3000, 5)
    runs = []
    for seed in (11, 11, 12):
        env = SwoopEnv(TURBULENT, duration=5.0)
        env.reset(seed=seed)
        runs.append(fly(env, actions))
    same = all(np.array_equal(a[0], b[0]) and a[1:4] == b[1:4] for a, b in zip(runs[0], runs[1]))
    assert same, "seed 11 twice"
    assert not np.array_equal(runs[0][-1][0], runs[2][-1][0]), "seed 12 flies other gusts"


def test_zero_corrections_fly_what_mluas_server_run_flies(tmp_path):
    _, rows = server_run(tmp_path, "--config", str(ROOT / "inputs" / "robustness" / "turbulence_moderate.toml"),
                         "--duration", "10")
    env = SwoopEnv(TURBULENT, duration=10.0)
    env.reset(seed=1)  # the file's wind seed
    for _ in range(4000):
        env.step(np.zeros(5, np.float32))
    row = next(r for r in rows if float(r["t"]) == 4.0)
    q = ["x", "z", "theta1", "theta2", "theta3", "beta1", "beta2", "beta3"]
    assert np.array_equal(env.state()["q"], column([row], q)[0])


def test_a_failure_terminates_and_time_truncates():
    env = SwoopEnv(mode="direct")
    env.reset(seed=0)
    cut = np.array([-1, -1, -1, -1, 0, 0, 0, 0], np.float32)
    for _ in range(100_000):
        _, reward, terminated, truncated, info = env.step(cut)
        if terminated or truncated:
            break
    assert terminated and not truncated and info["exit"]["status"] == "diverged"
    assert info["failure"] == -100.0 and reward == pytest.approx(sum(info[k] for k in ("tracking", "picks", "effort", "failure")))
    with pytest.raises(RuntimeError, match=r"reset\(\) before step\(\)"):
        env.step(cut)
    env = SwoopEnv(duration=0.5)
    env.reset(seed=0)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(np.zeros(5))
        steps += 1
        if terminated or truncated:
            break
    assert (steps, terminated, truncated, info["exit"]["status"]) == (500, False, True, "completed")
    assert obs[PROGRESS] == pytest.approx(1.0)


def test_picks_are_rewarded_as_they_happen():
    env = SwoopEnv()
    env.reset(seed=0)
    picks, total = 0, 0.0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(5))
        picks += info["picked"]
        total += info["picks"]
        if terminated or truncated:
            break
    assert picks == 3 and total == 30.0 and truncated


def test_bad_actions_raise_naming_the_action_and_nothing_is_stepped():
    env = SwoopEnv()
    env.reset(seed=0)
    for bad, rule in (([0, np.nan, 0, 0, 0], r"action: must be finite \(got NaN at index 1\)"),
                      ([0, 0, np.inf, 0, 0], r"action: must be finite"),
                      (np.zeros(4), r"action: must have shape \(5,\) \(got 4 values\)"),
                      (np.zeros((1, 5)), r"action: must be a sequence of 5 numbers"),
                      ("fast", r"action: must be a sequence of 5 numbers")):
        with pytest.raises(ValueError, match=rule):
            env.step(bad)
    assert env.state()["t"] == 0.0
    env.step([0, 0, 0, 0, 0])
    assert env.state()["t"] == pytest.approx(0.001)


def test_bad_configs_and_options_raise_naming_the_field():
    with pytest.raises(mluas.ConfigError) as e:
        SwoopEnv("[mission]\naltitude = 500.0\n")
    assert e.value.field == "mission.altitude"
    with pytest.raises(ValueError, match="mode: must be corrections, direct or mav_corrections"):
        SwoopEnv(mode="fly")
    with pytest.raises(ValueError, match=r"scale: must have 5 values"):
        SwoopEnv(scale=[1.0])
    with pytest.raises(ValueError, match=r"weights\.speed: is not a term"):
        SwoopEnv(weights={"speed": 1.0})
    with pytest.raises(mluas.ConfigError) as e:
        SwoopEnv('controller = "external"\n')
    assert e.value.field == "controller"
    env = SwoopEnv()
    for options, field in (({"wind": {"mean_speed": 80.0}}, "wind.mean_speed"),
                           ({"wind": {"turbulence": "hurricane"}}, "wind.turbulence"),
                           ({"object_masses": [0.1, 0.1, 9.0]}, "mission.object_masses[2]"),
                           ({"config": {"limits": {"max_attitud": 1.0}}}, "limits.max_attitud")):
        with pytest.raises(mluas.ConfigError) as e:
            env.reset(seed=0, options=options)
        assert e.value.field == field, (options, e.value)
    with pytest.raises(ValueError, match=r"options\.gust: is not an option"):
        env.reset(options={"gust": 1})
    with pytest.raises(ValueError, match="options: must hold finite numbers"):
        env.reset(options={"object_masses": [0.1, float("nan"), 0.1]})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (54,)


def test_options_change_one_episode():
    env = SwoopEnv()
    env.reset(seed=0, options={"object_masses": [0.3, 0.2, 0.1], "wind": {"mean_speed": 4.0, "direction": 180.0}})
    for _ in range(50_000):
        obs, _, terminated, truncated, _ = env.step(np.zeros(5))
    assert obs[48] == pytest.approx(-4.0), "a headwind along -x"
    assert np.allclose(env.state()["loads"], [0.3, 0.2, 0.1])
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(np.zeros(5))
    assert obs[48] == 0.0, "the next episode is the config's again"


def test_render_draws_the_side_view():
    env = SwoopEnv(render_mode="rgb_array", width=320, height=180)
    env.reset(seed=0)
    for _ in range(2000):
        env.step(np.zeros(5))
    img = env.render()
    assert img.shape == (180, 320, 3) and img.dtype == np.uint8
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 10, "more than a blank image"
    assert SwoopEnv().render() is None


def test_the_vector_env_steps_each_chain_as_the_single_env_on_any_number_of_threads():
    actions = wave(400, 5)
    batched = []
    for threads in (1, 2):
        envs = SwoopVectorEnv(3, TURBULENT, duration=5.0, threads=threads)
        envs.reset(seed=40)
        batched.append([envs.step(np.repeat(a[None], 3, axis=0)) for a in actions])
    for k in range(3):
        env = SwoopEnv(TURBULENT, duration=5.0)
        env.reset(seed=40 + k)
        single = fly(env, actions)
        for one, (obs1, r1, *_), (obs2, r2, *_) in zip(single, *batched):
            assert np.array_equal(one[0], obs1[k]) and np.array_equal(obs1, obs2)
            assert one[1] == r1[k] == r2[k]


def test_the_vector_env_autoresets_in_the_next_step():
    envs = SwoopVectorEnv(2, duration=0.05)
    first, _ = envs.reset(seed=0)
    for step in range(50):
        obs, rewards, terminated, truncated, info = envs.step(np.zeros((2, 5), np.float32))
    assert truncated.all() and not terminated.any() and (obs[:, PROGRESS] == pytest.approx(1.0))
    assert info["tracking"].shape == (2,) and (rewards < 0).all()
    obs, rewards, terminated, truncated, _ = envs.step(np.ones((2, 5), np.float32))
    assert np.array_equal(obs, first) and (rewards == 0).all() and not (terminated | truncated).any()
    obs, *_ = envs.step(np.zeros((2, 5), np.float32))
    assert (obs[:, PROGRESS] > 0).all(), "stepping again"


def test_bad_batched_actions_raise_naming_the_chain():
    envs = SwoopVectorEnv(4, duration=1.0)
    envs.reset(seed=0)
    a = np.zeros((4, 5), np.float32)
    a[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"actions\[3\]: must be finite \(got NaN at index 2\)"):
        envs.step(a)
    with pytest.raises(ValueError, match=r"actions: must have shape \(4, 5\)"):
        envs.step(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="actions: must be a numpy array"):
        envs.step([[0] * 5] * 4)
    with pytest.raises(ValueError, match="num_envs: must be 1 to 65536"):
        SwoopVectorEnv(0)
    obs, *_ = envs.step(np.zeros((4, 5)))
    assert obs.shape == (4, 54)


def test_pettingzoos_checkers_pass_with_the_four_mavs_as_agents():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its test passes an option no env knows
        parallel_api_test(SwoopParallelEnv(duration=1.0), num_cycles=2000)
    parallel_seed_test(lambda: SwoopParallelEnv(TURBULENT, duration=1.0))
    env = SwoopParallelEnv(duration=1.0)
    obs, _ = env.reset(seed=0)
    assert env.agents == ["mav_1", "mav_2", "mav_3", "mav_4"] and obs["mav_3"][54 + 2] == 1.0
    with pytest.raises(ValueError, match=r"actions\.mav_2: must be finite"):
        env.step({"mav_1": [0, 0], "mav_2": [np.nan, 0], "mav_3": [0, 0], "mav_4": [0, 0]})
    with pytest.raises(ValueError, match=r"actions\.mav_4: missing"):
        env.step({"mav_1": [0, 0], "mav_2": [0, 0], "mav_3": [0, 0]})
    with pytest.raises(ValueError, match="mode: must be mav_corrections or direct"):
        SwoopParallelEnv(mode="corrections")


def test_the_cem_example_lowers_the_tracking_error_under_wind():
    out = subprocess.run([sys.executable, str(ROOT / "clients" / "examples" / "cem_wind.py"), "--generations", "4",
                          "--population", "16", "--duration", "10"], capture_output=True, text=True, timeout=600,
                         check=True).stdout
    change = float(re.search(r"AISMC \+ learned residual [\d.]+ \(([-+][\d.]+) %\)", out).group(1))
    assert change < -20.0, out
