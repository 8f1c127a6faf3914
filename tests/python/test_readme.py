"""The README and the book, followed as a newcomer follows them: on a clean clone of the repository,
every command of their `sh` blocks and every `python` block is run, in the README's order and then
the book's (docs/SUMMARY.md), and checked.

The clone builds in this checkout's cargo target directory (a `target` symlink), so only the
workspace's own crates are compiled again. `tests/run` is the command `.ci/run` calls, so CI runs
it; the Docker commands are run by test_deployment.py (an engine, images built) instead;
benchmarks run with their durations cut to seconds. It runs in a network namespace of its own
(`own_network`), on the default ports, so a `serve` the user left running does not break it. Every README command must be claimed by exactly
one step below, so a command added to the README without a test fails here.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from conftest import BINARY, ROOT, outside, own_network
from foxglove_helpers import Foxglove

TARGET = BINARY.parent.parent
VENV_BIN = Path(sys.executable).parent


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced block, in order."""
    return [(m.group(1), m.group(2)) for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)]


def doc_pages() -> list[Path]:
    """The README, then every page of the book in its SUMMARY's order."""
    summary = (ROOT / "docs" / "SUMMARY.md").read_text()
    return [ROOT / "README.md"] + [ROOT / "docs" / p for p in re.findall(r"\]\(([^)#]+\.md)\)", summary)]


def page_text(page: Path) -> str:
    """A page as the book renders it: each `{{#include FILE}}` of a whole file replaced by the file
    (the README's part the getting-started page includes is the README's, read first)."""
    return re.sub(r"\{\{#include ([^}:]+)\}\}", lambda m: (page.parent / m.group(1)).read_text(), page.read_text())


def docs_text() -> str:
    return "\n".join(page_text(p) for p in doc_pages())


def readme_steps() -> list[tuple[str, str]]:
    """("sh", one command) and ("python", a whole block), in the order of the README and the book."""
    steps = []
    for lang, body in fenced_blocks(docs_text()):
        if lang == "sh":
            for line in body.replace("\\\n", " ").splitlines():
                line = re.sub(r"\s+# .*$", "", line).strip()
                if line and not line.startswith("#"):
                    steps.append(("sh", line))
        elif lang == "python":
            steps.append(("python", body))
    return steps


