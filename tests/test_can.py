"""CAN sensor emulation across processes: udp_multicast inside a network namespace made
by the test with loopback alone up, so no frame can leave the machine."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from recordings.mcap_file import Recording
from sensors.can_emulator import can_sensors, sensor_samples
from twin.config import load_config
from twin.simulated_recording import record_simulation

ROOT = Path(__file__).resolve().parents[1]
VTRACK = [sys.executable, "-m", "twin.cli"]
GROUP = "239.74.163.2"


@pytest.fixture(scope="module")
def netns():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("CAN over udp_multicast is tested only inside a private network namespace: needs root and `ip`")
    name = f"vtrack-can-{uuid.uuid4().hex[:8]}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot create a network namespace here ({r.stderr.strip()})")
    try:
        for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"]):
            subprocess.run(["ip", "netns", "exec", name, *cmd], check=True, capture_output=True)
        yield ["ip", "netns", "exec", name]
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


@pytest.fixture(scope="module")
def source(tmp_path_factory, _session_cache):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        p = tmp_path_factory.mktemp("can") / "src.mcap"
        record_simulation(load_config(None), 1.0, p, "can")
        return p


@pytest.mark.parametrize("fd, rate, extra", [(True, 6400.0, ["--bitrate", "1e6", "--data-bitrate", "5e6"]),
                                             (False, 640.0, ["--bitrate", "1e6"])])
def test_a_separate_receiver_decodes_every_frame(netns, source, tmp_path, fd, rate, extra):
    dbc = tmp_path / "sensors.dbc"
    assert subprocess.run([*VTRACK, "can", "--dbc", str(dbc), *(["--fd"] if fd else [])], cwd=ROOT).returncode == 0
    rx = subprocess.Popen([*netns, sys.executable, str(ROOT / "tests" / "can_receiver.py"), str(dbc), "udp_multicast",
                           GROUP, "fd" if fd else "classic"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    line = rx.stdout.readline().strip()
    if line != "ready":
        rx.kill()
        raise AssertionError(f"the receiver did not start: {rx.communicate()[1][-2000:]}")
    log = tmp_path / "sent.blf"
    tx = subprocess.run([*netns, *VTRACK, "can", "--source", str(source), "--interface", "udp_multicast", "--channel", GROUP,
                         "--rate", str(rate), "--log", str(log), "--json", *(["--fd"] if fd else []), *extra],
                        capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert tx.returncode == 0, tx.stderr
    sent = json.loads(tx.stdout)
    got = json.loads(rx.communicate(timeout=60)[0].strip().splitlines()[-1])
    assert got["unknown"] == 0
    sensors = can_sensors()
    with Recording(source) as rec:
        _r, expected = sensor_samples(rec, sensors, rate)
    n_frames = sum(len(m["counter"]) for m in got["messages"].values())
    assert n_frames == sent["frames"]  # every frame arrived
    for s in sensors:
        m = got["messages"][s.message]
        c = np.array(m["counter"])
        assert np.all((np.diff(c) % 256) == 1), s.message  # counters continuous
        v = np.array(m["samples"])
        e = expected[s.message][: len(v)]
        assert len(v) >= 0.95 * rate  # about a second of samples
        assert np.all(np.abs(v - e) <= 0.5 * np.array(s.scale) * (1 + 1e-6)), s.message  # within half a bit
    import can

    assert sum(1 for _ in can.BLFReader(str(log))) == sent["frames"]


def test_plan_and_refusal(tmp_path, source):
    r = subprocess.run([*VTRACK, "can", "--plan", "--rate", "25600", "--json"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0
    rows = json.loads(r.stdout)
    assert [round(100 * p["load"]) for p in rows] == [1728, 477, 216]
    r = subprocess.run([*VTRACK, "can", "--source", str(tmp_path / "none.mcap")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "none.mcap" in r.stderr
    # the sensors at the DAQ's full rate on classic CAN: refused with the figure and what would fit
    log = tmp_path / "never.blf"
    r = subprocess.run([*VTRACK, "can", "--source", str(source), "--rate", "25600", "--log", str(log)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "1728 %" in r.stderr and "decimate by 22" in r.stderr and not log.exists()


def test_injected_faults_are_seen_by_the_receiver_and_in_the_log(netns, source, tmp_path):
    dbc = tmp_path / "sensors.dbc"
    assert subprocess.run([*VTRACK, "can", "--dbc", str(dbc)], cwd=ROOT).returncode == 0
    rx = subprocess.Popen([*netns, sys.executable, str(ROOT / "tests" / "can_receiver.py"), str(dbc), "udp_multicast",
                           GROUP, "classic"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert rx.stdout.readline().strip() == "ready"
    log = tmp_path / "faults.asc"
    tx = subprocess.run([*netns, *VTRACK, "can", "--source", str(source), "--interface", "udp_multicast", "--channel",
                         GROUP, "--rate", "640", "--log", str(log), "--json", "--seed", "7",
                         "--fault", "drop=0.05", "--fault", "bad_counter=0.01", "--fault", "bus_off=0.3:0.1",
                         "--fault", "stuck=W1_DYN:0.5:0.2", "--fault", "drift=W2_ABA:3000"],
                        capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert tx.returncode == 0, tx.stderr
    sent = json.loads(tx.stdout)
    got = json.loads(rx.communicate(timeout=60)[0].strip().splitlines()[-1])
    assert got["error_frames"] == 1 == sent["error_frames"]  # the bus-off announces itself
    n_rx = sum(len(m["counter"]) for m in got["messages"].values())
    assert n_rx == sent["frames"]
    assert n_rx < 0.87 * 5 * 640  # 0.1 s of bus-off and 5 % drops are missing
    for name, m in got["messages"].items():
        c = np.array(m["counter"])
        steps = np.diff(c) % 256
        assert np.sum(steps > 1) >= 10, name  # counter jumps: the dropped frames and the bus-off gap
        t = np.array(m["t"])
        assert np.max(np.diff(t)) > 0.09, name  # silence during the bus-off
    # the stuck dynamometer repeats one value for 0.2 s (about 128 samples): a run no live sensor has
    z = np.array(got["messages"]["W1_DYN"]["samples"])[:, 2]
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[np.nan], z, [np.nan]])) != 0))
    assert runs.max() >= 100
    assert np.array(got["messages"]["W1_ABA"]["samples"])[:, 2].std() > 0
    # the drifting clock: W2_ABA's frames fall behind W1_ABA's, by about 3000 ppm of the time
    a = np.array(got["messages"]["W1_ABA"]["t"])
    b = np.array(got["messages"]["W2_ABA"]["t"])
    assert b[-1] - a[-1] > 0.5 * 3000e-6 * 0.9
    # and the log holds what was put on the bus: the error frame and the frames sent
    import can

    logged = list(can.ASCReader(str(log)))
    assert sum(1 for f in logged if f.is_error_frame) == 1
    assert sum(1 for f in logged if not f.is_error_frame) == sent["frames"]


@pytest.mark.slow
def test_live_source_sends_the_frames_of_the_running_twin(netns, tmp_path, _session_cache):
    """`vtrack can --source live` against a real `vtrack run` (hub, solver process, zenoh),
    all inside the namespace: a receiving process decodes the frames, and they are the
    frames a file emulation of the run's own recording gives."""
    rate = 640.0
    dbc = tmp_path / "sensors.dbc"
    assert subprocess.run([*VTRACK, "can", "--dbc", str(dbc)], cwd=ROOT).returncode == 0
    env = dict(os.environ, PYTHONPATH=str(ROOT), VTRACK_CACHE=str(_session_cache))
    rx = subprocess.Popen([*netns, sys.executable, str(ROOT / "tests" / "can_receiver.py"), str(dbc), "udp_multicast",
                           GROUP, "classic"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                          env=env)
    assert rx.stdout.readline().strip() == "ready"
    log = tmp_path / "live.asc"
    tx = subprocess.Popen([*netns, *VTRACK, "can", "--source", "live", "--rig", "cantest", "--interface",
                           "udp_multicast", "--channel", GROUP, "--rate", str(rate), "--log", str(log), "--json",
                           # run alone in a fresh session, the twin first builds its modal basis (minutes)
                           "--wait", "280"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    rec = tmp_path / "run.mcap"
    # the twin at the rig's pace, as a DAQ under test sees it (unpaced, it bursts ahead of the
    # bus and a loaded machine drops live blocks - the emulator then reports gaps, rightly)
    run = subprocess.run([*netns, *VTRACK, "run", "--duration", "1.5", "--realtime", "--rig", "cantest", "--record",
                          str(rec), "--json"],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    out, err = tx.communicate(timeout=120)
    assert tx.returncode == 0, err
    sent = json.loads(out)
    got = json.loads(rx.communicate(timeout=60)[0].strip().splitlines()[-1])
    assert sent["stream_gaps"] == 0 and sent["lost_frames"] == 0
    assert sum(len(m["counter"]) for m in got["messages"].values()) == sent["frames"]
    sensors = can_sensors()
    with Recording(rec) as r:
        _r, expected = sensor_samples(r, sensors, rate)
    f0 = sent["first_frame"]
    settle = 0 if f0 == 0 else 64  # joined late: its converter starts from rest
    for s in sensors:
        m = got["messages"][s.message]
        c = np.array(m["counter"])
        assert c[0] == f0 % 256 and np.all((np.diff(c) % 256) == 1), s.message
        v = np.array(m["samples"])
        assert len(v) >= 0.9 * 1.5 * rate - f0
        e = expected[s.message][f0: f0 + len(v)]
        assert np.all(np.abs(v - e)[settle:] <= 0.5 * np.array(s.scale) * (1 + 1e-6)), s.message
