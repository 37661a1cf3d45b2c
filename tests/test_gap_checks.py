"""The checks before any effect is fitted: the operating condition read from the data, and
the instruments' health - each a finding with its evidence, not an effect."""

from __future__ import annotations

import numpy as np
import pytest

from twin.config import load_config
from twin.gap.checks import data_findings
from twin.gap.record import Record

FS = 25600.0


def _record(seconds=4.0, preload=4500.0, speed_factor=1.0, seed=0):
    """A recording shaped like the twin's: static forces plus broadband motion, noise on
    every channel, the wheels' arcs from the speed."""
    cfg = load_config(None)
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    t = np.arange(n) / FS
    ch = {}
    for k in (1, 2):
        for a, m in zip("XYZ", (-230.0, -100.0, preload)):
            ch[f"wheel{k}/dynamometer/{a}"] = m + rng.standard_normal(n) * (0.05 * abs(m) + 5.0)
        for a in "XYZ":
            ch[f"wheel{k}/axlebox/{a}"] = rng.standard_normal(n) * 2.0
    for a in "XYZ":
        ch[f"track/s075/rail/{a}"] = rng.standard_normal(n) * 1.0
    circ = cfg.track.layout.circumference_m
    v = cfg.condition.speed_m_per_s * speed_factor
    arc = {k: np.mod(0.3 + k * circ / 2 + v * t, circ) for k in (1, 2)}
    sl = {k: np.ones(n, np.int64) for k in (1, 2)}
    cond = {"preload_n": 4500.0, "speed_m_per_s": cfg.condition.speed_m_per_s,
            "angle_of_attack_rad": cfg.condition.angle_of_attack_rad}
    return cfg, Record(FS, ch, arc, sl, cond, "measured")


def _kinds(findings):
    return sorted((f.kind, f.channel) for f in findings)


def test_a_recording_like_the_twins_passes_every_check():
    cfg, rec = _record()
    assert data_findings(rec, cfg) == []


@pytest.mark.parametrize("factor", [0.95, 1.05])
def test_a_preload_off_by_5_percent_is_reported_as_that(factor):
    cfg, rec = _record(preload=4500.0 * factor)
    f = data_findings(rec, cfg)
    assert [x.kind for x in f] == ["preload"] and f[0].blocks_fitting
    assert f"{100 * (factor - 1):+.1f} %" in f[0].message


@pytest.mark.parametrize("factor", [0.97, 1.03])
def test_a_speed_off_by_3_percent_is_reported_as_that(factor):
    cfg, rec = _record(speed_factor=factor)
    f = data_findings(rec, cfg)
    assert [x.kind for x in f] == ["speed"] and f[0].blocks_fitting
    assert abs(f[0].evidence["speed_m_per_s"] / f[0].evidence["stated_m_per_s"] - factor) < 1e-6


def test_one_dynamometer_off_is_a_gain_fault_not_the_load():
    cfg, rec = _record()
    rec.channels["wheel2/dynamometer/Z"] = rec.channels["wheel2/dynamometer/Z"] * 1.05
    f = data_findings(rec, cfg)
    assert _kinds(f) == [("gain", "wheel2/dynamometer/Z")] and not f[0].blocks_fitting


def test_swapped_and_reversed_axes():
    cfg, rec = _record()
    c = rec.channels
    c["wheel1/dynamometer/Y"], c["wheel1/dynamometer/Z"] = c["wheel1/dynamometer/Z"], c["wheel1/dynamometer/Y"]
    c["wheel2/dynamometer/X"] = -c["wheel2/dynamometer/X"]
    assert _kinds(data_findings(rec, cfg)) == [("axis", "wheel1/dynamometer/Y"), ("axis", "wheel2/dynamometer/X")]
    cfg, rec = _record()
    rec.channels["wheel1/dynamometer/Z"] = -rec.channels["wheel1/dynamometer/Z"]
    assert ("axis", "wheel1/dynamometer/Z") in _kinds(data_findings(rec, cfg))


def test_dead_channel_dropout_clipping_and_mains():
    cfg, rec = _record()
    c = rec.channels
    c["wheel1/axlebox/X"] = np.zeros_like(c["wheel1/axlebox/X"])  # dead
    x = c["wheel2/axlebox/Z"].copy()
    x[30000:30100] = x[30000]  # 3.9 ms held
    c["wheel2/axlebox/Z"] = x
    y = c["track/s075/rail/Y"].copy()
    c["track/s075/rail/Y"] = np.clip(y, -2.5, 2.5)  # clipped at +-2.5 (1 % of samples beyond)
    t = np.arange(y.size) / FS
    c["wheel1/axlebox/Y"] = c["wheel1/axlebox/Y"] + 0.5 * np.sin(2 * np.pi * 50 * t) + 0.3 * np.sin(2 * np.pi * 150 * t)
    got = _kinds(data_findings(rec, cfg))
    assert got == sorted([("dead", "wheel1/axlebox/X"), ("dropout", "wheel2/axlebox/Z"),
                          ("clipping", "track/s075/rail/Y"), ("mains", "wheel1/axlebox/Y")]), got


