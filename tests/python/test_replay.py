"""`mluas-server replay FILE.mcap` as a Foxglove user drives it, over a real socket with the tests'
own client of the Foxglove WebSocket protocol: every channel of the file advertised as recorded,
messages byte for byte at their log times and at the chosen speed, pause, seek (with what shows the
new moment sent first), speed, the end, a late subscriber's first view, an unfinished recording,
and bad files, flags and requests refused clearly."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import httpx
import pytest
from conftest import BINARY
from foxglove_helpers import PLAYBACK_CONTROL, Foxglove
from replay_helpers import S, file_messages, record, replay


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """A 30 s headless run recorded every 0.05 s."""
    return record(tmp_path_factory.mktemp("replay"))


def test_a_recording_replays_as_recorded_at_its_speed_with_pause_seek_and_end(recording):
    want = file_messages(recording)
    first = min(t for msgs in want.values() for t, _ in msgs)
    last = max(t for msgs in want.values() for t, _ in msgs)
    with replay(recording, "--paused") as (ready, _):
        assert (ready["start_ns"], ready["end_ns"]) == (first, last)
        assert ready["channels"] == len(want) and ready["messages"] == sum(map(len, want.values()))
        fg = Foxglove(ready["foxglove"])
        assert {"playbackControl", "time"} <= set(fg.info["capabilities"])
        ns = lambda t: t["sec"] * S + t["nsec"]  # noqa: E731
        assert (ns(fg.info["dataStartTime"]), ns(fg.info["dataEndTime"])) == (first, last)
        assert set(fg.channels) == set(want), "every channel of the file"
        fg.subscribe("/chain/state", "/scene")
        fg.read_for(0.3)
        assert fg.messages["/chain/state"] == want["/chain/state"][:1], "paused at the start: its first moment"
        t0 = time.monotonic()
        assert fg.control("play", speed=4.0)["status"] == "playing"
        fg.read_for(2.0)
        wall = time.monotonic() - t0
        got = fg.messages["/chain/state"]
        assert got == want["/chain/state"][:len(got)], "byte for byte, at the recorded log times, in order"
        span = (got[-1][0] - first) / S
        assert 0.75 * 4 * wall <= span <= 1.1 * 4 * wall, f"{span:.2f} s of the run in {wall:.2f} s at 4x"
        assert fg.times and fg.times == sorted(fg.times), "the server's time follows the playhead"

        paused = fg.control("pause", speed=4.0)
        assert paused["status"] == "paused" and not paused["did_seek"]
        fg.read_for(0.3)  # what was on its way
        n, held = len(fg.messages["/chain/state"]), fg.times[-1]
        fg.read_for(1.0)
        assert len(fg.messages["/chain/state"]) == n, "nothing sent while paused"
        assert all(t == held for t in fg.times[-3:])

        mid = first + 12 * S + 12_345
        seeked = fg.control("pause", speed=4.0, seek=mid)
        assert (seeked["status"], seeked["time"], seeked["did_seek"]) == ("paused", mid, True)
        fg.read_for(0.5)
        before = [m for m in want["/chain/state"] if m[0] < mid]
        assert fg.messages["/chain/state"][n:] == [before[-1]], "the last state before the seek, once"
        scene_at = [t for t, _ in fg.messages["/scene"][-2:]]
        assert scene_at[-1] == [t for t, _ in want["/scene"] if t < mid][-1]
        assert scene_at[0] == want["/mission"][0][0], "the swoop drawn with the mission, sent again"

        n = len(fg.messages["/chain/state"])
        playing = fg.control("play", speed=50.0)
        assert (playing["status"], playing["speed"]) == ("playing", 50.0) and playing["time"] >= mid
        fg.read_until(lambda: any(p["status"] == "ended" for p in fg.playback), timeout=10, what="the end")
        fg.read_for(0.3)  # the SDK sends its control and data queues in no set order: the last messages may follow
        end = next(p for p in fg.playback if p["status"] == "ended")
        assert end["time"] == last and end["request_id"] is None
        after = fg.messages["/chain/state"][n:]
        assert after == [m for m in want["/chain/state"] if m[0] >= mid], "from the seek to the end, none lost"
        again = fg.control("play", speed=1.0)
        assert again["status"] == "playing" and again["time"] < first + S, "ended, play starts over"
        fg.close()


def test_a_late_subscriber_sees_the_moment_it_joins_and_a_bad_request_harms_no_one(recording):
    want = file_messages(recording)
    with replay(recording, "--paused") as (ready, _):
        a = Foxglove(ready["foxglove"])
        at = ready["start_ns"] + 20 * S
        assert a.control("pause", seek=at)["time"] == at
        a.read_for(0.3)  # the seek settled: what shows its moment sent to those subscribed (none)
        b = Foxglove(ready["foxglove"])
        b.subscribe("/mav2/telemetry", "/mission")
        b.read_for(0.5)
        assert b.messages["/mav2/telemetry"] == [[m for m in want["/mav2/telemetry"] if m[0] <= at][-1]], "up to the moment, it included"
        assert b.messages["/mission"] == want["/mission"][:1]
        assert a.messages["/mav2/telemetry"] == [], "sent to the one who joined, not to everyone"
        # A request that is not one (a command byte of 7, a body cut short): refused, nothing else.
        a.ws.send_binary(bytes([PLAYBACK_CONTROL, 7]) + bytes(17))
        a.ws.send_binary(bytes([PLAYBACK_CONTROL, 0, 0]))
        assert b.control("play", speed=2.0)["status"] == "playing"
        b.read_until(lambda: len(b.messages["/mav2/telemetry"]) >= 5, what="playing on")
        a.close()
        b.close()


def test_a_recording_its_server_was_killed_writing_replays_up_to_its_last_flush(serve, tmp_path):
    mcap = tmp_path / "killed.mcap"
    srv = serve("--record", str(mcap), "--time-scale", "4")
    srv.wait_for(lambda s: s["sim_time"] > 10.0)
    srv.proc.send_signal(signal.SIGKILL)
    srv.proc.wait(timeout=5)
    with replay(mcap, "--paused") as (ready, stderr):
        assert ready["messages"] > 100 and ready["end_ns"] - ready["start_ns"] > 5 * S
        fg = Foxglove(ready["foxglove"])
        assert "/chain/state" in fg.channels
        fg.close()
        # The dashboard's state of a served run, at its last flushed sample.
        api = httpx.Client(base_url=ready["dashboard"], timeout=5)
        api.post("/api/v1/replay/seek", json={"time_s": ready["end_ns"] / S})
        st = api.get("/api/v1/state").json()
        assert st["sim_time"] > 5.0 and st["run"] == 1 and st["thrust_limit"] == 15.0
        assert st["wall_clock"] > 1.7e9, "a served run's samples carry the time the loop published them"
        assert st["mission"]["object"]["x"] == 12.5 and st["mode"] == "paused" and st["exit_status"] is None


def test_bad_files_and_flags_are_refused_by_name(tmp_path, recording):
    def refused(*args: str) -> str:
        r = subprocess.run([str(BINARY), "replay", *args], capture_output=True, text=True, timeout=30)
        assert r.returncode == 2, (r.returncode, r.stderr)
        return r.stderr

    assert "none.mcap" in refused(str(tmp_path / "none.mcap"))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(bytes(range(256)) * 4)
    assert "junk.mcap: not a readable MCAP file" in refused(str(junk))
    for speed in ("0", "-1", "nan", "1001"):
        assert "--speed: must be in (0, 1000]" in refused(str(recording), f"--speed={speed}", "--foxglove", "127.0.0.1:0")
    with replay(recording, "--paused") as (ready, _):
        port = ready["foxglove"].rsplit(":", 1)[1]
        assert f"cannot listen on 127.0.0.1:{port}" in refused(str(recording), "--foxglove", f"127.0.0.1:{port}")


def test_a_client_that_cannot_keep_up_keeps_its_connection_at_any_speed(recording):
    # The server's time goes on the SDK's control queue, which closes a client it fills: sent at
    # most every 50 ms, not once per batch of messages (at 100x on a 100 s recording that closed
    # the client within a second).
    with replay(recording, "--paused") as (ready, _):
        fg = Foxglove(ready["foxglove"])
        fg.subscribe(*fg.channels)
        fg.read_for(0.3)
        times = len(fg.times)
        t0 = time.monotonic()
        fg.control("play", speed=1000.0)
        fg.read_until(lambda: any(p["status"] == "ended" for p in fg.playback), what="the end")
        wall = time.monotonic() - t0
        assert len(fg.times) - times <= 3 + wall / 0.05, (len(fg.times) - times, wall)
        assert fg.control("pause")["status"] == "ended", "still connected, and at the end"
        fg.close()