class Runner:
    """Runs README commands in the clone, as a user with the venv's tools on PATH would."""

    def __init__(self, clone: Path):
        self.clone = clone
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("MLUAS_")}
        self.env["PATH"] = f"{VENV_BIN}{os.pathsep}{self.env['PATH']}"
        self.env["CARGO_TARGET_DIR"] = str(TARGET)
        self.background: list[subprocess.Popen] = []
        #: The machine's network namespace, for a command that must reach the network (pip).
        self.outer: int | None = None

    def run(self, command: str, timeout: float = 120, ok=(0,), network=False) -> subprocess.CompletedProcess:
        out = subprocess.run(["bash", "-c", command], cwd=self.clone, env=self.env, capture_output=True, text=True,
                             timeout=timeout, preexec_fn=outside(self.outer) if network else None)
        assert out.returncode in ok, f"{command}\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}"
        return out

    def python(self, code: str, timeout: float = 120, python: Path | None = None) -> str:
        out = subprocess.run([str(python or sys.executable), "-c", code], cwd=self.clone, env=self.env,
                             capture_output=True, text=True, timeout=timeout)
        assert out.returncode == 0, f"{code}\n{out.stderr[-3000:]}"
        return out.stdout

    def start(self, command: str) -> subprocess.Popen:
        p = subprocess.Popen(["bash", "-c", f"exec {command}"], cwd=self.clone, env=self.env, text=True,
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.background.append(p)
        # Drained, so a chatty process never blocks on a full pipe; kept for failure messages.
        p.stderr_lines = []
        threading.Thread(target=lambda: p.stderr_lines.extend(p.stderr), daemon=True).start()
        return p

    def stop(self, p: subprocess.Popen, sig=signal.SIGINT) -> float:
        t0 = time.monotonic()
        p.send_signal(sig)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        return time.monotonic() - t0


@pytest.fixture(scope="module")
def runner(tmp_path_factory) -> Runner:
    clone = tmp_path_factory.mktemp("readme") / "mluas"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    (clone / "target").symlink_to(TARGET, target_is_directory=True)
    r = Runner(clone)
    yield r
    for p in r.background:
        if p.poll() is None:
            p.kill()
            p.wait()


def wait_ready(p: subprocess.Popen, timeout: float) -> dict:
    """The ready line of a starting server (cargo may build first)."""
    until = time.monotonic() + timeout
    while time.monotonic() < until:
        line = p.stdout.readline()
        if not line:
            p.wait(timeout=10)
            raise AssertionError(f"server exited: {''.join(p.stderr_lines)[-3000:]}")
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError("no ready line")


def mavproxy_detects_four(r: Runner, command: str, then=None) -> None:
    """MAVProxy, started with `command`, detects vehicles 1 to 4; then `then(process)`, if given."""
    p = r.start(command)
    seen = set()
    until = time.monotonic() + 20
    while len(seen) < 4 and time.monotonic() < until:
        line = p.stdout.readline()
        if not line:
            break
        # (Anywhere in the line: run interactively, MAVProxy may print its prompt first.)
        if hit := re.search(r"Detected vehicle (\d+:\d+)", line):
            seen.add(hit.group(1))
    try:
        assert seen == {"1:1", "2:1", "3:1", "4:1"}, command
        if then:
            then(p)
    finally:
        r.stop(p, signal.SIGKILL)


def mode_becomes(mode: str, timeout: float = 10.0) -> bool:
    until = time.monotonic() + timeout
    while time.monotonic() < until:
        if httpx.get("http://127.0.0.1:8080/api/v1/state").json()["mode"] == mode:
            return True
        time.sleep(0.1)
    return False


def test_the_readme_on_a_clean_clone(runner: Runner):
    """Followed literally, on the default ports: in a network namespace of the test's own, so a
    server the user runs on them does not break the suite (pip reaches PyPI from outside it)."""
    with own_network() as outer:
        runner.outer = outer
        follow_the_docs(runner)


def follow_the_docs(r: Runner) -> None:
    steps = readme_steps()
    readme = docs_text()
    done: list[int] = []

    def take(kind: str, pattern: str) -> list[str]:
        """Claims every not-yet-claimed step of `kind` matching `pattern`, in order."""
        hits = [k for k, (kd, text) in enumerate(steps)
                if kd == kind and k not in done and re.search(pattern, text, re.S)]
        assert hits, f"the README has no {kind} step matching {pattern!r}"
        done.extend(hits)
        return [steps[k][1] for k in hits]

    # The Access section's steps, claimed first so the open phases below do not take them; run after
    # the open server has stopped.
    access = {
        "secrets": take("sh", r"^sh docker/make-secrets\.sh$"),
        "serve": take("sh", r"-- serve --protected "),
        "curl": take("sh", r"^curl -s (-i |.*Authorization)"),
        "mavproxy": take("sh", r"^mavproxy\.py .*signing key"),
        "zenoh": take("python", r"transport/auth/usrpwd"),
    }

    # Quick start: the server on its embedded defaults, with the documented command (it builds first).
    (serve_cmd,) = take("sh", r"^cargo run --release --bin mluas-server -- serve$")
    server = r.start(serve_cmd)
    ready = wait_ready(server, timeout=1200)
    documented = json.loads(re.search(r'`(\{"event":"ready".*?\})`', readme).group(1))
    assert ready == documented
    assert httpx.get("http://127.0.0.1:8080/api/v1/health").json()["status"] == "ok"
    # The test command is the one CI runs.
    for cmd in take("sh", r"^tests/run$"):
        assert f"bash {cmd}" in (ROOT / ".ci" / "run").read_text()

    # Connect: the pinned tools, MAVProxy, pymavlink, Zenoh.
    for cmd in take("sh", r"^pip install"):
        r.run(cmd, timeout=600, network=True)
    for cmd in take("sh", r"^mavproxy\.py "):
        mavproxy_detects_four(r, cmd)
    (pymavlink,) = take("python", r"from pymavlink import mavutil")
    lines = r.python(pymavlink, timeout=30).splitlines()
    assert len(lines) == 8 and {int(line.split()[0]) for line in lines} <= {1, 2, 3, 4}
    assert all(abs(float(line.split()[1]) - 47.397742) < 1e-3 for line in lines)
    (zenoh_block,) = take("python", r"import json, zenoh")
    lines = r.python(zenoh_block, timeout=30).splitlines()
    assert len(lines) == 8 and all(re.match(r"mluas/v1/default/mav/[1-4]/telemetry \{'x'", x) for x in lines)

    # HTTP: curl, the Python client, the console script, the Rust example.
    for cmd in take("sh", r"^curl "):
        out = r.run(cmd, ok=(0, 28) if "--max-time" in cmd else (0,))  # 28: the stream ran its --max-time
        if "/api/v1/events" in cmd:
            assert "event: state" in out.stdout
        else:
            json.loads(out.stdout)
    st = httpx.get("http://127.0.0.1:8080/api/v1/state").json()
    assert st["mode"] == "running" and st["clock"]["time_scale"] == 10 and st["mission"]["altitude"] == 7.0
    (client_block,) = take("python", r"from mluas import Client")
    assert r.python(client_block, timeout=120).strip() == "completed"
    (cli,) = take("sh", r"^mluas mission ")
    assert json.loads(r.run(cli, timeout=300).stdout.splitlines()[-1])["exit_status"] == "completed"
    (rust,) = take("sh", r"^cargo run --release -p mluas-client --example mission")
    assert 'Some("completed"), 3 picks' in r.run(rust, timeout=900).stdout
    assert r.stop(server) < 2.0

    # Access: the README's protected server, with the secrets it makes, and a client of each kind.
    for cmd in access["secrets"]:
        r.run(cmd)
    (protected_cmd,) = access["serve"]
    protected = r.start(protected_cmd)
    wait_ready(protected, timeout=120)
    refused, authorised = access["curl"]
    out = r.run(refused).stdout
    assert out.startswith("HTTP/1.1 401") and "application/problem+json" in out, out
    assert mode_becomes("running", timeout=1)
    r.run(authorised)
    assert mode_becomes("paused", timeout=1)

    def arm_throttle(p: subprocess.Popen) -> None:  # a signed arm resumes the run
        p.stdin.write("arm throttle\n")
        p.stdin.flush()
        assert mode_becomes("running"), "MAVProxy's signed arm was not taken"

    (mavproxy_signed,) = access["mavproxy"]
    mavproxy_detects_four(r, mavproxy_signed, then=arm_throttle)
    (zenoh_operator,) = access["zenoh"]
    assert r.python(zenoh_operator, timeout=30).strip() == "0.2"
    assert httpx.get("http://127.0.0.1:8080/api/v1/mission").json()["mission"]["cruise_speed"] == 0.2
    r.stop(protected)

    # Lockstep: the server with an external controller, and the Python controller, over Zenoh and
    # then over UDP with no Zenoh.
    for pattern in (r"--controller external --free-running &$|external_pd_controller\.py",
                    r"--free-running --no-zenoh &$|udp_pd_controller\.py"):
        (lock_server, lock_ctl) = take("sh", pattern)
        lock = r.start(lock_server.removesuffix("&").strip())
        wait_ready(lock, timeout=30)
        ctl = r.start(lock_ctl)
        time.sleep(4)
        r.stop(ctl)
        st = httpx.get("http://127.0.0.1:8080/api/v1/state").json()
        assert st["controller"] == "external" and st["steps"] > 1000, (lock_ctl, st["steps"])
        assert "answered" in ctl.stdout.read()
        r.stop(lock)

    # A recorded run, read back with Python's mcap as the Recordings page does.
    (recorded,) = take("sh", r"-- run .*--record ")
    r.run(recorded, timeout=600)
    (reading,) = take("python", r"from mcap.reader import make_reader")
    assert re.match(r"10001 samples, x from 0\.0 to \d+\.\d{3} m$", r.python(reading).strip())

    # The live Foxglove view: the page's server, and a Foxglove client on the address it gives.
    (live_cmd,) = take("sh", r"-- serve --foxglove 127\.0\.0\.1:8765$")
    live = r.start(live_cmd)
    assert wait_ready(live, timeout=120)["foxglove"] == "ws://127.0.0.1:8765"
    fg = Foxglove("ws://127.0.0.1:8765")
    fg.subscribe("/chain/state")
    fg.read_until(lambda: len(fg.messages["/chain/state"]) >= 10, what="ten samples")
    assert fg.get_parameters()["/mission/cruise_speed"] == 0.25
    fg.close()
    r.stop(live)

    # The recorded run replayed, as the dashboard's page and the Foxglove page both give the
    # command: to a Foxglove client, which plays it and pauses it, and to the dashboard, which
    # sees the pause and seeks.
    replay_cmd, again = take("sh", r"-- replay out/recorded/run\.mcap$")
    assert again == replay_cmd, "one command, on two pages"
    played = r.start(replay_cmd)
    ready = wait_ready(played, timeout=120)
    assert ready["foxglove"] == "ws://127.0.0.1:8765" and ready["messages"] > 10001, ready
    assert ready["dashboard"] == "http://127.0.0.1:8080/", ready
    fg = Foxglove("ws://127.0.0.1:8765")
    assert "playbackControl" in fg.info["capabilities"]
    fg.subscribe("/chain/state")
    fg.read_until(lambda: len(fg.messages["/chain/state"]) >= 10, what="ten replayed samples")
    assert fg.control("pause")["status"] == "paused"
    fg.close()
    page = httpx.Client(base_url=ready["dashboard"], timeout=5)
    assert page.get("/").status_code == 200 and page.get("/api/v1/replay").json()["status"] == "paused"
    assert page.post("/api/v1/replay/seek", json={"time_s": 50}).json()["time_s"] == 50.0
    assert abs(page.get("/api/v1/state").json()["sim_time"] - 50.0) < 0.011, "the sample at the playhead"
    r.stop(played)

    # Headless runs, the figures, inspect.
    for cmd in take("sh", r"^cargo run --release --bin mluas-server -- (run|compare) "):
        r.run(cmd, timeout=600)
        out = r.clone / cmd.split("--out ")[1].split()[0]
        if "-- run " in cmd:
            status = json.loads((out / "summary.json").read_text())["exit_status"]["status"]
            assert status == ("diverged" if "--allocation paper" in cmd else "completed"), cmd
            assert (out / "fig4_translation.png").stat().st_size > 10_000
        else:
            assert (out / "comparison.md").read_text().count("|") > 20
    (inspect,) = take("sh", r"-- inspect --state inputs/hover.json$")
    accel = json.loads(r.run(inspect).stdout)["accel"]
    assert max(abs(a) for a in accel) < 1e-12

    # Campaigns: the shipped campaign, cut to one shard of 20 (100 of its 2000 runs); the Ray driver
    # on a campaign of 8 short runs (a local Ray instance, two shards).
    (campaign,) = take("sh", r"-- campaign --config inputs/campaigns/mass_wind\.toml --out out/mass_wind$")
    r.run(f"{campaign} --shard 1/20", timeout=600)
    report = (r.clone / "out" / "mass_wind" / "report.md").read_text()
    assert "| aismc | 50 |" in report and "| pd | 50 |" in report, report
    # The moving-object campaign, one shard of 28 (40 of its 1120 runs): its grid table is there.
    (moving,) = take("sh", r"-- campaign --config inputs/campaigns/moving_delay\.toml --out out/moving_delay$")
    r.run(f"{moving} --shard 1/28", timeout=600)
    report = (r.clone / "out" / "moving_delay" / "report.md").read_text()
    assert "Success by grid cell" in report and "| aismc | 0 | 0.5 |" in report, report
    (ray,) = take("sh", r"^mluas campaign .* --ray ")
    small = r.clone / "small.toml"
    small.write_text('samples = 4\nduration = 30.0\n[[parameters]]\npath = "wind.mean_speed"\nuniform = [0.0, 3.0]\n'
                     '[[parameters]]\npath = "controller"\ngrid = ["aismc", "pd"]\n')
    out = r.run(ray.replace("inputs/campaigns/mass_wind.toml", "small.toml") + " --shards 2", timeout=600)
    assert "8 runs merged" in out.stdout, out.stdout

    # The results pages' own commands: the robustness table made again is the page's, to the digit;
    # each results campaign, one shard of it, writes its report where the page says.
    (robustness,) = take("sh", r"experiments/robustness\.py$")
    r.run(robustness, timeout=900)
    assert (r.clone / "docs" / "robustness.md").read_text() == (ROOT / "docs" / "robustness.md").read_text()
    for cmd in take("sh", r"-- campaign --config inputs/campaigns/\S+ --out docs/"):
        r.run(f"{cmd} --shard 1/100", timeout=600)
        assert (r.clone / cmd.split("--out ")[1].split()[0] / "report.md").stat().st_size > 200, cmd

    # Docker: test_deployment.py builds the images and runs the deployment these commands make ...
    docker = take("sh", r"^(docker |eval \"\$\(docker/local-images\.sh\)\"$|export RUST_IMAGE=)")
    deployment = "".join((ROOT / "tests" / "python" / f).read_text() for f in ("test_deployment.py", "docker_helpers.py"))
    assert any("-f docker/compose.yaml up" in c for c in docker), docker
    assert '"local-images.sh"' in deployment and '"zenohd.Dockerfile"' in deployment and '"up", "-d"' in deployment
    # ... and test_campaign_cluster.py the Ray cluster's, with the driver as the page gives it.
    cluster = (ROOT / "tests" / "python" / "test_campaign_cluster.py").read_text()
    (driver,) = [c for c in docker if "-f docker/campaign.yaml exec head mluas campaign" in c]
    assert '"campaign.yaml"' in cluster and '"mluas", "campaign"' in cluster and '"--ray", "auto"' in cluster
    assert driver.endswith("--ray auto"), driver

    # The simulator in Python: the package in a venv of its own, as its page installs it (pip builds
    # the native module), and each of the page's blocks run with that venv's Python.
    for cmd in take("sh", r"^python3 -m venv \.venv$") + take("sh", r"^\.venv/bin/pip install \./clients/python$"):
        r.run(cmd, timeout=1200, network=True)
    venv = r.clone / ".venv" / "bin" / "python"
    (one_call,) = take("python", r"result = mluas\.run\(")
    assert r.python(one_call, python=venv).splitlines() == ["completed 3 picks", "(10001, 8)"]
    (stepped,) = take("python", r"sim = mluas\.Simulation\(duration=100\.0\)")
    assert re.fullmatch(r"completed \[\S+ +\S+\] 3 picks\n", r.python(stepped, timeout=300, python=venv))
    (seeded,) = take("python", r"seed=7\)")
    assert r.python(seeded, python=venv) == ""
    (refused,) = take("python", r"except mluas\.ConfigError")
    assert r.python(refused, python=venv).startswith("mission.altitude | the cruise altitude A_z must be in [")
    (model,) = take("python", r"report = mluas\.inspect\(")
    assert r.python(model, python=venv).startswith("(8, 8) ")
    # Its benchmark, as the page and the benchmarks' page give it (each its own venv).
    for native_bench in take("sh", r"^(\.venv|target/test-venv)/bin/python benchmarks/python_native\.py$"):
        out = r.run(f"{native_bench} --repeats 1", timeout=300)
        assert len(re.findall(r"^.+: [\d,]+ steps/s$", out.stdout, re.M)) == 3, out.stdout

    # Learning: Gymnasium and PettingZoo beside the package, as its page installs them.
    (gym_install,) = take("sh", r"^\.venv/bin/pip install gymnasium==")
    r.run(gym_install, timeout=600, network=True)
    pins = (ROOT / "tests" / "requirements.txt").read_text().split()
    assert all(pin in pins for pin in gym_install.split()[3:]), "the page pins what the suite pins"
    (one_chain,) = take("python", r'gym\.make\("mluas/Swoop-v0", mode="corrections"')
    assert re.fullmatch(r"completed 3 picks -?\d+\.\d+\n", r.python(one_chain, timeout=300, python=venv))
    (randomised,) = take("python", r'"object_masses": masses')
    assert r.python(randomised, python=venv) == "(54,) 3\n"
    (vectorised,) = take("python", r"gym\.make_vec\(")
    assert r.python(vectorised, timeout=300, python=venv) == "(256, 54) AutoresetMode.NEXT_STEP\n"
    (agents,) = take("python", r"SwoopParallelEnv\(duration=5\.0\)")
    assert r.python(agents, python=venv) == "['mav_1', 'mav_2', 'mav_3', 'mav_4'] completed\n"
    (sb3,) = take("python", r"from stable_baselines3 import PPO")
    compile(sb3, "<the Stable-Baselines3 block>", "exec")  # it needs torch (6 GB): compiled, not run
    (cem,) = take("sh", r"clients/examples/cem_wind\.py$")
    out = r.run(f"{cem} --generations 3 --population 16 --duration 10", timeout=300).stdout
    assert float(re.search(r"learned residual [\d.]+ \(([-+][\d.]+) %\)", out).group(1)) < -20, out
    # The learning benchmark from both pages, without RotorPy's 6 GB venv, cut to seconds.
    for bench in take("sh", r"benchmarks/learning\.py --rotorpy$"):
        out = r.run(f"{bench.removesuffix(' --rotorpy')} --steps 20000 --seconds 0.5 --repeats 1", timeout=300)
        assert len(re.findall(r"env-steps/s \(median of 1", out.stdout)) == 2, out.stdout
        assert re.search(r"scaling from 1 to 2 threads: \d\.\d\dx", out.stdout), out.stdout

    # Benchmarks, their durations cut to seconds.
    for cmd in take("sh", r"^cargo bench "):
        assert "time:" in r.run(f"{cmd} -- --quick", timeout=600).stdout
    (build,) = take("sh", r"^cargo build --release --bin mluas-server --examples$")
    r.run(build, timeout=900)
    (realtime,) = take("sh", r"benchmarks/realtime\.py")
    out = r.run(realtime.replace("--duration 60", "--duration 2").replace("--wrk 10", "--wrk 1"), timeout=60)
    assert "RTF over the window" in out.stdout
    (campaign_bench,) = take("sh", r"benchmarks/campaign\.py --samples 200$")
    assert "ratio" in r.run(campaign_bench.replace("200", "10"), timeout=300).stdout
    (instructions,) = take("sh", r"^benchmarks/instructions\.sh$")
    out = r.run(f"{instructions} 300", timeout=300)
    assert re.search(r"per closed-loop step: \d+ instructions", out.stdout), out.stdout
    (pacing,) = take("sh", r"pacing_baseline 60$")
    assert "p99" in r.run(pacing.replace(" 60", " 2"), timeout=30).stdout
    for cmd in take("sh", r"benchmarks/(zenoh|mavlink)_streams\.py --seconds 10$"):
        out = r.run(cmd.replace("--seconds 10", "--seconds 2"), timeout=300)
        assert "/s" in out.stdout
        if "mavlink" in cmd:  # every configuration paired frames for a latency
            assert len(re.findall(r"latency p50 \d+ us", out.stdout)) == 2, out.stdout
    (lockstep_bench,) = take("sh", r"benchmarks/lockstep\.py --seconds 10$")
    out = r.run(lockstep_bench.replace("--seconds 10", "--seconds 2"), timeout=300)
    # Each transport's figures beside its floor, measured in the same run; then control at 100 Hz.
    assert len(re.findall(r"exchanges/s .*round trips/s, .*; ratio floor/lockstep \d+\.\d+", out.stdout)) == 8, out.stdout
    assert len(re.findall(r"100 Hz over 1 kHz physics, .*: \d+ physics steps/s", out.stdout)) == 2, out.stdout
    (profile,) = take("sh", r"benchmarks/lockstep_profile\.py --seconds 20$")
    out = r.run(profile.replace("--seconds 20", "--seconds 2"), timeout=300)
    # Both processes' counts per exchange, and the Python controller's costs in either encoding.
    assert len(re.findall(r"^(server|controller) .*: [\d,]+ instructions per exchange", out.stdout, re.M)) == 2, out.stdout
    assert "json.loads" in out.stdout and "lockstep_binary.read_request" in out.stdout, out.stdout

    (recording_bench,) = take("sh", r"benchmarks/recording\.py --seconds 20 --repeats 9$")
    out = r.run(recording_bench.replace("--seconds 20", "--seconds 2").replace("--repeats 9", "--repeats 1"), timeout=300)
    # Each sampling recorded with the 3-D topics at 50 Hz and at every sample.
    assert len(re.findall(r"--record, 3-D at .*MB per simulated minute", out.stdout)) == 4, out.stdout
    assert len(re.findall(r"RTF worst \d+\.\d+ % off 1 each second", out.stdout)) == 3, out.stdout

    (foxglove_bench,) = take("sh", r"benchmarks/foxglove\.py --seconds 20$")
    out = r.run(foxglove_bench.replace("--seconds 20", "--seconds 2"), timeout=300)
    assert len(re.findall(r"RTF per second \d\.\d+\.\.\d\.\d+, overruns \d+ of \d+ ticks", out.stdout)) == 3, out.stdout
    assert re.search(r"the Foxglove client received [1-9]\d* messages/s", out.stdout), out.stdout

    (replay_bench,) = take("sh", r"benchmarks/replay\.py --speeds 1 10 100 1000$")
    out = r.run(replay_bench.replace("--speeds 1 10 100 1000", "--speeds 100"), timeout=300)
    assert re.search(r"100x: ready in \d\.\d+ s .* received [1-9]\d* of ", out.stdout), out.stdout

    # The architecture's promises: no OpenAPI in the core, no batch tooling in the server, and the
    # lint CI runs.
    for cmd in take("sh", r"^cargo tree "):
        assert r.run(cmd, timeout=300, ok=(0, 1)).stdout.strip() == "0", cmd
    for cmd in take("sh", r"^cargo clippy "):
        assert cmd in (ROOT / ".ci" / "run").read_text()

    # The Rust snippet of the architecture section is the crate's doctest (so `cargo test` runs it).
    lib = (ROOT / "sim" / "src" / "lib.rs").read_text()
    doctest = "\n".join(line.removeprefix("//!").removeprefix(" ") for line in lib.splitlines()
                         if line.startswith("//!") and not line.startswith("//! #"))
    rust_blocks = [body for lang, body in fenced_blocks(readme) if lang == "rust"]
    assert rust_blocks and all(body.strip() in doctest for body in rust_blocks)

    unclaimed = [steps[k] for k in range(len(steps)) if k not in done]
    assert not unclaimed, f"README commands no step runs: {unclaimed}"
