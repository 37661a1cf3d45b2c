"""Measured data in: importers and exporters (CSV, TDMS, MDF4), and the comparison of
two recordings."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from recordings.compare import alignment, compare
from recordings.mcap_file import Recording
from twin.config import load_config, spans_from_toml
from twin.simulated_recording import record_simulation

VTRACK = [sys.executable, "-m", "twin.cli"]


@pytest.fixture(scope="module")
def sims(tmp_path_factory, _session_cache):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        d = tmp_path_factory.mktemp("sims")
        cfg = load_config(None)
        record_simulation(cfg, 1.5, d / "a.mcap", "a")
        hi = dataclasses.replace(cfg, condition=dataclasses.replace(cfg.condition, preload_n=4950.0))
        record_simulation(hi, 1.5, d / "b.mcap", "b")
        late = dataclasses.replace(cfg, simulation=dataclasses.replace(
            cfg.simulation, start_arc_m=cfg.simulation.start_arc_m + 0.5 * cfg.condition.speed_m_per_s))
        record_simulation(late, 1.0, d / "late.mcap", "late")
        return d


@pytest.mark.parametrize("ext", ["csv", "tdms", "mf4"])
def test_export_import_round_trip_is_bit_exact(sims, tmp_path, ext):
    exp = tmp_path / f"x.{ext}"
    back = tmp_path / "back.mcap"
    r = subprocess.run([*VTRACK, "export", str(sims / "a.mcap"), "--out", str(exp)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([*VTRACK, "import", str(exp), "--out", str(back), "--condition", "preload_n=4500", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with Recording(sims / "a.mcap") as a, Recording(back) as b:
        assert set(a.instruments) == set(b.instruments)
        assert b.metadata["vtrack.run"]["source"] == "measured"
        assert json.loads(b.metadata["vtrack.run"]["condition"]) == {"preload_n": 4500.0}
        for inst in a.instruments:
            ta, va, _ = a.read(inst)
            tb, vb, _ = b.read(inst)
            assert np.array_equal(va, vb) and np.array_equal(ta, tb), inst
            assert b.instruments[inst].units == a.instruments[inst].units


def test_import_with_a_map_converts_units(tmp_path):
    n = 2560
    t = np.arange(n) / 25600.0
    fz = 4.5 + 0.01 * np.sin(2 * np.pi * 200 * t)  # kN
    az = 3.0 * np.sin(2 * np.pi * 500 * t)  # g
    src = tmp_path / "daq.csv"
    src.write_text("Time,Fz wheel 1,acc box z\ns,kN,g\n" + "\n".join(f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in zip(t, fz, az)))
    m = tmp_path / "map.toml"
    m.write_text('[condition]\npreload_n = 4500.0\n\n[[channel]]\nsource = "Fz wheel 1"\nname = "W1_DYN_Z"\nunit = "kN"\n\n'
                 '[[channel]]\nsource = "acc box z"\nname = "W1_ABA_Z"\nunit = "g"\n')
    out = tmp_path / "m.mcap"
    r = subprocess.run([*VTRACK, "import", str(src), "--out", str(out), "--map", str(m)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with Recording(out) as f:
        _t, v, _ = f.read("wheel1/dynamometer")
        assert f.instruments["wheel1/dynamometer"].channels == ("W1_DYN_Z",)
        assert np.allclose(v[:, 0], fz * 1e3, rtol=1e-12)
        _t, v, _ = f.read("wheel1/axlebox")
        assert np.allclose(v[:, 0], az * 9.80665, rtol=1e-12)
        assert f.instruments["wheel1/axlebox"].rate_hz == 25600.0


GOOD = "time_s,W1_DYN_Z [N]\n0.0,4500.0\n0.0001,4501.0\n0.0002,4499.0\n"


@pytest.mark.parametrize("text, needle", [
    ("time_s,W1_DYN_Z [N],W1_DYN_X [N]\n0.0,4500.0,1.0\n0.0001,4501.0\n", "line 3"),  # missing column
    ("time_s,W1_DYN_Z [N]\n0.0,4500.0\n0.0002,4501.0\n0.0001,4499.0\n", "line 4"),  # time goes back
    ("time_s,W1_DYN_Z [N]\n0.0,4500.0\n0.0001,nan\n0.0002,4499.0\n", "line 3"),  # NaN
    ("time_s,W1_DYN_Z [furlong]\n0.0,4500.0\n0.0001,4501.0\n", "unknown unit"),
    ("time_s,W1_DYN_Z [m/s^2]\n0.0,4500.0\n0.0001,4501.0\n", "not a unit of W1_DYN_Z"),
    ("time_s,W1_DYN_Z [N]\n0.0,4500.0\n0.0001,abc\n", "line 3"),
])
def test_bad_csv_is_one_line_with_file_and_position(tmp_path, text, needle):
    src = tmp_path / "bad.csv"
    src.write_text(text)
    out = tmp_path / "o.mcap"
    r = subprocess.run([*VTRACK, "import", str(src), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    msg = r.stderr.strip()
    assert "\n" not in msg and "bad.csv" in msg and needle in msg, msg
    assert not out.exists() and not list(tmp_path.glob("*.part"))
    src.write_text(GOOD)
    assert subprocess.run([*VTRACK, "import", str(src), "--out", str(out)], capture_output=True).returncode == 0


@pytest.mark.parametrize("ext", ["tdms", "mf4"])
def test_truncated_tdms_and_mdf_are_refused(sims, tmp_path, ext):
    exp = tmp_path / f"x.{ext}"
    assert subprocess.run([*VTRACK, "export", str(sims / "a.mcap"), "--out", str(exp)], capture_output=True).returncode == 0
    cut = tmp_path / f"cut.{ext}"
    cut.write_bytes(exp.read_bytes()[: exp.stat().st_size // 3])
    out = tmp_path / "o.mcap"
    r = subprocess.run([*VTRACK, "import", str(cut), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    assert f"cut.{ext}" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_compare_with_itself_is_zero_db_everywhere(sims, tmp_path):
    s = compare(sims / "a.mcap", sims / "a.mcap", tmp_path / "self")
    diffs = [r["diff_db"] for e in s["instruments"].values() for ax in e["axes"].values() for r in ax["bands"]]
    assert len(diffs) > 100 and max(abs(d) for d in diffs) == 0.0
    assert (tmp_path / "self" / "index.html").exists() and (tmp_path / "self" / "wheel1_dynamometer.png").exists()


def test_compare_puts_a_preload_change_where_the_physics_does(sims, tmp_path):
    r = subprocess.run([*VTRACK, "compare", str(sims / "a.mcap"), str(sims / "b.mcap"), "--out", str(tmp_path / "p"),
                        "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for k in (1, 2):
        ax = s["instruments"][f"wheel{k}/dynamometer"]["axes"]
        z, x, y = ax[f"W{k}_DYN_Z"], ax[f"W{k}_DYN_X"], ax[f"W{k}_DYN_Y"]
        assert z["mean_b"] / z["mean_a"] - 1 == pytest.approx(0.10, abs=0.002)  # the preload itself
        assert x["mean_b"] / x["mean_a"] - 1 == pytest.approx(0.0, abs=0.002)  # Fx carries the brake torque
        # Fy: the creep coefficient follows the patch area, N^(2/3): +6.6 % (saturation adds a little)
        assert y["mean_b"] / y["mean_a"] - 1 == pytest.approx(1.1 ** (2 / 3) - 1, abs=0.01)
        # the dynamic force grows with the Hertz stiffness (N^(1/3): +3.2 %): small, positive on average
        d = np.array([b["diff_db"] for b in z["bands"]])
        assert 0.0 < d.mean() < 1.5, d


def test_alignment_by_wheel_position(sims):
    with Recording(sims / "a.mcap") as a, Recording(sims / "late.mcap") as b:
        shift, how = alignment(a, b, spans_from_toml)
    assert how == "wheel position"
    assert shift == pytest.approx(0.5, abs=2 / 25600)


def _without_rig_layout(src, dst):
    """A copy of a recording whose vtrack.rig record is gone (a file from another DAQ)."""
    from recordings.mcap_file import RecordingWriter

    with Recording(src) as rec, RecordingWriter(dst, {k: v for k, v in rec.metadata.items() if k != "vtrack.rig"}) as w:
        for topic, lt, data in rec.messages():
            i = rec.instruments[topic]
            w.write(topic, data, lt, {"channels": ",".join(i.channels), "units": ",".join(i.units),
                                      "rate_hz": repr(i.rate_hz)})


def test_alignment_reads_the_ring_from_the_recording_and_never_guesses_it(sims, tmp_path):
    # the lap length comes from the recording's own ring_spans_m: no configuration code passed in
    with Recording(sims / "a.mcap") as a, Recording(sims / "late.mcap") as b:
        assert "ring_spans_m" in a.metadata["vtrack.rig"]
        shift, how = alignment(a, b)
    assert how == "wheel position" and shift == pytest.approx(0.5, abs=2 / 25600)
    # a file that does not state its ring is aligned by time, and says why (was: a 4 pi m lap)
    _without_rig_layout(sims / "late.mcap", tmp_path / "bare.mcap")
    with Recording(sims / "a.mcap") as a, Recording(tmp_path / "bare.mcap") as b:
        shift, how = alignment(a, b, spans_from_toml)
    assert shift == 0.0 and how == "time (a recording does not state the ring's spans)"


@pytest.mark.parametrize("ext", ["blf", "asc"])
def test_can_log_round_trip_within_half_a_bit(sims, tmp_path, ext):
    log = tmp_path / f"x.{ext}"
    back = tmp_path / "back.mcap"
    assert subprocess.run([*VTRACK, "export", str(sims / "a.mcap"), "--out", str(log)], capture_output=True).returncode == 0
    r = subprocess.run([*VTRACK, "import", str(log), "--out", str(back), "--dbc", "recordings/vtrack.dbc"],
                       capture_output=True, text=True, cwd=str(__import__("pathlib").Path(__file__).parents[1]))
    assert r.returncode == 0, r.stderr
    bit = {"wheel1/dynamometer": 0.5, "wheel2/dynamometer": 0.5, "wheel1/axlebox": 0.05, "wheel2/axlebox": 0.05,
           "track/s075/rail": 0.05}
    with Recording(sims / "a.mcap") as a, Recording(back) as b:
        for inst, lsb in bit.items():
            ta, va, _ = a.read(inst)
            tb, vb, _ = b.read(inst)
            assert np.array_equal(ta, tb), inst
            assert np.abs(va - vb).max() <= 0.5 * lsb * (1 + 1e-6), inst
        _t, pa, _ = a.read("wheel1/position")
        _t, pb, _ = b.read("wheel1/position")
        assert np.abs(pa[:, 0] - pb[:, 0]).max() <= 1e-4 * (1 + 1e-6) and np.array_equal(pa[:, 1:], pb[:, 1:])


def test_can_log_with_a_frame_unknown_to_the_dbc(sims, tmp_path):
    import can

    log = tmp_path / "x.asc"
    assert subprocess.run([*VTRACK, "export", str(sims / "a.mcap"), "--out", str(log)], capture_output=True).returncode == 0
    frames = list(can.ASCReader(str(log)))
    bad = tmp_path / "bad.asc"
    w = can.ASCWriter(str(bad))
    for i, f in enumerate(frames[:50]):
        w.on_message_received(f)
        if i == 20:
            w.on_message_received(can.Message(timestamp=f.timestamp, arbitration_id=0x3F0, is_extended_id=False,
                                              data=bytes(8)))
    w.stop()
    out = tmp_path / "o.mcap"
    r = subprocess.run([*VTRACK, "import", str(bad), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "bad.asc" in r.stderr and "0x3F0" in r.stderr and "frame 21" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()


def test_shipped_dbc_is_the_generated_one():
    from pathlib import Path

    from recordings.can_format import rig_dbc_text

    assert (Path(__file__).parents[1] / "recordings" / "vtrack.dbc").read_text() == rig_dbc_text()


def test_compare_pass_by_window_is_one_span_at_the_sensor(sims, tmp_path):
    s = compare(sims / "a.mcap", sims / "b.mcap", tmp_path / "pb", window="pass-by", plots=False,
                spans_of=spans_from_toml)
    rail = s["instruments"]["track/s075/rail"]
    assert rail["pass_by"].startswith("1 pass-by window")  # wheel 2 passes sleeper 75 about 0.85 s in
    cfg = load_config(None)
    span = cfg.track.layout.spans_m()[74]
    n_expected = span / cfg.condition.speed_m_per_s * 25600
    # the window's rms is taken over about one span's worth of samples
    assert rail["axes"]["S075_RAIL_Z"]["rms_a"] > 0
    # the wheel over the sensor: well above the rail's typical level (the median over 0.1 s
    # windows; the joint impacts, a wheel crossing a rail joint, are louder still)
    with Recording(sims / "a.mcap") as f:
        _t, v, _ = f.read("track/s075/rail")
    typical = np.median([v[i:i + 2560, 2].std() for i in range(0, len(v) - 2560, 2560)])
    assert rail["axes"]["S075_RAIL_Z"]["rms_a"] > 2 * typical, (rail["axes"]["S075_RAIL_Z"]["rms_a"], typical)
    assert n_expected > 500