@pytest.mark.slow
def test_the_diagnosis_reports_a_preload_mismatch_and_fits_nothing(tmp_path, _session_cache):
    """End to end: a twin recording made at 4275 N in a file that says 4500 N (the
    recording of the issue: a measurement at another preload than its file states) is
    diagnosed against the 4500 N twin: the finding names the load, no effect is selected."""
    import dataclasses

    from twin.gap.blind import make_measured
    from twin.gap.diagnosis import diagnose
    from twin.gap.record import load_record

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        cfg = load_config(None)
        low = dataclasses.replace(cfg, condition=dataclasses.replace(cfg.condition, preload_n=4275.0))
        p = tmp_path / "low.mcap"
        make_measured(low, {"case": 0, "roughness_seed": 5, "noise_seed": 9005, "effect": None, "params": {}}, 1.5, p)
        rec = load_record(p)
        rec.condition["preload_n"] = 4500.0  # what the file says
        d = diagnose(rec, cfg, ["guiding_block_mass", "roughness_level"], n_seeds=2, workers=1)
    assert [f.kind for f in d.findings] == ["preload"]
    assert "-5.0 %" in d.findings[0].message
    assert d.selected == [] and d.summary()["findings"][0]["blocks_fitting"]
    assert d.statement.startswith("no effect fitted: the data's operating condition")


def test_the_sleeper_passing_line_witnesses_the_speed():
    # a position channel made from the stated speed (as an import might) but a sleeper-
    # passing line 3 % low in both dynamometers: the line is the speed
    cfg, rec = _record(seconds=8.0)
    span = cfg.track.layout.circumference_m / cfg.track.layout.n_sleepers
    t = np.arange(rec.n) / FS
    f_line = 0.97 * cfg.condition.speed_m_per_s / span
    for k in (1, 2):
        rec.channels[f"wheel{k}/dynamometer/Z"] = rec.channels[f"wheel{k}/dynamometer/Z"] + 60 * np.sin(2 * np.pi * f_line * t)
    f = data_findings(rec, cfg)
    assert [x.kind for x in f] == ["speed"] and f[0].evidence["by"] == "sleeper-passing line"
    assert abs(f[0].evidence["speed_m_per_s"] / cfg.condition.speed_m_per_s - 0.97) < 0.003


def test_a_p2_that_cannot_be_computed_is_a_row_that_says_why(monkeypatch):
    # the characteristic-bands table is a report extra: P2 failing leaves the other bands
    # and a P2 row naming the failure, not an empty table or a failed diagnosis
    from twin.gap import diagnosis

    cfg, rec = _record(seconds=2.0)

    def dead(_cfg):
        raise RuntimeError("the solver died")

    monkeypatch.setattr(diagnosis, "_p2_hz", dead)
    rows = diagnosis._characteristic(cfg, rec, rec, None)
    assert rows[0]["band"] == "P2" and rows[0]["error"] == "P2 not computed: RuntimeError: the solver died"
    names = [r["band"] for r in rows[1:]]
    assert "sleeper passing x1" in names and "P2" not in names
    z = rows[names.index("sleeper passing x1") + 1]["channels"]["wheel1/dynamometer/Z"]
    assert z["gap_db"] == 0.0  # the same record on both sides


def test_a_faulty_channel_found_by_the_checks_stays_out_of_the_fit():
    """A gain fault on wheel 2's Z leaves out that channel's bands and ring sectors and the
    sleeper bands read on Z (the held-out half's are wheel 2's); swapped axes the whole
    dynamometer; mains hum nothing (its lines are narrow)."""
    from twin.gap.checks import Finding
    from twin.gap.diagnosis import N_SLEEPER_BANDS, Layout, faulty_cells
    from twin.gap.features import SLEEPER_AXES

    dyn = [f"wheel{k}/dynamometer/{a}" for k in (1, 2) for a in "XYZ"]
    layout = Layout([*dyn, "wheel1/axlebox/Z", "track/s075/rail/Z"], dyn, 100)
    gain = faulty_cells(layout, [Finding("gain", "wheel2/dynamometer/Z", "")])
    u = layout.unflat(gain)
    assert u["bands"][layout.channels.index("wheel2/dynamometer/Z")].all()
    assert u["bands"].sum() == u["bands"].shape[1]
    assert u["ring"][layout.ring_channels.index("wheel2/dynamometer/Z")].all() and u["ring"].sum() == u["ring"].shape[1]
    sl = u["sleeper"].reshape(N_SLEEPER_BANDS, -1)
    assert [bool(r.all()) for r in sl] == [ax == "Z" for ax in SLEEPER_AXES] and not any(r.any() and not r.all() for r in sl)
    swap = layout.unflat(faulty_cells(layout, [Finding("axis", "wheel1/dynamometer/X", "")]))
    assert [bool(r.all()) for r in swap["bands"]] == [c.startswith("wheel1/dynamometer/") for c in layout.channels]
    assert swap["sleeper"].all()
    assert not faulty_cells(layout, [Finding("mains", "wheel1/axlebox/Z", ""), Finding("preload", "wheel*/dynamometer/Z", "")]).any()
