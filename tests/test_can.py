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
from recordings.simulated import record_simulation
from sensors.can_emulator import can_sensors, sensor_samples
from twin.config import load_config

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
