"""A rig team's first hour with vtrack (issue 20): every command as a newcomer runs it,
in a subprocess, wrong turns included - each ends in the documented result, or in one
line naming the problem and the fix with exit code 2.

One short simulated recording (1 s: wheel 2 passes the rail sensor's sleeper about
0.85 s in) is shared by the module; the rest is synthetic CSV exports of a few tenths
of a second, which need no physics."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from recordings.mcap_file import Recording
from recordings.measured import Signals

ROOT = Path(__file__).resolve().parents[1]
VTRACK = [sys.executable, "-m", "twin.cli"]
FS = 25600.0


def vtrack(*args: str, cwd: Path | None = None, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*VTRACK, *map(str, args)], capture_output=True, text=True, cwd=cwd or ROOT,
                          timeout=timeout, env=dict(os.environ, PYTHONPATH=str(ROOT)), **kw)


def one_line_exit_2(r: subprocess.CompletedProcess, *needles: str) -> None:
    """The contract for bad input: exit 2, one line on stderr, no traceback, naming it."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr[-3000:])
    assert "Traceback" not in r.stderr and len(lines) >= 1, r.stderr
    last = lines[-1]
    assert last.startswith("vtrack: error: "), r.stderr
    for n in needles:
        assert n in last, (n, last)


@pytest.fixture(scope="module")
def rec(tmp_path_factory, _session_cache) -> Path:
    from twin.simulated_recording import record_simulation
    from twin.config import load_config

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        p = tmp_path_factory.mktemp("first-hour") / "r.mcap"
        record_simulation(load_config(None), 1.0, p, "r")
        return p


def rig_signals(duration_s: float = 0.2, fz_n: float = 4500.0, wobble_n: float = 20.0) -> Signals:
    """Every rig channel (21) of a plausible measurement, SI units, at 25.6 kHz."""
    n = int(duration_s * FS)
    t = np.arange(n) / FS
    sig = Signals(FS)
    for k in (1, 2):
        sig.channels[f"W{k}_DYN_X"] = -230.0 + 0 * t
        sig.channels[f"W{k}_DYN_Y"] = -100.0 + 0 * t
        sig.channels[f"W{k}_DYN_Z"] = fz_n + wobble_n * np.sin(2 * np.pi * 60 * t)
        for j, ax in enumerate("XYZ"):
            sig.channels[f"W{k}_ABA_{ax}"] = 2.0 * np.sin(2 * np.pi * (300 + 100 * j) * t)
    for j, ax in enumerate("XYZ"):
        sig.channels[f"S075_RAIL_{ax}"] = 5.0 * np.sin(2 * np.pi * (1000 + 200 * j) * t)
    C = 4 * np.pi
    for k in (1, 2):
        s = (0.5 + 3.61 * t + (k - 1) * C / 2) % C
        sig.channels[f"W{k}_POS_ARC"] = s
        sig.channels[f"W{k}_POS_SLEEPER"] = np.floor(s / C * 100) + 1
        sig.channels[f"W{k}_POS_LAP"] = 0 * t
    for name in sig.channels:
        sig.units[name] = {"DYN": "N", "ABA": "m/s^2", "RAIL": "m/s^2", "ARC": "m"}.get(name.split("_")[1]
                                                                                     if "_POS_" not in name else
                                                                                     name.split("_")[2], "1")
    return sig


def write_export(path: Path, sig: Signals) -> Path:
    from recordings.csv_format import write_csv

    write_csv(sig, path)
    return path


# --- item 1: a map file adds to the rig names; values must fit the channel ------------------

