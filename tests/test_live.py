"""The live twin with real processes: solver backend, zenoh, subscribers, MCAP."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from recordings.mcap_file import Recording
from twin.bus import free_loopback_endpoint

ROOT = Path(__file__).resolve().parents[1]
VTRACK = [sys.executable, "-m", "twin.cli"]



def _probe(endpoint: str, rig: str, slow: float = 0.0) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, str(ROOT / "tests" / "bus_probe.py"), endpoint, rig, str(slow)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.stdout.readline().strip() == "ready"
    return p


def _probe_result(p: subprocess.Popen) -> dict:
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=30)
    return json.loads(out.strip().splitlines()[-1])


def test_run_publishes_every_sample_and_records_the_same_bytes(tmp_path):
    ep = free_loopback_endpoint()
    probe = _probe(ep, "vtrack1")
    rec = tmp_path / "r.mcap"
    try:
        r = subprocess.run([*VTRACK, "run", "--duration", "2", "--record", str(rec), "--connect", ep, "--run", "e2e",
                            "--json"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        summary = json.loads(r.stdout)
        time.sleep(0.5)
    finally:
        stats = _probe_result(probe)
    stats.pop("_order")
    assert summary["solver"]["started_here"]
    expected = {"wheel1/dynamometer", "wheel2/dynamometer", "wheel1/axlebox", "wheel2/axlebox", "track/s075/rail",
                "wheel1/position", "wheel2/position"}
    assert set(stats) == expected
    for name, st in stats.items():
        assert st["gaps"] == 0, name
        assert st["samples"] == 2 * 25600, (name, st["samples"])  # duration x DAQ rate
        assert st["key"] == f"vtrack/vtrack1/e2e/{name}"
    with Recording(rec) as f:
        assert not f.recovered
        assert set(f.instruments) == expected
        assert f.metadata["vtrack.run"]["source"] == "simulated"
        assert json.loads(f.metadata["vtrack.run"]["condition"])["preload_n"] == 4500.0
        assert json.loads(f.metadata["vtrack.sensors"]["W1_DYN_Z"])["sensitivity_v_per_unit"] == 1e-3
        assert "config_toml" in f.metadata["vtrack.rig"]
        for name in expected:
            shas = [hashlib.sha256(d).hexdigest() for _t, _lt, d in f.messages(name)]
            assert shas == stats[name]["sha"], name  # bit-exact: what was published is what is recorded
            t, v, _c = f.read(name, 0.5, 0.75)
            assert t.size == 6400 and abs(t[0] - 0.5) < 1e-9
    # the mcap library's own reader (what `mcap info` uses) sees channels and schemas
    from mcap.reader import make_reader

    with open(rec, "rb") as fh:
        s = make_reader(fh).get_summary()
    assert {c.topic for c in s.channels.values()} == expected
    assert {sc.name for sc in s.schemas.values()} == {"vtrack.InstrumentBlock"}
    assert {sc.encoding for sc in s.schemas.values()} == {"protobuf"}


def _default_sigint() -> None:
    # a test runner started in the background of a shell has SIGINT ignored, and a child
    # inherits that: give the run the handler an interactive Ctrl-C would meet
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_long_run(tmp_path: Path, ep: str, rec: Path) -> subprocess.Popen:
    return subprocess.Popen([*VTRACK, "run", "--duration", "60", "--record", str(rec), "--connect", ep, "--run", "long"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            preexec_fn=_default_sigint)


def _wait_for_data(rec: Path, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if rec.exists() and rec.stat().st_size > 3_000_000:
            return
        time.sleep(0.2)
    raise AssertionError("the run recorded nothing")


def _solver_pid(ep: str) -> int:
    from twin.bus import open_session

    s = open_session("client", connect=[ep])
    try:
        for r in s.get("vtrack/vtrack1/solver/info", timeout=2.0):
            return int(json.loads(r.ok.payload.to_bytes())["pid"])
    finally:
        s.close()
    raise AssertionError("no solver answered")


def test_killed_solver_is_reported_and_the_recording_survives(tmp_path):
    ep = free_loopback_endpoint()
    probe = _probe(ep, "vtrack1")
    rec = tmp_path / "k.mcap"
    try:
        run = _start_long_run(tmp_path, ep, rec)
        _wait_for_data(rec)
        os.kill(_solver_pid(ep), signal.SIGKILL)
        out, err = run.communicate(timeout=60)
    finally:
        _probe_result(probe)
    assert run.returncode == 1
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("vtrack run long:")]
    assert len(lines) == 1 and "solver process died mid-run" in lines[0], err
    with Recording(rec) as f:
        assert not f.recovered  # finished properly despite the solver's death
        n = f.instruments["wheel1/dynamometer"].n_messages
        assert n >= 5
        t, v, _ = f.read("wheel1/dynamometer")
        assert t.size == n * 2560 and abs(v[:, 2].mean() - 4500) < 100


@pytest.mark.slow
def test_sigint_finishes_the_file_and_sigkill_leaves_it_recoverable(tmp_path):
    ep = free_loopback_endpoint()
    probe = _probe(ep, "vtrack1")
    try:
        a = tmp_path / "int.mcap"
        run = _start_long_run(tmp_path, ep, a)
        _wait_for_data(a)
        run.send_signal(signal.SIGINT)
        run.communicate(timeout=60)
        assert run.returncode == 130
        with Recording(a) as f:
            assert not f.recovered and f.instruments["wheel1/dynamometer"].n_messages >= 5
        b = tmp_path / "kill.mcap"
        run = _start_long_run(tmp_path, ep, b)
        _wait_for_data(b, timeout=60)
        time.sleep(1.0)
        run.kill()
        run.communicate(timeout=30)
        # the orphaned solver (its parent is gone) is told to exit
        from twin.bus import open_session

        s = open_session("client", connect=[ep])
        list(s.get("vtrack/vtrack1/solver/exit", timeout=2.0))
        s.close()
    finally:
        _probe_result(probe)
    with Recording(b) as f:
        assert f.recovered  # no summary: read by streaming
        n_read = f.instruments["wheel1/dynamometer"].n_messages
        assert n_read >= 5
    out = tmp_path / "fixed.mcap"
    r = subprocess.run([*VTRACK, "recover", str(b), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with Recording(out) as f:
        assert not f.recovered and f.instruments["wheel1/dynamometer"].n_messages == n_read
        assert "vtrack.run" in f.metadata


def test_authentication_refuses_an_unauthenticated_client(tmp_path):
    from twin.bus import open_session

    creds = tmp_path / "users.txt"
    creds.write_text("rig:s3cret\n")
    ep = free_loopback_endpoint()
    router = open_session("router", listen=[ep], credentials_file=creds, user="rig", password="s3cret")
    try:
        q = router.declare_queryable("vtrack/vtrack1/solver/info", lambda q: q.reply(q.key_expr, b'{"pid": 1}'))
        with pytest.raises(Exception):
            open_session("client", connect=[ep])
        with pytest.raises(Exception):
            open_session("client", connect=[ep], user="rig", password="wrong")
        good = open_session("client", connect=[ep], user="rig", password="s3cret")
        replies = [r.ok.payload.to_bytes() for r in good.get("vtrack/vtrack1/solver/info", timeout=2.0) if r.ok]
        assert replies == [b'{"pid": 1}']
        good.close()
        q.undeclare()
    finally:
        router.close()


def test_run_bad_input(tmp_path):
    rec = tmp_path / "exists.mcap"
    rec.write_bytes(b"keep me")
    r = subprocess.run([*VTRACK, "run", "--duration", "1", "--record", str(rec)], capture_output=True, text=True)
    assert r.returncode == 2 and "exists" in r.stderr and rec.read_bytes() == b"keep me"
    r = subprocess.run([*VTRACK, "run", "--duration", "-1"], capture_output=True, text=True)
    assert r.returncode == 2 and "--duration" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[condition]\nspeed_m_per_s = 20.0\n")
    r = subprocess.run([*VTRACK, "run", "--config", str(bad), "--duration", "1"], capture_output=True, text=True)
    assert r.returncode == 2 and "speed" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_run_uses_a_solver_already_on_the_bus_and_paces_to_the_wall_clock(tmp_path):
    ep = free_loopback_endpoint()
    solver = subprocess.Popen([*VTRACK, "solver", "--listen", ep], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True)
    try:
        t0 = time.monotonic()
        while True:  # started by hand, as on another machine: wait until it answers
            try:
                if _solver_pid(ep) == solver.pid:
                    break
            except Exception:  # noqa: BLE001 (not listening yet)
                pass
            assert time.monotonic() - t0 < 60, "the solver never answered"
            time.sleep(0.2)
        r = subprocess.run([*VTRACK, "run", "--duration", "1.5", "--realtime", "--connect", ep, "--run", "rt", "--json"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        assert not s["solver"]["started_here"] and s["solver"]["pid"] == solver.pid
        # paced: never ahead of the wall clock (the bare solver runs about 2x real time on an idle
        # machine; under CI load it may fall behind, which pacing cannot and need not fix)
        assert 0.2 < s["streaming_real_time_factor"] <= 1.03, s
        from twin.bus import open_session

        ses = open_session("client", connect=[ep])
        info = [json.loads(x.ok.payload.to_bytes()) for x in ses.get("vtrack/vtrack1/solver/info", timeout=2.0)][0]
        ses.close()
        assert info["model"]["track_modes"] > 1000 and info["model"]["output_rate_hz"] == 51200.0
        assert solver.poll() is None  # the run leaves a solver it did not start running
    finally:
        solver.terminate()
        solver.wait(timeout=30)
    assert solver.returncode == 0


def test_monitor_logs_every_instrument_to_rerun(tmp_path):
    ep = free_loopback_endpoint()
    run = subprocess.Popen([*VTRACK, "run", "--duration", "2", "--listen", ep, "--run", "mon"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rrd = tmp_path / "live.rrd"
    try:
        m = subprocess.run([*VTRACK, "monitor", "--connect", ep, "--rrd", str(rrd), "--idle-exit", "3", "--json"],
                           capture_output=True, text=True, timeout=300)
    finally:
        run.wait(timeout=300)
    assert m.returncode == 0, m.stderr
    stats = json.loads(m.stdout)
    assert set(stats["blocks"]) == {"wheel1/dynamometer", "wheel2/dynamometer", "wheel1/axlebox", "wheel2/axlebox",
                                    "track/s075/rail", "wheel1/position", "wheel2/position"}
    assert all(n >= 5 for n in stats["blocks"].values()) and not stats["gaps"]
    assert stats["spectra"] >= 5
    assert rrd.stat().st_size > 1_000_000
    assert rrd.read_bytes()[:4] == b"RRF2"  # rerun's file magic


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """A 2 s recording of the nominal run, shared by the replay tests."""
    d = tmp_path_factory.mktemp("rec")
    rec = d / "run.mcap"
    ep = free_loopback_endpoint()
    r = subprocess.run([*VTRACK, "run", "--duration", "2", "--record", str(rec), "--listen", ep, "--run", "orig"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return rec


def test_replay_sends_the_recorded_bytes_in_order_with_the_recorded_timing(recorded_run):
    ep = free_loopback_endpoint()
    probe = _probe(ep, "vtrack1")
    try:
        r = subprocess.run([*VTRACK, "replay", str(recorded_run), "--connect", ep, "--lossless", "--json"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["latency_qos"] == "not requested"  # opt-in (--latency-qos)
        time.sleep(0.5)
    finally:
        stats = _probe_result(probe)
    order = stats.pop("_order")
    with Recording(recorded_run) as f:
        recorded = [(t, hashlib.sha256(d).hexdigest(), lt) for t, lt, d in f.messages()]
    assert [(o[0], o[1]) for o in order] == [(t, h) for t, h, _ in recorded]  # same messages, order, bytes
    assert all(st["key"].startswith("vtrack/vtrack1/orig/") for st in stats.values())  # the live run's keys
    import numpy as np

    gaps_rx = np.diff([o[2] for o in order])
    gaps_rec = np.diff([lt for _t, _h, lt in recorded]) / 1e9
    err_ms = np.abs(gaps_rx - gaps_rec) * 1e3
    # gaps as the subscriber sees them (its own scheduling and the VM's stalls included, so a tail
    # percentile here measures the machine's load, not the replay; p99 and max over many runs on an
    # idle machine are in BENCHMARKS.md, bench/replay_timing.py). An unpaced replay has gap errors
    # of the whole recorded gap; a replay that drifts has arrival offsets that walk away.
    assert np.median(err_ms) < 0.3, np.percentile(err_ms, [50, 95, 99, 100])
    offs_rx = np.array([o[2] for o in order]) - order[0][2]
    offs_rec = (np.array([lt for _t, _h, lt in recorded]) - recorded[0][2]) / 1e9
    drift_ms = np.abs(offs_rx - offs_rec) * 1e3
    # a replay paced at the wrong rate walks away linearly: the slope of arrival against
    # recorded offset; a stall of the loaded machine shifts a stretch by a few ms without
    # a slope (a 2 s recording beside two busy processes: median 3.1 ms, over the 2 ms
    # asserted before; passes with two spinning processes beside it)
    slope = np.polyfit(offs_rec, offs_rx, 1)[0]
    assert abs(slope - 1.0) < 0.005 and np.median(drift_ms) < 10.0 and \
        abs(offs_rx[-1] - offs_rec[-1]) < 0.02 * offs_rec[-1] + 0.005, (slope, np.percentile(drift_ms, [50, 95, 100]))


def test_replay_speed_and_bad_input(recorded_run, tmp_path):
    ep = free_loopback_endpoint()
    t = time.monotonic()
    r = subprocess.run([*VTRACK, "replay", str(recorded_run), "--listen", ep, "--speed", "4", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["messages"] == 7 * 20 and abs(s["span_s"] - 1.9) < 1e-6
    assert time.monotonic() - t > 1.9 / 4
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not mcap")
    r = subprocess.run([*VTRACK, "replay", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "bad.mcap" in r.stderr
    r = subprocess.run([*VTRACK, "replay", str(recorded_run), "--speed", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "--speed" in r.stderr


def test_replay_reads_the_file_as_it_goes_not_all_at_once(recorded_run):
    import tracemalloc

    from twin.replay import replay

    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        s = replay(recorded_run, speed=1.0, listen=[free_loopback_endpoint()], progress=False)
        _now, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    size = recorded_run.stat().st_size
    assert s["messages"] == 7 * 20
    # the old replay held every message (the whole file); now 0.2 s ahead (a tenth of
    # this 2 s file) plus the chunk being read
    assert peak < 0.3 * size, (peak, size)


def test_replay_of_a_file_damaged_mid_way_publishes_what_precedes_and_exits_2(recorded_run, tmp_path):
    from mcap.reader import make_reader

    with open(recorded_run, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    mid = chunks[len(chunks) // 2]
    data = bytearray(recorded_run.read_bytes())
    # garbage over the first record header of a chunk half way through (the chunk's own
    # header is 49 bytes, uncompressed); the summary still indexes it
    at = mid.chunk_start_offset + 49
    data[at:at + 16] = b"\xff" * 16
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(data))
    ep = free_loopback_endpoint()
    probe = _probe(ep, "vtrack1")
    try:
        r = subprocess.run([*VTRACK, "replay", str(bad), "--connect", ep, "--lossless", "--speed", "4"],
                           capture_output=True, text=True, timeout=120)
        time.sleep(0.5)
    finally:
        stats = _probe_result(probe)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "damaged.mcap" in r.stderr and "damaged after" in r.stderr
    received = len(stats.pop("_order"))
    assert 0 < received < 7 * 20  # what precedes the damage went out
