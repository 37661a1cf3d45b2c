"""The gap diagnosis: each library effect changes the twin where its physics says (and
only there), fitting recovers a planted parameter, and bad input is refused in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.config import load_config
from solver_bridge.effects import LIBRARY, OUTSIDE
from twin.gap.features import BAND_CENTRES_HZ, N_SECTORS

ROOT = Path(__file__).resolve().parents[1]
VTRACK = [sys.executable, "-m", "twin.cli"]
DUR = 1.0
SEED = 3


@pytest.fixture(scope="module")
def cfg():
    # the effect library's physics is checked on the rig it was built on, the published
    # one, in the gap's published-model view (where the two sensor-side effects are
    # candidates); the CLI tests below run the default rig
    return load_config("published")


PUBLISHED = "published-model"


def _features(cfg, effects, baseline=PUBLISHED):
    from twin.gap.diagnosis import features_of
    from twin.gap.twin_run import twin_record

    rec, _ = twin_record(cfg, effects, DUR, SEED, noise_seed=11, baseline=baseline)
    return features_of(rec, cfg)


@pytest.fixture(scope="module")
def base(cfg, _session_cache):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        return _features(cfg, {})


def _delta(cfg, base, name, theta):
    f = _features(cfg, {name: theta}).combine()
    b = base.combine()
    return {k: f[k] - b[k] for k in f}, base.channels, base.ring_channels


def _rows(channels, pred):
    return [i for i, c in enumerate(channels) if pred(c)]


def _bands(lo, hi):
    return (BAND_CENTRES_HZ >= lo) & (BAND_CENTRES_HZ <= hi)


def test_library_covers_the_brief_items():
    # BRIEF 5 items 1-13, and two local defects of the ring (item 0: not in the brief's list)
    assert sorted(e.brief_item for e in LIBRARY.values()) == [0, 0, *range(1, 14)]
    assert {n for n, e in LIBRARY.items() if e.local} == {"missing_clip", "rail_dip", "lost_pad_support"}
    assert not set(OUTSIDE) & set(LIBRARY)
    for e in LIBRARY.values():
        for p in e.parameters:
            assert p.lo < p.hi
        with pytest.raises(ValueError, match=e.name):
            e.check({p.name: p.hi * 10 + 1 for p in e.parameters})


@pytest.mark.slow
@pytest.mark.parametrize("name, theta, changed, band", [
    ("dynamometer_inertia", {"mass_kg": 6.0}, "/dynamometer/", (1500.0, 10000.0)),
    ("axle_box_isolation", {"frequency_hz": 300.0}, "/axlebox/", (1000.0, 10000.0)),
    ("rail_sensor_mount_resonance", {"frequency_hz": 5000.0}, "track/", (4000.0, 6300.0)),
])
def test_sensor_effects_change_their_own_channels_only(cfg, base, name, theta, changed, band):
    d, chans, _ = _delta(cfg, base, name, theta)
    on = _rows(chans, lambda c: changed in c)
    off = _rows(chans, lambda c: changed not in c)
    assert np.nanmax(np.abs(d["bands"][np.ix_(on, _bands(*band))])) > 6.0  # a large change in its band
    assert np.nanmax(np.abs(d["bands"][off])) == 0.0  # the other channels are bit-identical
    ring_off = _rows(base.ring_channels, lambda c: changed not in c)
    if ring_off:
        assert np.nanmax(np.abs(d["ring"][ring_off])) == 0.0


@pytest.mark.slow
def test_dynamometer_inertia_is_the_transmissibility_of_the_wheel_mass(cfg, base):
    m = cfg.wheel.wheel_mass_kg  # the rig's own case: the wheel and stub axle below the sensor
    d, chans, _ = _delta(cfg, base, "dynamometer_inertia", {"mass_kg": m})
    dz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    # around P2 the whole unsprung mass moves as one: the reading loses the share of the
    # inertia force that the mass below the sensor takes, F (1 - m / m_unsprung)
    w = cfg.wheel
    expect = 20 * np.log10(1 - m / w.unsprung_mass_kg)
    assert np.all(np.abs(dz[_bands(100, 200)] - expect) < 1.0)
    # far above the axle mode the wheel's own inertia takes most of the contact force:
    # the reading is far too low (BRIEF 2: "underestimate the force above about 1.2 kHz")
    assert np.nanmean(dz[_bands(3000, 10000)]) < -10.0


@pytest.mark.slow
def test_sleeper_bolts_act_at_the_full_track_resonance(cfg, base):
    d, chans, _ = _delta(cfg, base, "sleeper_bolts", {"stiffening": 4.0})
    rz = d["bands"][chans.index("track/s075/rail/Z")]
    fz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    assert np.nanmax(np.abs(rz[_bands(250, 800)])) > 2.0
    assert np.nanmax(np.abs(fz[_bands(250, 800)])) > 1.0
    assert np.nanmedian(np.abs(fz[_bands(3000, 10000)])) < 1.0


@pytest.mark.slow
def test_out_of_round_ring_moves_the_lateral_force_along_the_ring(cfg, base):
    d, chans, ring = _delta(cfg, base, "ring_out_of_round", {"amplitude_mrad": 4.0, "phase_rad": 0.0})
    fy = d["ring"][ring.index("wheel1/dynamometer/Y")]
    assert np.nanmax(fy) - np.nanmin(fy) > 50.0  # N: two cycles of AoA over the ring
    dyn = _rows(chans, lambda c: "dynamometer/Z" in c)
    assert np.nanmax(np.abs(d["bands"][np.ix_(dyn, _bands(500, 10000))])) < 1.0  # not a dynamic effect


@pytest.mark.slow
def test_wheel_damping_lowers_the_wheel_modes_only(cfg, base):
    d, chans, _ = _delta(cfg, base, "wheel_damping", {"damping_ratio": 0.08})
    fy = d["bands"][chans.index("wheel1/dynamometer/Y")]
    assert np.nanmin(fy[_bands(2000, 2600)]) < -1.0  # the 0NC/1ND mode at 2337 Hz
    assert np.nanmax(np.abs(fy[_bands(100, 800)])) < 0.5


@pytest.mark.slow
def test_missing_clip_is_local(cfg, base):
    # a clipped sleeper wheel 2 (starting at sleeper 51) passes within the run
    s = next(c for c in cfg.track.layout.clipped_sleepers if c >= 60)
    d, _, _ = _delta(cfg, base, "missing_clip", {"sleeper": float(s)})
    from twin.gap.diagnosis import N_SLEEPER_BANDS

    sl = np.nan_to_num(d["sleeper"].reshape(N_SLEEPER_BANDS, -1)[1:3])  # the two vertical bands above 1.6 kHz
    near = np.abs(sl[:, s - 2:s + 1]).max()
    far = np.abs(np.delete(sl, np.r_[s - 4:s + 3], axis=1)).max()
    assert near > 2.0 and far < 0.5 * near


@pytest.mark.slow
def test_guiding_block_mass_lowers_p2(cfg, base):
    d, chans, _ = _delta(cfg, base, "guiding_block_mass", {"extra_mass_kg": 15.0})
    fz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    assert np.nanmax(np.abs(fz[_bands(100, 400)])) > 2.0
    assert np.nanmax(np.abs(fz[_bands(3000, 10000)])) < 1.0


@pytest.mark.slow
def test_railpad_frequency_dependence_acts_above_the_fastening_resonance(cfg, base):
    d, chans, _ = _delta(cfg, base, "railpad_frequency_dependence", {"exponent": 0.15})
    rz = d["bands"][chans.index("track/s075/rail/Z")]
    fz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    assert max(np.nanmax(np.abs(rz[_bands(2000, 8000)])), np.nanmax(np.abs(fz[_bands(2000, 8000)]))) > 1.0
    assert np.nanmax(np.abs(fz[_bands(100, 250)])) < 0.5


@pytest.mark.slow
def test_frequency_dependent_damping_damps_low_and_sharpens_high(cfg, base):
    d, chans, _ = _delta(cfg, base, "frequency_dependent_damping", {"exponent": 1.0})
    rz = d["bands"][chans.index("track/s075/rail/Z")]
    assert np.nanmax(np.abs(rz)) > 1.0


@pytest.mark.slow
def test_roughness_level_raises_the_force_by_its_level(cfg, base):
    d, chans, _ = _delta(cfg, base, "roughness_level", {"extra_db": 10.0})
    fz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    assert 6.0 < np.nanmedian(fz[_bands(1000, 5000)]) < 12.0


@pytest.mark.slow
def test_fastening_footprint_moves_the_rail_resonances_not_p2(cfg, base):
    d, chans, _ = _delta(cfg, base, "fastening_footprint", {"length_factor": 4.0})
    rz = d["bands"][chans.index("track/s075/rail/Z")]
    fz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    assert max(np.nanmax(np.abs(rz[_bands(1500, 8000)])), np.nanmax(np.abs(fz[_bands(1500, 8000)]))) > 1.0
    assert np.nanmax(np.abs(fz[_bands(25, 250)])) < 0.5


@pytest.mark.slow
def test_support_variation_raises_the_sleeper_passing_line(cfg, base):
    f_sp = cfg.condition.speed_m_per_s / float(np.mean(cfg.track.layout.spans_m()))  # 28.7 Hz
    d, chans, _ = _delta(cfg, base, "support_variation", {"between_ratio": 0.6})
    fz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    line = int(np.argmin(np.abs(np.log(BAND_CENTRES_HZ / f_sp))))
    assert fz[line] > 6.0, fz[:8]  # the equivalent irregularity: a dip in every span, once a span
    assert np.nanmedian(np.abs(fz[_bands(1000, 5000)])) < 0.5  # a long-wave excitation


def test_the_twins_own_support_hardly_varies_between_sleepers():
    # why support_variation is an effect and not the baseline: the configured twin's static
    # flexibility at mid-span is within a few % of that at a sleeper (Chaar & Berg: 1 / 0.7)
    from solver_bridge.effect_run import base_track, rail_flexibility_at

    c = load_config(None)
    _model, tr = base_track(c.rolling_inputs())
    spans = np.asarray(c.track.layout.spans_m())
    at = np.concatenate([[0.0], np.cumsum(spans)[:-1]])
    ratio = rail_flexibility_at(tr, at + 0.5 * spans) / rail_flexibility_at(tr, at)
    assert 1.0 < np.median(ratio) < 1.05


@pytest.mark.slow
def test_wheelset_flexibility_is_a_lateral_peak(cfg, base):
    d, chans, _ = _delta(cfg, base, "wheelset_flexibility", {"frequency_hz": 800.0})
    fy = [d["bands"][chans.index(f"wheel1/{i}/Y")] for i in ("dynamometer", "axlebox")]
    fz = d["bands"][chans.index("wheel1/dynamometer/Z")]
    assert max(np.nanmax(np.abs(f[_bands(500, 1300)])) for f in fy) > 1.5
    assert np.nanmax(np.abs(fz[_bands(25, 400)])) < 0.5  # the vertical dynamics below it untouched


@pytest.mark.slow
@pytest.mark.parametrize("name, theta", [("rail_dip", {"sleeper": 62.0, "depth_um": 60.0}),
                                         ("lost_pad_support", {"sleeper": 62.0})])
def test_local_defects_show_where_they_are(cfg, base, name, theta):
    # wheel 2 (starting at sleeper 51) passes sleeper 62 within the run
    d, _, _ = _delta(cfg, base, name, theta)
    from twin.gap.diagnosis import N_SLEEPER_BANDS

    low = np.nan_to_num(d["sleeper"].reshape(N_SLEEPER_BANDS, -1)[0])  # the vertical force 60-600 Hz, sleeper by sleeper
    s = int(theta["sleeper"])
    near = np.abs(low[s - 2:s + 1]).max()  # sleepers s-1 .. s+1
    far = np.abs(np.delete(low, np.r_[s - 4:s + 6])).max()
    assert near > 2.0 and far < 0.5 * near, (near, far)


@pytest.mark.slow
def test_a_hanging_sleeper_and_a_missing_clip_show_in_the_lateral_sleeper_passing_force():
    # away from the rail sensor the vertical force hardly tells a lost pad or a missing
    # clip from another rail roughness; the lateral force at sleeper passing (5-60 Hz)
    # does: the creep force on a rail whose lateral support changed there (measured, 10 s,
    # default rig: 2-13 dB at the site against 0.3 dB between roughness realisations)
    from twin.gap.diagnosis import N_SLEEPER_BANDS, features_of
    from twin.gap.features import SLEEPER_AXES, SLEEPER_BANDS_HZ
    from twin.gap.twin_run import twin_record

    j = next(i for i, (ax, b) in enumerate(zip(SLEEPER_AXES, SLEEPER_BANDS_HZ)) if ax == "Y" and b[1] <= 60.0)
    cfg = load_config(None)

    def lateral(effects, seed):
        rec, _ = twin_record(cfg, effects, 4.0, seed, noise_seed=11)
        return features_of(rec, cfg).combine()["sleeper"].reshape(N_SLEEPER_BANDS, -1)[j]

    base = lateral({}, 3)
    other = lateral({}, 4)  # another rail roughness: what the line does without a defect
    # past the first sleepers, passed as the run starts: the sleeper-by-sleeper scatter of the line
    scatter = np.nanstd((other - base)[10:]) / np.sqrt(2)
    for name, k in (("missing_clip", 61), ("lost_pad_support", 62)):
        d = np.nan_to_num(lateral({name: {"sleeper": float(k)}}, 3) - base)
        near = np.abs(d[k - 3:k + 2]).max()  # sleepers k-2 .. k+2
        # a clip fewer also shifts the ring's lateral modes a little, all round (4 s: 1.2 dB at most)
        far = np.abs(np.delete(d, np.r_[0:10, k - 8:k + 8])).max()
        assert near > 1.5 and near > 1.5 * far and near > 4 * scatter, (name, near, far, scatter)


def test_a_local_effect_takes_a_sleeper_of_the_ring():
    from twin.config import ConfigError, config_from_toml

    with pytest.raises(ConfigError, match="rail_dip: sleeper = 3.5 is not a sleeper number"):
        config_from_toml("[effects.rail_dip]\nsleeper = 3.5\ndepth_um = 20\n")
    assert config_from_toml("[effects.lost_pad_support]\nsleeper = 3\n").effects == {"lost_pad_support": {"sleeper": 3.0}}


def _measured(cfg, tmp_path, effects, name="m.mcap", duration=2.0, seed=77, baseline=PUBLISHED):
    from twin.gap.blind import make_measured

    p = tmp_path / name
    make_measured(cfg, {"case": 0, "roughness_seed": seed, "noise_seed": 9000, "effect": next(iter(effects), None),
                        "params": next(iter(effects.values()), {})}, duration, p, baseline)
    return p


@pytest.mark.slow
@pytest.mark.parametrize("name, theta, tol", [("dynamometer_inertia", {"mass_kg": 4.0}, 0.75),
                                              ("guiding_block_mass", {"extra_mass_kg": 10.0}, 1.8)])
def test_fitting_recovers_a_planted_parameter(cfg, tmp_path, name, theta, tol):
    from twin.gap.diagnosis import diagnose
    from twin.gap.record import load_record

    rec = load_record(_measured(cfg, tmp_path, {name: theta}))
    d = diagnose(rec, cfg, [name, "roughness_level"], n_seeds=2, workers=2, baseline=PUBLISHED)
    assert d.baseline == PUBLISHED
    assert d.selected and d.selected[0].name == name
    (k, v), = theta.items()
    assert abs(d.selected[0].params[k] - v) <= tol  # within 15 % of the prior range from 2 s of data
    assert d.shrinkage_held is not None and d.shrinkage_held > 0.5


@pytest.mark.slow
def test_a_rail_dip_is_found_at_its_span_among_the_local_defects(tmp_path):
    # the rig as configured; 3 s so that both wheels pass span 58 (the fit half has wheel
    # 1's sleeper passes, the held-out half wheel 2's)
    from twin.gap.diagnosis import diagnose
    from twin.gap.record import load_record

    cfg = load_config(None)
    rec = load_record(_measured(cfg, tmp_path, {"rail_dip": {"sleeper": 58.0, "depth_um": 40.0}}, duration=3.0,
                                baseline="twin"))
    d = diagnose(rec, cfg, ["rail_dip", "lost_pad_support", "missing_clip"], n_seeds=2, workers=2)
    assert [c.name for c in d.selected] == ["rail_dip"], d.statement
    c = d.selected[0]
    assert abs(c.params["sleeper"] - 58) <= 1 and abs(c.params["depth_um"] - 40.0) <= 12.5  # a quarter of the prior
    assert c.verdict == "explains" and d.shrinkage_held > 0.5


def test_gap_command_writes_a_report_and_refuses_bad_input(cfg, tmp_path):
    from recordings.block_schema import decode, encode
    from recordings.mcap_file import Recording, RecordingWriter, channel_metadata

    good = _measured(cfg, tmp_path, {"axle_box_isolation": {"frequency_hz": 500.0}}, duration=1.5)
    out = tmp_path / "rep"
    r = subprocess.run([*VTRACK, "gap", str(good), "--effects", "axle_box_isolation,dynamometer_inertia", "--out",
                        str(out), "--json", "--seeds", "2", "--baseline", PUBLISHED], capture_output=True, text=True,
                       cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert [c["name"] for c in s["selected"]] == ["axle_box_isolation"] and s["baseline"] == PUBLISHED
    # against the configured twin (the default) the twin's own axle box is no candidate
    r = subprocess.run([*VTRACK, "gap", str(good), "--effects", "axle_box_isolation", "--out", str(tmp_path / "t")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "axle_box_isolation" in r.stderr and "--baseline published-model" in r.stderr
    for f in ("index.html", "gap.json", "gap_before.png", "gap_after.png", "spectra.png", "ring.png"):
        assert (out / f).stat().st_size > 0
    g = json.loads((out / "gap.json").read_text())
    assert len(g["gap_db_before"]) == len(g["channels"]) == 15

    with Recording(good) as rec:
        meta = rec.metadata
        msgs = [(b.instrument, b) for b in rec.blocks()]

    def rewrite(name, meta_run=None, drop=None, rate=None):
        p = tmp_path / name
        m = {"vtrack.run": dict(meta["vtrack.run"], **(meta_run or {}))}
        with RecordingWriter(p, m) as w:
            for inst, b in msgs:
                if inst == drop:
                    continue
                if rate and inst == rate:
                    b = decode(encode(b))
                    b.rate_hz = b.rate_hz / 2
                w.write(inst, encode(b), int(round(b.t0_s * 1e9)), channel_metadata(b))
        return p

    cond = json.loads(meta["vtrack.run"]["condition"])
    cases = {
        rewrite("nocond.mcap", {"condition": ""}): "no operating condition",
        rewrite("other.mcap", {"condition": json.dumps(dict(cond, preload_n=5200.0))}): "preload_n = 5200",
        rewrite("missing.mcap", drop="wheel2/axlebox"): "wheel2/axlebox",
        rewrite("rates.mcap", rate="wheel1/axlebox"): "different sample rates",
        tmp_path / "none.mcap": "no such recording",
    }
    for path, msg in cases.items():
        r = subprocess.run([*VTRACK, "gap", str(path), "--out", str(tmp_path / "x")], capture_output=True, text=True,
                           cwd=ROOT, timeout=120)
        assert r.returncode == 2, (path, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and msg in lines[0] and path.name in lines[0], lines
    r = subprocess.run([*VTRACK, "gap", str(good), "--out", str(tmp_path / "y"), "--effects", "gremlins"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "gremlins" in r.stderr


@pytest.mark.long
def test_reanalysis_matches_a_rebuilt_basis(cfg):
    """Pads twice as stiff: the re-analysed receptance against a new basis (about 150 s)."""
    import dataclasses

    from solver_bridge.reanalysis import modal_part, reanalyse
    from solver_bridge.track_modal import modal_receptance, modal_track
    from solver_bridge.track_model import assemble

    tp = cfg.track
    m0 = assemble(tp)
    t0 = modal_track(m0, 12000.0, 0.02)
    pad = tp.pad.spring
    sp2 = dataclasses.replace(pad, **{f: 2 * getattr(pad, f) for f in ("k_x_n_per_m", "k_y_n_per_m", "k_z_n_per_m")})
    m2 = assemble(dataclasses.replace(tp, pad=dataclasses.replace(tp.pad, spring=sp2)))
    ra = reanalyse(t0, modal_part(t0, m2.K["pad"] - m0.K["pad"]))
    t2 = modal_track(m2, 12000.0, 0.02)
    f = np.geomspace(100, 8000, 400)
    for tr_a, tr_b, lim in ((t0, t2, None), (ra, t2, 0.6)):
        sa, sb = tr_a.head_shape(1.25)[2], tr_b.head_shape(1.25)[2]
        da = 20 * np.log10(np.abs(modal_receptance(tr_a, sa, sa, f)))
        db = 20 * np.log10(np.abs(modal_receptance(tr_b, sb, sb, f)))
        rms = np.sqrt(np.mean((da - db)[(f > 300) & (f < 1000)] ** 2))
        if lim is None:
            assert rms > 5.0  # the change is large
        else:
            assert rms < lim


def test_effects_are_config_and_a_recording_says_which_were_on(tmp_path):
    from recordings.mcap_file import Recording
    from twin.simulated_recording import record_simulation
    from twin.config import ConfigError, config_from_toml, dump_config
    from twin.gap.twin_run import rolling_run

    cfg = config_from_toml("[effects.guiding_block_mass]\nextra_mass_kg = 10.0\n", "rig.toml")
    assert cfg.effects == {"guiding_block_mass": {"extra_mass_kg": 10.0}}
    assert config_from_toml(dump_config(cfg)).effects == cfg.effects  # round trip
    rr = rolling_run(cfg, 0.1)
    assert rr.inputs.wheel.guiding_block_mass_kg == pytest.approx(load_config(None).wheel.guiding_block_mass_kg + 10.0)  # on the default
    p = tmp_path / "e.mcap"
    record_simulation(cfg, 0.3, p, "e")
    with Recording(p) as rec:
        assert json.loads(rec.metadata["vtrack.run"]["effects"]) == cfg.effects
    for text, msg in (("[effects.gremlins]\nx = 1\n", "effects.gremlins: unknown effect"),
                      ("[effects.sleeper_bolts]\nstiffening = 20.0\n", "outside its range"),
                      ("[effects.axle_box_isolation]\nfrequency_hz = 500.0\n", "body of the wheel-assembly model")):
        with pytest.raises(ConfigError, match=msg):
            config_from_toml(text, "rig.toml")


def test_the_gap_baseline_is_the_twin_vtrack_run_records(tmp_path, _session_cache):
    """One twin: the diagnosis's baseline run (configured twin, no effect) gives the same
    samples, bit for bit, as the recording ``vtrack run --record`` and ``simulate`` make
    of the same configuration and seeds - the force through the axle, the axle box's
    own motion, the configured instrument chain - and the published-model view does not."""
    import dataclasses

    from twin.gap.record import load_record
    from twin.gap.twin_run import twin_record
    from twin.simulated_recording import record_simulation

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        c = load_config(None)
        c = dataclasses.replace(c, roughness=dataclasses.replace(c.roughness, seed=21),
                                daq=dataclasses.replace(c.daq, noise_seed=1234))
        p = tmp_path / "run.mcap"
        record_simulation(c, 0.4, p, "run")
        rec = load_record(p)
        twin, _ = twin_record(c, {}, 0.4, 21, noise_seed=1234)
        view, _ = twin_record(c, {}, 0.4, 21, noise_seed=1234, baseline=PUBLISHED)
    assert sorted(twin.channels) == sorted(rec.channels)
    for k, v in rec.channels.items():
        assert np.array_equal(twin.channels[k], v), k
    for k in (1, 2):
        assert np.array_equal(twin.arc_m[k], rec.arc_m[k])
    # the published-model view differs where the twin models more: the dynamometer
    # (force through the axle against the contact force) and the axle box
    assert not np.array_equal(view.channels["wheel1/dynamometer/Z"], rec.channels["wheel1/dynamometer/Z"])
    assert not np.array_equal(view.channels["wheel1/axlebox/Z"], rec.channels["wheel1/axlebox/Z"])
    assert np.array_equal(view.channels["track/s075/rail/Z"], rec.channels["track/s075/rail/Z"])


def test_effects_the_twin_models_are_no_candidates_against_it():
    from solver_bridge.effects import BASELINES, LIBRARY, candidates

    assert BASELINES[0] == "twin"
    twin = candidates("twin")
    assert "dynamometer_inertia" not in twin and "axle_box_isolation" not in twin
    assert set(candidates(PUBLISHED)) == set(LIBRARY)
    assert all(LIBRARY[n].modelled_by_twin for n in set(LIBRARY) - set(twin))
    with pytest.raises(ValueError, match="baseline"):
        candidates("rig")


def _blas_threads() -> int:
    from threadpoolctl import threadpool_info

    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def test_the_local_pool_runs_one_blas_thread_per_worker():
    """The pool fills the cores with workers; their BLAS on one thread each (this
    process keeps its own)."""
    from twin.gap.diagnosis import local_executor

    if _blas_threads() < 2:
        pytest.skip("this process's BLAS already runs one thread: nothing to tell apart")
    ex = local_executor(2)
    try:
        assert [f.result(timeout=120) for f in [ex.submit(_blas_threads) for _ in range(2)]] == [1, 1]
    finally:
        ex.shutdown()


@pytest.mark.slow
def test_gap_runs_its_twin_runs_on_a_dask_local_cluster(tmp_path):
    from dask.distributed import LocalCluster

    cfg = load_config(None)
    good = _measured(cfg, tmp_path, {}, duration=1.5, baseline="twin")
    from dask.distributed import Client

    # a scheduler and two worker processes, over TCP
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      protocol="tcp") as cl:
        assert cl.scheduler_address.startswith("tcp://")
        r = subprocess.run([*VTRACK, "gap", str(good), "--effects", "roughness_level", "--seeds", "2", "--out",
                            str(tmp_path / "d"), "--json", "--scheduler", cl.scheduler_address],
                           capture_output=True, text=True, cwd=ROOT, timeout=900)
        with Client(cl) as c:  # which workers ran a twin run: they imported the twin's run module
            loaded = c.run(lambda: "twin.gap.twin_run" in __import__("sys").modules)
    assert r.returncode == 0, r.stderr[-2000:]
    assert len(loaded) == 2 and any(loaded.values()), loaded
    s = json.loads(r.stdout)
    assert s["selected"] == [] and s["twin_runs"] >= 4  # the baseline seed and the effect's knots ran on Dask
    r = subprocess.run([*VTRACK, "gap", str(good), "--out", str(tmp_path / "e"), "--scheduler", "tcp://127.0.0.1:9"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--scheduler" in r.stderr


@pytest.mark.slow
def test_the_bench_tells_an_effect_that_left_a_gap_from_one_that_left_none(tmp_path):
    """The bench's detectability check on real recordings: pads stiffened fourfold by the
    bolts leave a gap far beyond the report's threshold; the wheel's own modes damped at
    1 % instead of the steel's 0.2 % (the library's lowest) leave none - rolling, the
    contact and the track already damp them more (measured, 4 s: 0.8 sigma in its largest
    cell against a threshold of 4.0) - a case the bench scores below detection. (A clip
    missing at sleeper 30, the case this held before the lateral sleeper band, is now at
    the threshold's edge at 4 s: 4.03 against 4.02.)"""
    from twin.gap.blind import detectability, make_measured
    from twin.gap.diagnosis import GapSession, diagnose
    from twin.gap.record import load_record

    cfg = load_config(None)
    sess = GapSession(cfg, 2)
    out = {}
    try:
        for name, th in (("sleeper_bolts", {"stiffening": 4.0}), ("wheel_damping", {"damping_ratio": 0.01})):
            case = {"case": 0, "roughness_seed": 4242, "noise_seed": 777, "effects": {name: th}, "outside": None,
                    "kind": "library"}
            make_measured(cfg, case, 4.0, tmp_path / "with.mcap")
            make_measured(cfg, {**case, "effects": {}}, 4.0, tmp_path / "without.mcap")
            d = diagnose(load_record(tmp_path / "with.mcap"), cfg, effect_names=[name], session=sess)
            d0 = diagnose(load_record(tmp_path / "without.mcap"), cfg, effect_names=[], session=sess)
            assert not d0.selected
            out[name] = (detectability(d, d0, LIBRARY[name].local), d.z_report, [c.name for c in d.selected])
    finally:
        sess.close()
    (cell, length), z_rep, sel = out["sleeper_bolts"]
    assert cell > 2 * z_rep and sel == ["sleeper_bolts"]
    (cell, length), z_rep, sel = out["wheel_damping"]
    assert max(cell, length) < z_rep and not sel


def test_the_responses_baseline_is_the_head_of_the_seed_0_record():
    """The 4 s effect runs are measured against the first 4 s of the seed-0 baseline: its
    features computed on that head are those of a run that short, bit for bit; the first
    segments of the whole record's features are not (a pass-by, the band-passed sleeper
    force and the edge weights run on past the cut)."""
    from twin.gap.diagnosis import Layout, _features_of_run, features_of
    from twin.gap.twin_run import twin_record

    cfg = load_config(None)
    whole, _ = twin_record(cfg, {}, 2.5, 0)
    short = _features_of_run(cfg, {}, 1.5, 0)
    head = features_of(whole.head(1.5), cfg)
    lay = Layout(head.channels, head.ring_channels, cfg.track.layout.n_sleepers)
    a, b = lay.flat(head.combine()), lay.flat(short.combine())
    assert np.array_equal(np.isnan(a), np.isnan(b)) and np.array_equal(a[np.isfinite(a)], b[np.isfinite(b)])
    first = lay.flat(features_of(whole, cfg).combine(np.arange(short.n_segments)))
    ok = np.isfinite(first) & np.isfinite(b)
    assert np.max(np.abs(first[ok] - b[ok])) > 0.1  # dB: what the responses were measured against before


@pytest.mark.slow
def test_the_out_of_round_ring_response_follows_direct_runs():
    """ring_out_of_round's response (five 4 s runs at 4 mrad) against direct twin runs at
    points inside its prior: within 30 % rms in the band and sleeper levels and 5 % in
    the ring's mean forces, where scaling the dB change linearly missed by 1.2-2.2x
    (measured: 18 % / 1 % / 22 % at 1.63 mrad, 1.82 rad)."""
    from twin.gap.diagnosis import RING_PHASES, GapSession, Layout, ring_form

    cfg = load_config(None)
    e = LIBRARY["ring_out_of_round"]
    hi = e.parameters[0].hi
    at = [(1.63, 1.82), (2.5, 1.2)]
    sess = GapSession(cfg, 2)
    try:
        runs = sess.runs
        keys = [runs.submit({}, 4.0, 0)] + \
            [runs.submit({e.name: {"amplitude_mrad": hi, "phase_rad": ph}}, 4.0, 0) for ph in RING_PHASES] + \
            [runs.submit({e.name: {"amplitude_mrad": a, "phase_rad": ph}}, 4.0, 0) for a, ph in at]
        feats = [runs.result(k) for k in keys]
    finally:
        sess.close()
    lay = Layout(feats[0].channels, feats[0].ring_channels, cfg.track.layout.n_sleepers)
    flat = [lay.flat(f.combine()) for f in feats]
    grp = lay.groups()
    form = ring_form(lay, flat[0], flat[1:6], hi)
    for (a, ph), f in zip(at, flat[6:]):
        d, pred = f - flat[0], form(a, ph)
        for group, tol in ((0, 0.30), (1, 0.05), (2, 0.30)):
            m = (grp == group) & np.isfinite(d) & np.isfinite(pred)
            rel = np.sqrt(np.mean((d[m] - pred[m]) ** 2) / np.mean(d[m] ** 2))
            assert rel < tol, (a, ph, group, rel)
