"""The simulator in Python, natively (`mluas.Simulation`, `mluas.run`, `mluas.inspect`: the PyO3
module that `pip install ./clients/python` builds): the same config and seed give what
`mluas-server run` and `mluas-server inspect` give, bit for bit; bad configs and inputs raise
Python exceptions naming the field; a long step releases the GIL."""

from __future__ import annotations

import csv
import json
import subprocess
import threading
import time

import numpy as np
import pytest

import mluas
from conftest import BINARY, ROOT

NAMES = ["x", "z", "theta1", "theta2", "theta3"]
Q = NAMES + ["beta1", "beta2", "beta3"]
TURBULENT = (ROOT / "inputs" / "robustness" / "turbulence_moderate.toml").read_text()


def server_run(tmp_path, *args: str) -> tuple[dict, list[dict]]:
    out = tmp_path / "run"
    subprocess.run([str(BINARY), "run", "--out", str(out), "--no-plots", *args], check=True, capture_output=True,
                   timeout=300)
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("wall_time_s")
    with (out / "timeseries.csv").open() as f:
        return summary, list(csv.DictReader(f))


def column(rows: list[dict], names: list[str]) -> np.ndarray:
    return np.array([[float(r[n]) for n in names] for r in rows])


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    return server_run(tmp_path_factory.mktemp("native"))


def test_run_is_mluas_server_run_bit_for_bit(paper_run):
    summary, rows = paper_run
    got = mluas.run(duration=100.0, log_period=0.01)
    assert got["summary"] == summary
    s = got["samples"]
    assert len(s["t"]) == len(rows) == 10001
    assert s["t"] == [float(r["t"]) for r in rows] and s["phase"] == [r["phase"] for r in rows]
    expect = {
        "q": Q, "q_dot": [n + "_dot" for n in Q], "reference": [n + "_ref" for n in NAMES],
        "reference_rate": [n + "_dot_ref" for n in NAMES], "error": ["e_" + n for n in NAMES],
        "u": ["u_" + n for n in NAMES], "rho": ["rho_" + n for n in NAMES],
        "thrust": [f"f{i}" for i in range(1, 5)], "attitude": [f"att{i}" for i in range(1, 5)],
        "loads": [f"load{j}" for j in range(1, 4)], "wind": ["wind_x", "wind_z"],
    }
    for key, names in expect.items():
        assert s[key].dtype == np.float64 and s[key].shape == (len(rows), len(names)), key
        assert np.array_equal(s[key], column(rows, names)), f"{key} differs from timeseries.csv"
    kinds = [e["kind"] for e in got["events"]]
    assert kinds.count("pick") == 3 and kinds[-1] == "exit"