def test_a_map_adds_to_the_rig_names_and_a_wrong_unit_is_refused(tmp_path):
    sig = rig_signals()
    sig.channels["Fz wheel 1"] = sig.channels.pop("W1_DYN_Z")  # the data is in N
    sig.units["Fz wheel 1"] = "N"
    sig.channels["Temperature"] = 21.0 + 0 * sig.channels["W1_DYN_X"]
    sig.units["Temperature"] = "degC"
    csv = write_export(tmp_path / "custom.csv", sig)
    bad_map = tmp_path / "map.toml"
    bad_map.write_text('[[channel]]\nsource = "Fz wheel 1"\nname = "W1_DYN_Z"\nunit = "kN"\n')
    r = vtrack("import", csv, "--map", bad_map, "--out", tmp_path / "bad.mcap")
    # a mean Fz of 4.5 MN is beyond the rig's 0-7500 N preload range: refused, the unit named
    one_line_exit_2(r, "custom.csv", "Fz wheel 1", "W1_DYN_Z", "7500 N", 'unit = "N"')
    assert not (tmp_path / "bad.mcap").exists()

    good_map = tmp_path / "good.toml"
    good_map.write_text('[[channel]]\nsource = "Fz wheel 1"\nname = "W1_DYN_Z"\nunit = "N"\n')
    out = tmp_path / "good.mcap"
    r = vtrack("import", csv, "--map", good_map, "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert len(s["kept"]) == 21 and s["kept"]["Fz wheel 1"] == "W1_DYN_Z"  # the map's, and the 20 rig names
    assert s["skipped"] == ["Temperature"]
    with Recording(out) as f:
        assert len(f.instruments) == 7
        _t, v, _c = f.read("wheel1/dynamometer")
        assert v[:, 2].mean() == pytest.approx(4500.0, abs=1.0)
    r = vtrack("import", csv, "--map", good_map, "--out", tmp_path / "text.mcap")
    assert r.returncode == 0 and "skipped 1 channel, " in r.stdout and "Temperature" in r.stdout, r.stdout


def test_a_map_naming_a_channel_the_export_lacks_is_refused(tmp_path):
    csv = write_export(tmp_path / "x.csv", rig_signals())
    m = tmp_path / "map.toml"
    m.write_text('[[channel]]\nsource = "Fz whel 1"\nname = "W1_DYN_Z"\nunit = "N"\n')
    one_line_exit_2(vtrack("import", csv, "--map", m, "--out", tmp_path / "o.mcap"), "Fz whel 1", "x.csv")


# --- items 2 and 3: one CAN format; the sensor reads the DC level from the first frame --------

@pytest.fixture(scope="module")
def can_files(rec, tmp_path_factory):
    # on its own defaults (item 8): 1024 Hz, classic CAN, the virtual bus
    d = tmp_path_factory.mktemp("can")
    r = vtrack("can", "--source", rec, "--log", d / "can.blf", "--dbc", d / "sensors.dbc", "--fast", "--json")
    assert r.returncode == 0, r.stderr
    (d / "sent.json").write_text(r.stdout)
    return d


def test_what_vtrack_can_sends_imports_back_with_the_dbc_it_wrote(rec, can_files, tmp_path):
    from sensors.can_emulator import can_sensors, sensor_samples

    out = tmp_path / "back.mcap"
    r = vtrack("import", can_files / "can.blf", "--dbc", can_files / "sensors.dbc", "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["rate_hz"] == 1024.0 and len(s["instruments"]) == 5
    sensors = can_sensors()
    with Recording(rec) as src:
        _r, expected = sensor_samples(src, sensors, 1024.0)
    with Recording(out) as back:
        for sen in sensors:
            _t, v, _c = back.read(sen.instrument)
            e = expected[sen.message][: len(v)]
            assert len(v) == 1024
            assert np.all(np.abs(v - e) <= 0.5 * np.array(sen.scale) * (1 + 1e-6)), sen.message


def _decoded_fz(blf: Path, dbc: Path) -> np.ndarray:
    """W1_DYN's Z samples of a CAN log, decoded with cantools and the DBC (no vtrack code)."""
    import can
    import cantools

    db = cantools.database.load_file(str(dbc))
    msg = db.get_message_by_name("W1_DYN")
    z = []
    for fr in can.BLFReader(str(blf)):
        if fr.arbitration_id == msg.frame_id:
            d = msg.decode(bytes(fr.data))
            z += [d[f"Z{k}"] for k in range(sum(1 for sg in msg.signals if sg.name.startswith("Z")))]
    return np.asarray(z, float)


def test_the_can_sensor_reads_the_recordings_dc_level_from_the_first_frame(rec, can_files, tmp_path):
    from sensors.can_emulator import can_sensors

    bit = next(s for s in can_sensors() if s.instrument == "wheel1/dynamometer").scale[2]
    # a static load: every frame, the first included, reads it within half a bit
    static = tmp_path / "static.mcap"
    csv = write_export(tmp_path / "static.csv", rig_signals(0.3, fz_n=4499.0, wobble_n=0.0))
    assert vtrack("import", csv, "--out", static).returncode == 0
    r = vtrack("can", "--source", static, "--rate", "1024", "--log", tmp_path / "s.blf", "--dbc", tmp_path / "s.dbc",
               "--fast")
    assert r.returncode == 0, r.stderr
    z = _decoded_fz(tmp_path / "s.blf", tmp_path / "s.dbc")
    assert z.size == 308 and np.abs(z - 4499.0).max() <= 0.5 * bit * (1 + 1e-6), (z[:3], bit)
    # the simulated run: its mean Fz within two bits (the filter's DC ripple was -0.6 %, 26 N,
    # 85 bits). Not one: the frames come from the decimating filter's output, a window shifted
    # by its delay, so their mean differs from the full-rate mean by the run's end effects
    # (1.005 bit on the default rig after the two-level modes changed Fz by a hair)
    with Recording(rec) as a:
        _t, va, _c = a.read("wheel1/dynamometer")
    zb = _decoded_fz(can_files / "can.blf", can_files / "sensors.dbc")
    assert abs(zb.mean() - va[:, 2].mean()) <= 2 * bit, (zb.mean(), va[:, 2].mean())
    assert abs(zb[0] - va[:25, 2].mean()) < 0.1 * va[:, 2].mean()  # the first frame is not a rise from 0 N


# --- item 4: progress says what is happening; real-time factors what they measure -----------

def test_run_says_what_the_set_up_does_and_what_its_real_time_factor_measures(tmp_path):
    from twin.bus import free_loopback_endpoint

    r = vtrack("run", "--duration", "0.2", "--listen", free_loopback_endpoint(), timeout=400)
    assert r.returncode == 0, r.stderr
    assert "solver set-up: " in r.stderr and "modal basis" in r.stderr, r.stderr
    assert "solver set-up, then streaming at" in r.stdout and "x real time" in r.stdout, r.stdout
    assert "nothing recorded (give --record F.mcap" in r.stdout


# --- item 5: compare --window pass-by --------------------------------------------------------

def test_compare_pass_by_writes_its_report(rec, tmp_path):
    out = tmp_path / "cmp"
    r = vtrack("compare", rec, rec, "--out", out, "--window", "pass-by", "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["instruments"]["track/s075/rail"]["pass_by"].startswith("1 pass-by window")
    assert (out / "track_s075_rail.png").stat().st_size > 0 and (out / "index.html").exists()
    big = s["instruments"]["track/s075/rail"]["axes"]["S075_RAIL_Z"]["largest_band_diff"]
    assert big["diff_db"] == 0.0 and big["f_nominal_hz"] in (100, 125, 160, 200, 250, 315, 400, 500, 630, 800, 1000,
                                                             1250, 1600, 2000, 2500, 3150, 4000, 5000, 6300, 8000,
                                                             10000)


# --- item 6: a second hub on a port in use ---------------------------------------------------

def test_a_second_run_on_a_port_in_use_says_how_to_join_or_move(tmp_path):
    from twin.bus import free_loopback_endpoint, open_session

    ep = free_loopback_endpoint()
    hub = open_session("router", listen=[ep])
    try:
        r = vtrack("run", "--duration", "0.2", "--listen", ep, timeout=60)
        one_line_exit_2(r, ep, "in use", f"--connect {ep}", "--listen tcp/127.0.0.1:")
        r = vtrack("replay", __file__, "--listen", ep, timeout=60)  # not a recording: refused first
        assert r.returncode == 2 and "Traceback" not in r.stderr
    finally:
        hub.close()


# --- item 7: a reader that stops reading (| head) -------------------------------------------

def test_a_closed_pipe_is_no_traceback():
    # `vtrack ... | head`: the reader goes before vtrack has written (the walk pipes `vtrack
    # modes` into head as a user does); a reader gone mid-output takes the same path
    q = subprocess.Popen([*VTRACK, "can", "--plan"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    q.stdout.close()
    err = q.stderr.read().decode()
    assert q.wait(timeout=60) == 141 and "Traceback" not in err and "BrokenPipe" not in err, err


# --- item 8: vtrack can on its own defaults --------------------------------------------------

def test_can_on_its_defaults_sends_and_checks_before_writing(rec, can_files, tmp_path):
    assert json.loads((can_files / "sent.json").read_text())["frames"] == 5 * 1024  # 1 s at 1024 Hz
    dbc = tmp_path / "never.dbc"
    r = vtrack("can", "--source", rec, "--rate", "1000", "--dbc", dbc, "--fast")
    one_line_exit_2(r, "--rate 1000 Hz must divide", "1024")
    assert not dbc.exists()  # nothing written before the refusal
    r = vtrack("can", "--source", rec, "--rate", "1000", "--plan")
    one_line_exit_2(r, "--rate 1000 Hz must divide")  # --plan says the same


# --- item 9: export of a recovered recording -------------------------------------------------

def test_export_of_a_recovered_recording(rec, tmp_path):
    data = rec.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.6 * len(data))])  # the writer killed mid-run
    assert vtrack("recover", cut).returncode == 0
    fixed = tmp_path / "cut.recovered.mcap"
    with Recording(fixed) as f:
        assert len({i.n_messages for i in f.instruments.values()}) > 1  # the instruments end unevenly
    r = vtrack("export", fixed, "--out", tmp_path / "cut.csv")
    assert r.returncode == 0, r.stderr
    assert "end unevenly" in r.stderr and (tmp_path / "cut.csv").stat().st_size > 0


# --- item 10: monitor with no hub -----------------------------------------------------------

def test_monitor_without_a_hub_says_so_at_once_and_leaves_nothing(tmp_path):
    from twin.bus import free_loopback_endpoint

    ep = free_loopback_endpoint()
    rrd = tmp_path / "m.rrd"
    t0 = time.monotonic()
    r = vtrack("monitor", "--connect", ep, "--rrd", rrd, "--wait", "1", timeout=60)
    one_line_exit_2(r, f"no vtrack hub at {ep}", "vtrack run", "--connect")
    assert "waiting up to 1 s" in r.stderr.splitlines()[0]
    assert ".rs:" not in r.stderr and not rrd.exists()
    assert time.monotonic() - t0 < 30


# --- item 11: gap on an import without a condition ------------------------------------------

def test_gap_names_every_missing_condition_key_and_how_to_give_them(tmp_path):
    csv = write_export(tmp_path / "m.csv", rig_signals(0.2))
    out = tmp_path / "m.mcap"
    r = vtrack("import", csv, "--out", out, "--condition", "preload_n=4500")
    assert r.returncode == 0, r.stderr
    r = vtrack("gap", out, "--out", tmp_path / "g", timeout=120)
    one_line_exit_2(r, "m.mcap", "speed_m_per_s", "angle_of_attack_rad", "braking_torque_nm", "friction_coefficient",
                    "--condition speed_m_per_s=")
    assert "--preload" not in r.stderr
    out2 = tmp_path / "none.mcap"
    assert vtrack("import", csv, "--out", out2).returncode == 0
    one_line_exit_2(vtrack("gap", out2, "--out", tmp_path / "g2", timeout=120), "no operating condition",
                    "--condition preload_n=")


# --- item 12: the README's code runs as written; what it cites is in the repository ---------

def _readme_python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    parts = text.split("```python\n")[1:]
    return [p.split("```", 1)[0] for p in parts]


def _wait_for_hub(ep: str, proc: subprocess.Popen, wait_s: float = 60.0) -> None:
    from twin.bus import BusError, open_session

    t0 = time.monotonic()
    while time.monotonic() - t0 < wait_s:
        assert proc.poll() is None, proc.stderr.read()[-2000:] if proc.stderr else proc.returncode
        try:
            open_session("client", connect=[ep]).close()
            return
        except BusError:
            time.sleep(0.2)
    raise AssertionError(f"no hub at {ep} after {wait_s:g} s")


def test_the_readme_snippets_run_as_written(rec, tmp_path):
    from twin.bus import DEFAULT_ENDPOINT, free_loopback_endpoint

    blocks = _readme_python_blocks()
    assert len(blocks) >= 2
    (tmp_path / "r.mcap").write_bytes(rec.read_bytes())
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for code in blocks:
        if "zenoh" not in code:  # runs to its end, beside a recording named as in the README
            r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                               timeout=120)
            assert r.returncode == 0, (code, r.stderr[-2000:])
            continue
        # the bus snippet subscribes until stopped: run it beside a replay (on a free port, so
        # a twin already on 7447 is not disturbed) and stop it after three blocks
        ep = free_loopback_endpoint()
        assert DEFAULT_ENDPOINT in code
        rp = subprocess.Popen([*VTRACK, "replay", str(rec), "--loop", "--listen", ep], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            _wait_for_hub(ep, rp)
            sn = subprocess.Popen([sys.executable, "-u", "-c", code.replace(DEFAULT_ENDPOINT, ep)], cwd=tmp_path,
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            lines = []
            t0 = time.monotonic()
            while len(lines) < 3 and time.monotonic() - t0 < 60:
                ln = sn.stdout.readline()
                if not ln:
                    break
                lines.append(ln)
            sn.kill()
            err = sn.communicate()[1]
            assert len(lines) == 3, err[-2000:]
            seq, t0_s, fz = lines[0].split()
            assert int(seq) >= 0 and 4000 < float(fz) < 5000  # the mean Fz of a block, N
        finally:
            rp.send_signal(signal.SIGINT)
            rp.wait(timeout=30)


def test_what_the_readme_and_the_report_cite_is_in_the_repository():
    from solver_bridge.effects import LIBRARY

    readme = (ROOT / "README.md").read_text()
    assert "BRIEF section 5" not in readme and "docs/effects.md" in readme
    doc = (ROOT / "docs" / "effects.md").read_text()
    for name, e in LIBRARY.items():
        row = next((ln for ln in doc.splitlines() if f"`{name}`" in ln and ln.startswith("|")), None)
        assert row is not None and row.startswith(f"| {e.brief_item} |"), name
    assert "BRIEF" not in (ROOT / "twin" / "gap" / "report.py").read_text().split("<table>", 1)[1]


# --- the newcomer walk: every command of the README's table, in order -----------------------

@pytest.mark.long
def test_the_newcomer_walk_through_the_readme_table(tmp_path, _session_cache):
    """Every command of the README's table with small inputs, in sequence, as a newcomer
    follows the README: each exits 0 with its documented outputs. Slow (several minutes:
    `modes` solves its eigenproblem, `calibrate`, `gap` and `gap-bench` re-run the twin),
    so marked ``slow``; the modal basis comes from the session's cache."""
    from twin.bus import free_loopback_endpoint

    d = tmp_path
    ref = ROOT.parent / "shared" / "reference" / "vtrack.json"

    def ok(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
        r = vtrack(*args, cwd=d, timeout=timeout)
        assert r.returncode == 0, (args, r.stderr[-3000:])
        assert "Traceback" not in r.stderr, (args, r.stderr[-3000:])
        return r

    ok("hammer", "--direction", "z", "--points", "20", "--fmax", "1000", "--plot", "frf_z.png")
    assert (d / "frf_z.png").stat().st_size > 0
    p = subprocess.run(f"{sys.executable} -m twin.cli modes --fmax 1000 | head -3", shell=True, capture_output=True,
                       text=True, cwd=d, timeout=900, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.stdout.splitlines()[0].split()[:2] == ["#", "f"] and "Traceback" not in p.stderr, p.stderr[-2000:]
    modes = json.loads(ok("modes", "--fmax", "1000", "--json").stdout)
    assert modes["modes"] and modes["fmax_hz"] == 1000
    ok("calibrate", "--target", ref, "--out", "rig.toml", "--max-evals", "1")
    assert "[track" in (d / "rig.toml").read_text()
    ok("simulate", "--duration", "0.1", "--out", "sim.npz")
    ok("instruments", "--sim", "sim.npz", "--out", "ins.npz")
    assert "wheel1_dynamometer" in np.load(d / "ins.npz").files
    ep = free_loopback_endpoint()
    r = ok("run", "--duration", "1", "--record", "r.mcap", "--listen", ep)
    assert "recorded to r.mcap" in r.stdout
    # a solver of one's own, then a run that uses it
    ep2 = free_loopback_endpoint()
    sv = subprocess.Popen([*VTRACK, "solver", "--listen", ep2], cwd=d, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_hub(ep2, sv)
        r = ok("run", "--duration", "0.2", "--connect", ep2, "--json")
        assert json.loads(r.stdout)["solver"]["started_here"] is False
    finally:
        sv.send_signal(signal.SIGINT)
        assert sv.wait(timeout=30) == 0
    # monitor a replay of the recording
    ep3 = free_loopback_endpoint()
    mon = subprocess.Popen([*VTRACK, "monitor", "--connect", ep3, "--rrd", "m.rrd", "--wait", "60", "--idle-exit", "2",
                            "--json"], cwd=d, env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)
    ok("replay", "r.mcap", "--listen", ep3, "--speed", "1")
    out, err = mon.communicate(timeout=120)
    assert mon.returncode == 0, err[-2000:]
    assert sum(json.loads(out)["blocks"].values()) > 0 and (d / "m.rrd").stat().st_size > 0
    ok("export", "r.mcap", "--out", "r.csv")
    cond = ["--condition", "preload_n=4500", "--condition", "speed_m_per_s=3.6111", "--condition",
            "angle_of_attack_rad=0.002", "--condition", "braking_torque_nm=23", "--condition", "friction_coefficient=0.35"]
    ok("import", "r.csv", "--out", "measured.mcap", *cond)
    ok("compare", "r.mcap", "measured.mcap", "--out", "cmp")
    assert (d / "cmp" / "index.html").exists() and (d / "cmp" / "summary.json").exists()
    ok("can", "--source", "r.mcap", "--log", "can.blf", "--dbc", "sensors.dbc", "--fast")
    ok("import", "can.blf", "--dbc", "sensors.dbc", "--out", "can.mcap")
    ok("can", "--plan")
    # the twin's own recording, exported and imported back, diagnosed against the same
    # twin (the default baseline, the configured twin as `vtrack run` streams it): no gap
    r = ok("gap", "measured.mcap", "--out", "gap", "--effects", "roughness_level", "--seeds", "2", "--workers", "1",
           "--json", timeout=900)
    g = json.loads(r.stdout)
    assert g["baseline"] == "twin" and g["selected"] == [], g
    assert "baseline:" in r.stderr  # progress on stderr, --json or not
    assert (d / "gap" / "index.html").exists() and json.loads((d / "gap" / "gap.json").read_text())["channels"]
    ok("gap-bench", "--cases", "1", "--duration", "1", "--workers", "1", "--out", "bench.json", timeout=900)
    assert (d / "bench.json").exists()
    r = ok("recover", "r.mcap")
    assert "intact" in r.stdout


# --- item 13: band labels at their nominal centres; the sleeper plot shows passed sleepers --

def test_band_centres_are_labelled_at_their_nominal_values():
    from recordings.compare import band_label, nominal_centre_hz, third_octave_bands
    from twin.gap.features import BAND_CENTRES_HZ

    exact = [fc for _lo, fc, _hi in third_octave_bands()]
    assert [round(f) for f in exact[1:4]] == [126, 158, 200]  # what used to be printed
    assert [nominal_centre_hz(f) for f in exact] == [100, 125, 160, 200, 250, 315, 400, 500, 630, 800, 1000, 1250,
                                                      1600, 2000, 2500, 3150, 4000, 5000, 6300, 8000, 10000]
    labels = [band_label(f) for f in BAND_CENTRES_HZ]
    assert labels[:3] == ["25", "31.5", "40"] and labels[-1] == "10k"
    assert labels[labels.index("630"):labels.index("630") + 5] == ["630", "800", "1k", "1.25k", "1.6k"]


def test_the_gap_reports_sleeper_plot_leaves_out_sleepers_no_wheel_passed():
    from twin.gap.diagnosis import N_SLEEPER_BANDS, Diagnosis, Layout
    from twin.gap.report import passed_sleeper_z

    lay = Layout(["wheel1/dynamometer/Z"], ["wheel1/dynamometer/Y"], 100)
    n = sum(lay.sizes.values())
    z = np.zeros(n)
    meas = np.zeros(n)
    sl = np.full((N_SLEEPER_BANDS, 100), np.nan)
    sl[:, :30] = 1.0  # a short record: the wheels passed sleepers 1-30 only
    meas[-sl.size:] = sl.ravel()
    held = np.ones(n, bool)
    held[-sl.size:] = False
    held[-sl.size:][np.arange(sl.size) % 100 < 20] = True  # the held-out wheel passed 1-20 of them
    zz = z.copy()
    zz[-sl.size:][np.arange(sl.size) % 100 < 20] = 2.5
    d = Diagnosis(lay, [], [], zz, None, z, None, None, {}, [], [], {}, 0, measured_features=meas, held_ok=held)
    zs = passed_sleeper_z(d)
    assert np.all(zs[:, :20] == 2.5) and np.all(np.isnan(zs[:, 20:]))  # none drawn as a zero gap


# --- a file of the wrong kind: one line naming it, exit 2, for every command that reads a recording --

@pytest.mark.parametrize("argv", [["replay", "{f}"], ["export", "{f}", "--out", "{d}/o.csv"],
                                  ["compare", "{f}", "{f}", "--out", "{d}/cmp"], ["recover", "{f}"],
                                  ["gap", "{f}", "--out", "{d}/gap"], ["can", "--source", "{f}", "--log", "{d}/c.blf"]])
def test_a_file_that_is_not_a_recording_is_one_line(tmp_path, argv):
    # a two-byte text file: shorter than MCAP's magic, it once ended in struct.error's traceback
    f = tmp_path / "notes.txt"
    f.write_text("x\n")
    r = vtrack(*[a.format(f=f, d=tmp_path) for a in argv], cwd=tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1 and str(f) in r.stderr and "not an MCAP file" in r.stderr, r.stderr


def test_importing_a_directory_says_so(tmp_path):
    r = vtrack("import", str(tmp_path), "--out", str(tmp_path / "o.mcap"), cwd=tmp_path)
    assert r.returncode == 2 and "is a directory" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
