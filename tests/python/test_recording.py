"""MCAP recordings as a user makes and opens them: `mluas-server run --record FILE.mcap`, read
with Python's `mcap` reader (PyPI) and its protobuf decoder, as Foxglove, PlotJuggler or Rerun
would read the file. Every topic is there with a valid schema, one message per logged sample, in
sim time, and the chain's state is the one `timeseries.csv` logs, to the digit."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import tomllib
from collections import defaultdict
from pathlib import Path

import jsonschema
import pytest
from PIL import Image
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from conftest import BINARY, ROOT, metric

PER_SAMPLE = ["/chain/state", "/control", "/tf", "/mavs/poses", "/scene"]
PER_SAMPLE += [f"/mav{i}/telemetry" for i in range(1, 5)] + [f"/payload{j}/state" for j in range(1, 4)]
WELL_KNOWN = {
    "/tf": "foxglove.FrameTransforms",
    "/mavs/poses": "foxglove.PosesInFrame",
    "/scene": "foxglove.SceneUpdate",
    "/events": "foxglove.Log",
}


def record(tmp_path: Path, *args: str) -> tuple[Path, Path]:
    # The recording in the run's directory, which `run` makes (as the Recordings page does).
    out = tmp_path / "run"
    mcap = out / "run.mcap"
    cmd = [str(BINARY), "run", "--out", str(out), "--no-plots", "--record", str(mcap), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"→ {mcap}" in done.stdout, done.stdout
    return out, mcap


class JsonDecoder(McapDecoderFactory):
    """JSON topics, as any JSON-reading viewer decodes them."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def read(mcap: Path) -> tuple[dict, dict]:
    """Every message by topic as (log_time, schema, channel, decoded), and the file's metadata."""
    topics: dict = defaultdict(list)
    with mcap.open("rb") as f:
        reader = make_reader(f, decoder_factories=[JsonDecoder(), DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            topics[channel.topic].append((message.log_time, schema, channel, decoded))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return topics, metadata


def recover(mcap: Path) -> list:
    """What an unfinished file (no summary: its writer was killed) holds, as a reader recovers it:
    scanning its records in order up to where they stop, (topic, log_time, decoded JSON)."""
    channels, got = {}, []
    with mcap.open("rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    c = channels[record.channel_id]
                    decoded = json.loads(record.data) if c.message_encoding == "json" else None
                    got.append((c.topic, record.log_time, decoded))
        except (EndOfFile, RecordLengthLimitExceeded):
            pass  # the chunk being written when it was killed: cut short, its length not yet set
    return got


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory) -> tuple[Path, Path]:
    # 100 s at one sample every 50 ms: the paper's whole mission, 2,001 samples on each topic.
    return record(tmp_path_factory.mktemp("rec"), "--duration", "100", "--log-period", "0.05")


@pytest.fixture(scope="module")
def recorded_file(recorded_run) -> Path:
    return recorded_run[1]


@pytest.fixture(scope="module")
def recorded(recorded_run):
    out, mcap = recorded_run
    topics, metadata = read(mcap)
    with (out / "timeseries.csv").open() as f:
        rows = list(csv.DictReader(f))
    summary = json.loads((out / "summary.json").read_text())
    return topics, metadata, rows, summary


def test_every_topic_is_recorded_with_a_valid_schema_once_per_sample_in_sim_time(recorded):
    topics, metadata, rows, _ = recorded
    assert set(topics) == set(PER_SAMPLE) | {"/mission", "/events"}, sorted(topics)
    assert len(rows) == 2001
    for topic in PER_SAMPLE:
        got = topics[topic]
        if topic == "/scene":  # and, apart, the swoop with the mission
            got = [m for m in got if m[3].entities[0].id != "swoop"]
        assert len(got) == len(rows), (topic, len(got))
        times = [t for t, *_ in got]
        assert times == sorted(set(times)), f"{topic}: log times must rise"
        assert times == [round(float(r["t"]) * 1e9) for r in rows], f"{topic}: log time is sim time"
    for topic, name in WELL_KNOWN.items():
        assert {s.name for _, s, c, _ in topics[topic]} == {name}
        assert {(s.encoding, c.message_encoding) for _, s, c, _ in topics[topic]} == {("protobuf", "protobuf")}
    for topic in set(topics) - set(WELL_KNOWN):
        _, schema, channel, _ = topics[topic][0]
        assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json"), topic
        validator = jsonschema.Draft202012Validator(json.loads(schema.data))
        validator.check_schema(validator.schema)
        for _, _, _, msg in topics[topic][:: max(1, len(topics[topic]) // 50)]:
            validator.validate(msg)
    run = metadata["mluas.run"]
    assert int(run["samples"]) == len(rows) and float(run["duration_s"]) == 100.0
    assert tomllib.loads(run["scenario_toml"])["controller"] == "aismc"


def test_the_recorded_state_is_the_timeseries_to_the_digit(recorded):
    topics, _, rows, _ = recorded
    chain = [m for *_, m in topics["/chain/state"]]
    control = [m for *_, m in topics["/control"]]
    mavs = [[m for *_, m in topics[f"/mav{i}/telemetry"]] for i in range(1, 5)]
    payloads = [[m for *_, m in topics[f"/payload{j}/state"]] for j in range(1, 4)]
    names = ["x", "z", "theta1", "theta2", "theta3"]
    for k, row in enumerate(rows):
        c, u = chain[k], control[k]
        assert c["sim_time"] == float(row["t"]) and c["phase"] == row["phase"] and c["seq"] == k + 1
        vectors = {"": c["chain"]["position"], "_dot": c["chain"]["rate"], "_ref": c["reference"]["position"],
                   "_dot_ref": c["reference"]["rate"]}
        for suffix, v in vectors.items():
            got = [v["x"], v["z"], *v["theta"]]
            assert got == [float(row[n + suffix]) for n in names], (k, suffix)
        for prefix, v in {"e_": u["tracking_error"], "u_": u["control"], "rho_": u["disturbance"],
                          "eta_": u["adaptive_gains"], "sigma_": u["sliding_variable"]}.items():
            assert [v["x"], v["z"], *v["theta"]] == [float(row[prefix + n]) for n in names], (k, prefix)
        assert c["wind"] == [float(row["wind_x"]), float(row["wind_z"])]
        assert c["active_faults"] == int(row["faults_active"])
        for i in range(4):
            m = mavs[i][k]
            assert m["index"] == i + 1 and m["sim_time"] == c["sim_time"]
            assert m["thrust"] == float(row[f"f{i + 1}"]) and m["thrust_demand"] == float(row[f"f{i + 1}_demand"])
            assert m["thrust_applied"] == float(row[f"f{i + 1}_applied"])
            assert m["attitude"] == float(row[f"att{i + 1}"]) and m["attitude_setpoint"] == float(row["att_ref"])
        for j in range(3):
            p = payloads[j][k]
            assert p["beta"] == float(row[f"beta{j + 1}"]) and p["beta_rate"] == float(row[f"beta{j + 1}_dot"])
            assert p["mass"] == float(row[f"load{j + 1}"]) and p["attached"] == (p["mass"] > 0)
            if p["object"] is not None:
                assert [p["object"]["x"], p["object"]["z"]] == [float(row[f"object{j + 1}_x"]),
                                                               float(row[f"object{j + 1}_z"])]


def test_the_scene_draws_the_chain_where_its_telemetry_puts_it(recorded):
    topics, _, rows, summary = recorded
    k = len(rows) // 2
    _, _, _, tf = topics["/tf"][k]
    _, _, _, scene = topics["/scene"][k + 1]  # after the swoop
    mav1 = topics["/mav1/telemetry"][k][3]
    frames = {t.child_frame_id: t for t in tf.transforms}
    assert sorted(frames) == ["mav1", "mav2", "mav3", "mav4", "payload1", "payload2", "payload3"]
    assert all(t.parent_frame_id == "world" for t in tf.transforms)
    f1 = frames["mav1"].translation
    assert (f1.x, f1.y, f1.z) == (mav1["position"]["x"], 0.0, mav1["position"]["z"])
    entities = {e.id: e for e in scene.entities}
    assert set(entities) == {"chain", "objects", "reference"}
    chain = entities["chain"]
    assert (len(chain.cubes), len(chain.arrows), len(chain.spheres)) == (4, 4, 3)
    assert [(p.x, p.z) for p in chain.lines[0].points][0] == (f1.x, f1.z), "the links join the MAVs"
    poses = topics["/mavs/poses"][k][3]
    assert len(poses.poses) == 4 and poses.frame_id == "world"
    # The swoop goes out with the mission, at its start.
    swoop = [e for _, _, _, s in topics["/scene"] for e in s.entities if e.id == "swoop"]
    assert len(swoop) == 1 and len(swoop[0].lines[0].points) == len(topics["/mission"][0][3]["swoop_path"])
    # Every pick of summary.json is an event on /events, at its time.
    picks = [m for t, _, _, m in topics["/events"] if json.loads(m.message)["kind"] == "pick"]
    assert [json.loads(m.message)["t"] for m in picks] == [p["t"] for p in summary["picks"]]
    assert len(picks) == 3


def test_the_3d_topics_are_drawn_at_the_scene_rate_and_every_other_topic_at_every_sample(tmp_path):
    """At the default 10 ms, the 3-D topics have every second sample (50 Hz of sim time, the first of
    each 20 ms); asked for 100 Hz, every sample; a rate outside [1, 1000] Hz is refused by name."""
    three_d = ["/tf", "/mavs/poses", "/scene"]
    for args, step in ([], 2), (["--record-scene-rate", "100"], 1):
        out, mcap = record(tmp_path / str(step), "--duration", "10", *args)
        topics, metadata = read(mcap)
        times = [t for t, *_ in topics["/chain/state"]]
        assert len(times) == 1001 and times[-1] == 10_000_000_000
        for topic in three_d:
            got = [t for t, _, _, m in topics[topic] if topic != "/scene" or m.entities[0].id != "swoop"]
            assert got == times[::step], (topic, step, len(got))
        for topic in set(PER_SAMPLE) - set(three_d):
            assert len(topics[topic]) == len(times), topic
        assert float(metadata["mluas.run"]["scene_rate_hz"]) == (50.0 if step == 2 else 100.0)
    for bad in ("0", "1001", "nan", "fast"):
        done = subprocess.run([str(BINARY), "run", "--out", str(tmp_path / "bad"), "--record", str(tmp_path / "x.mcap"),
                               "--record-scene-rate", bad], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and "--record-scene-rate" in done.stderr, (bad, done.stderr)
        assert not (tmp_path / "x.mcap").exists()


def test_a_recording_that_cannot_be_written_is_refused_by_name_before_the_run(tmp_path):
    """It is written as the run steps: a file that cannot be made stops `run` before it starts
    (nothing run, nothing half-written), its path and cause said once."""
    out, bad = tmp_path / "run", tmp_path / "no-such-dir" / "run.mcap"
    cmd = [str(BINARY), "run", "--duration", "2", "--out", str(out), "--no-plots", "--record", str(bad)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == "", done
    assert done.stderr.count(str(bad)) == 1 and done.stderr.count("No such file") == 1, done.stderr
    assert not (out / "timeseries.csv").exists()


def test_a_served_run_is_recorded_across_runs_and_summarised_on_a_clean_stop(serve, tmp_path):
    mcap = tmp_path / "served.mcap"
    srv = serve("--record", str(mcap), "--time-scale", "20")
    srv.wait_for(lambda s: s["phase"] != "reach", timeout=30)
    assert srv.client.post("/api/v1/sim/reset").json()["run"] == 2
    srv.wait_for(lambda s: s["run"] == 2 and s["sim_time"] > 2.0)
    written = metric(srv, "mluas_record_samples_total")
    assert written > 100 and metric(srv, "mluas_record_open") == 1
    srv.stop()
    topics, _ = read(mcap)
    with mcap.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None, "a clean stop writes the summary"
    chain = topics["/chain/state"]
    assert len(chain) >= written
    runs = [m["run"] for *_, m in chain]
    assert runs == sorted(runs) and {1, 2} <= set(runs), "both runs, in order"
    times = [t for t, *_ in chain]
    assert times == sorted(times), "log times never go back, though the second run's sim time starts at 0"
    # At most record.rate (100 Hz) of wall time, and each sample the latest step's.
    wall = [m["wall_clock"] for *_, m in topics["/mav1/telemetry"]]
    assert len(wall) / (wall[-1] - wall[0]) <= 105, len(wall) / (wall[-1] - wall[0])
    # The 3-D topics at record.scene_rate (50 Hz of sim time): in each 20 ms of a run at most one
    # (a new run's first sample is drawn, 1 ms after the last run's).
    second = min(t for t, _, _, m in chain if m["run"] == 2)
    drawn = [t for t, *_ in topics["/tf"]]
    for part in ([t for t in drawn if t < second], [t for t in drawn if t >= second]):
        assert part and len({t // 20_000_000 for t in part}) == len(part), part
    assert len(drawn) > 0.3 * len(chain), len(drawn)
    missions = [m for *_, m in topics["/mission"]]
    assert [m["run"] for m in missions][:1] == [1] and 2 in [m["run"] for m in missions]
    kinds = [json.loads(m.message)["kind"] for *_, m in topics["/events"]]
    assert "phase_change" in kinds


def test_a_restarted_server_keeps_the_last_recording_beside_the_new_one(serve, tmp_path):
    mcap = tmp_path / "kept.mcap"
    for _ in range(2):
        srv = serve("--record", str(mcap))
        srv.wait_for(lambda s: s["sim_time"] > 0.5)
        srv.stop()
    for path in (mcap, tmp_path / "kept.mcap.1"):
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics.message_count > 50, path


def test_a_recording_killed_mid_run_is_readable_up_to_its_last_flush(serve, tmp_path):
    mcap = tmp_path / "killed.mcap"
    srv = serve("--record", str(mcap))
    srv.wait_for(lambda s: s["sim_time"] > 3.0)
    sim_time = srv.state()["sim_time"]
    srv.proc.send_signal(signal.SIGKILL)
    srv.proc.wait(timeout=10)
    got = recover(mcap)
    chain = [(t, m) for topic, t, m in got if topic == "/chain/state"]
    # At most the last second (FLUSH_EVERY) is lost, at 100 samples a second.
    assert len(chain) >= 100 * (sim_time - 1.5), (len(chain), sim_time)
    assert chain[-1][1]["sim_time"] >= sim_time - 1.5
    assert [t for t, _ in chain] == sorted(t for t, _ in chain)


def test_a_record_file_that_cannot_be_created_stops_serve_with_its_name(tmp_path):
    bad = tmp_path / "no-such-dir" / "x.mcap"
    done = subprocess.run([str(BINARY), "serve", "--no-zenoh", "--no-mavlink", "--http-listen", "127.0.0.1:0",
                           "--record", str(bad)], capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done
    assert "record.path" in done.stderr and str(bad) in done.stderr, done.stderr
    for key in ("rate", "scene_rate"):
        rate = subprocess.run([str(BINARY), "serve", "--print-config", "--config", "/dev/stdin"],
                              input=f"[record]\n{key} = 0\n", capture_output=True, text=True, timeout=30)
        assert rate.returncode == 2 and f"record.{key}" in rate.stderr, rate.stderr


def test_rerun_imports_the_recording_topic_for_topic(recorded_file, tmp_path):
    """Rerun's own MCAP import (`rerun mcap check`, `rerun mcap convert`, PyPI's rerun-sdk) takes
    every topic: none flagged, each an entity of the .rrd it makes."""
    rerun = Path(sys.executable).parent / "rerun"
    check = subprocess.run([str(rerun), "mcap", "check", str(recorded_file)], capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stderr
    rows = re.findall(r"^(\w+)\s+\d+\s+\d+\s+(/\S+)\s", check.stdout, re.M)
    assert {t for _, t in rows} == set(PER_SAMPLE) | {"/mission", "/events"}, check.stdout
    assert {s for s, _ in rows} == {"ok"}, check.stdout
    rrd = tmp_path / "run.rrd"
    subprocess.run([str(rerun), "mcap", "convert", str(recorded_file), "-o", str(rrd)], check=True, capture_output=True,
                   timeout=300)
    stats = subprocess.run([str(rerun), "rrd", "stats", str(rrd)], check=True, capture_output=True, text=True, timeout=300)
    entities = set(re.findall(r"^(/[\w/]+): \d+$", stats.stdout, re.M))
    assert set(PER_SAMPLE) <= entities, stats.stdout


def test_rerun_shows_the_recording_as_the_recordings_page_pictures_it(recorded_file, tmp_path):
    """The Recordings page's picture of Rerun, made here so it stays current: Rerun's own viewer
    (PyPI's rerun-sdk) opening the file in a window under Xvfb, drawn by Mesa's software Vulkan, its
    `--screenshot-to` taken once the file is loaded: the events as a log, every topic a stream. Its analytics are off (a config of its own)."""
    rerun = Path(sys.executable).parent / "rerun"
    # RUST_LOG=error: its warnings (a container, a software GPU) would show as notices in the picture.
    env = {**os.environ, "XDG_CONFIG_HOME": str(tmp_path / "config"), "XDG_RUNTIME_DIR": str(tmp_path),
           "RUST_LOG": "error"}
    subprocess.run([str(rerun), "analytics", "disable"], check=True, capture_output=True, env=env, timeout=60)
    raw = tmp_path / "rerun.png"
    shown = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", str(rerun), "--screenshot-to", str(raw),
                            "--window-size", "1400x900", str(recorded_file)],
                           capture_output=True, text=True, env=env, timeout=300)
    assert shown.returncode == 0 and raw.exists(), shown.stderr[-2000:]
    with Image.open(raw) as im:
        assert im.size[0] >= 1400 and im.size[1] >= 900, im.size
        small = im.convert("RGB").resize((1400, 900), Image.LANCZOS)
    # Something drawn: the dark theme's few colours and the file's text and streams, not a blank window.
    assert len(small.getcolors(1 << 20) or []) > 1000
    small.save(ROOT / "docs" / "rerun.png", optimize=True)