def test_a_simulation_stepped_from_python_is_the_run_step_for_step(paper_run):
    summary, rows = paper_run
    sim = mluas.Simulation()
    assert (sim.t, sim.steps, sim.dt, sim.phase, sim.ended, sim.exit) == (0.0, 0, 0.001, "reach", False, None)
    for k in range(1, 2001):  # one step a call for 2 s, then the rest in calls of many
        assert sim.step() == 1
        if k % 10 == 0:
            state, row = sim.state(), rows[k // 10]
            assert state["t"] == float(row["t"]) and state["phase"] == row["phase"]
            assert np.array_equal(state["q"], column([row], Q)[0])
            assert np.array_equal(state["thrust"], column([row], [f"f{i}" for i in range(1, 5)])[0])
    assert sim.step(50_000) == 50_000 and sim.step(10**9) == 48_000 and sim.step(5) == 0
    assert sim.ended and sim.exit == summary["exit_status"] and sim.summary() == summary
    final = sim.state()
    assert np.array_equal(final["q"], column(rows[-1:], Q)[0]) and np.array_equal(final["q_dot"],
                                                                                   column(rows[-1:], [n + "_dot" for n in Q])[0])
    assert final["objects"].shape == (3, 2) and final["waiting"].tolist() == [False] * 3
    assert final["eta"].shape == (5,) and np.array_equal(final["loads"], column(rows[-1:], ["load1", "load2", "load3"])[0])
    events = sim.events()
    assert [e["kind"] for e in events].count("pick") == 3 and sim.events() == [] and sim.events_dropped == 0


def test_the_same_seed_gives_the_same_run_and_another_seed_another(tmp_path):
    """Turbulence (a seeded Dryden wind): the seed given replaces the file's, as a campaign's does."""
    summary, rows = server_run(tmp_path, "--config", str(ROOT / "inputs" / "robustness" / "turbulence_moderate.toml"),
                               "--duration", "20")
    sim = mluas.Simulation(TURBULENT, duration=20.0)
    sim.step(10**6)
    assert sim.summary() == summary and np.array_equal(sim.state()["wind"], column(rows[-1:], ["wind_x", "wind_z"])[0])
    runs = {}
    for seed in (7, 7, 8):
        sim.reset(seed=seed)
        assert sim.steps == 0 and sim.events() == []
        sim.step(5_000)
        runs.setdefault(seed, []).append(sim.state()["q"])
    assert np.array_equal(runs[7][0], runs[7][1]), "the same seed, bit for bit"
    assert not np.array_equal(runs[7][0], runs[8][0]), "another seed, another wind"
    assert "seed = 8" in mluas.Simulation(TURBULENT, seed=8).config


def test_a_servers_configuration_file_is_read_with_its_service_tables_left_out():
    """docker/mluas.toml, the container's file ([access], [http], [zenoh], [mavlink] and secrets'
    paths): its scenario is the paper's, whatever its services say."""
    cfg = (ROOT / "docker" / "mluas.toml").read_text()
    assert "[http]" in cfg and "api_token_file" in cfg
    sim = mluas.Simulation('controller = "pd"\n' + cfg, duration=5.0)
    assert sim.step(10**6) == 5_000 and sim.summary()["controller"] == "pd"
    assert "[http]" not in sim.config and "[mission]" in sim.config


def test_bad_configs_raise_config_error_naming_the_field():
    cases = [
        ("[mission]\naltitude = -1.0\n", "mission.altitude"),
        ("[plant]\nm_r = 0.0\n", "plant.m_r"),
        ("dt = 0.0\n", "dt"),
        ('controller = "external"\n', "controller"),
    ]
    for text, field in cases:
        with pytest.raises(mluas.ConfigError) as e:
            mluas.Simulation(text)
        assert e.value.field == field and e.value.rule and str(e.value).startswith(f"{field}: "), (text, str(e.value))
        with pytest.raises(mluas.ConfigError):
            mluas.run(text, duration=1.0)
    for text, says in (("[mission\n", "line 1"), ("[mission]\ncruse_speed = 0.2\n", "cruse_speed"),
                       ('[mission]\naltitude = "high"\n', 'invalid type: string "high", expected f64')):
        with pytest.raises(mluas.ConfigError, match=says) as e:
            mluas.Simulation(text)
        assert e.value.field is None
    assert isinstance(mluas.ConfigError("x"), ValueError)
    for duration in (float("nan"), float("inf"), -1.0, 0.0):
        with pytest.raises(mluas.ConfigError, match="duration"):
            mluas.Simulation(duration=duration)
    with pytest.raises(ValueError, match=r"^log_period: must be in"):
        mluas.run(duration=1.0, log_period=0.0)
    with pytest.raises(ValueError, match=r"^log_period: must be in"):
        mluas.run(duration=1.0, log_period=float("nan"))
    with pytest.raises(ValueError, match=r"^seed: must be at most 2\^53"):
        mluas.Simulation(seed=2**60)
    for bad in (-1, 2**64):
        with pytest.raises(OverflowError):
            mluas.Simulation(seed=bad)
    sim = mluas.Simulation(duration=1.0)
    for n in (-1, 2**64):
        with pytest.raises(OverflowError):
            sim.step(n)
    for n in (1.5, "10", None):
        with pytest.raises(TypeError):
            sim.step(n)
    assert sim.steps == 0, "nothing refused was stepped"


def test_inspect_is_mluas_server_inspect_and_refuses_by_field():
    request = json.loads((ROOT / "inputs" / "hover.json").read_text())
    cli = subprocess.run([str(BINARY), "inspect", "--state", "-"], input=json.dumps(request), capture_output=True,
                         text=True, check=True, timeout=60)
    got = mluas.inspect(np.array(request["q"]), request["qdot"], request["thrust"], request["rotor_attitude"],
                        request.get("params"))
    assert got == json.loads(cli.stdout)
    assert np.asarray(got["mass_matrix"]).shape == (8, 8)
    q = list(request["q"])
    with pytest.raises(ValueError, match=r"^q: must have 8 values \(got 7\)$"):
        mluas.inspect(q[:7], request["qdot"], request["thrust"], request["rotor_attitude"])
    q[2] = float("nan")
    with pytest.raises(ValueError, match=r"^q\[2\]: must be a finite number"):
        mluas.inspect(q, request["qdot"], request["thrust"], request["rotor_attitude"])
    with pytest.raises(ValueError, match="params.m_r"):
        mluas.inspect(request["q"], request["qdot"], request["thrust"], request["rotor_attitude"], {"m_r": -1.0})
    with pytest.raises(TypeError):
        mluas.inspect("0" * 8, request["qdot"], request["thrust"], request["rotor_attitude"])


def test_a_long_step_releases_the_gil():
    """While one thread steps a 300 s run in one call (about half a second), another Python thread
    wakes every millisecond; were the GIL held through the call, it could not."""
    sim = mluas.Simulation(duration=300.0)
    started, done = threading.Event(), threading.Event()
    wakes = 0

    def step():
        started.set()
        sim.step(10**9)
        done.set()

    worker = threading.Thread(target=step)
    worker.start()
    started.wait()
    while not done.is_set():
        time.sleep(0.001)
        wakes += 1
    worker.join()
    assert sim.ended and sim.steps == 300_000 and wakes >= 50, wakes


def test_allocate_is_the_allocation_the_simulation_holds():
    sim = mluas.Simulation(duration=1.0)
    sim.step(500)
    s = sim.state()
    got = mluas.allocate(s["u"], s["q"][2:5])
    # The tick's allocation at the state the tick saw is one step back; at hover it barely moves.
    assert np.allclose(got["thrust"], s["thrust"], rtol=1e-2) and got["singular"] is False
    assert sum(got["thrust"]) == pytest.approx(np.hypot(s["u"][0], s["u"][1]), rel=1e-9)
    heavy = mluas.allocate([0.0, 100.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    # No link torque asked: the end MAVs give none, the inner two the whole 100 N, past their 15.
    assert heavy["demand"] == [0.0, 50.0, 50.0, 0.0] and heavy["thrust"] == [0.0, 15.0, 15.0, 0.0]
    assert heavy["saturated"] == [False, True, True, False]
    with pytest.raises(ValueError, match=r"^u: must be finite \(got NaN\)"):
        mluas.allocate([0.0, float("nan"), 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"^theta: must have 3 values"):
        mluas.allocate([0.0] * 5, [0.0])
