"""Virtual instruments and the DAQ chain: what the rig's sensors make of the physics.

Band levels compare Welch spectra of an instrument's reading (at the DAQ rate) with
the solver's true signal (at the simulation rate), band by band.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy import signal

from sensors.daq import ChannelCalibration, DAQBank, DAQSettings, anti_alias_sos
from sensors.dynamometer import DynamometerParameters, InertiaCompensation
from sensors.iir import cascade, stack_sections
from sensors.instruments import Instruments, passby_windows
from sensors.noise import channel_states, fill_normal
from sensors.sensor_set import default_sensor_set
from twin.config import load_config

FS = 51200.0
BANDS = [(100, 300), (300, 600), (600, 1000), (1000, 1200), (1200, 1600), (1600, 2500), (2500, 4000),
         (4000, 6300), (6300, 10000)]


def _band_db(x, fs, lo, hi):
    f, p = signal.welch(x - x.mean(), fs, nperseg=int(fs / 25))
    s = (f >= lo) & (f < hi)
    return 10 * np.log10(np.sum(p[s]) * (f[1] - f[0]))


def _errors_db(reading, rate, truth):
    return np.array([_band_db(reading, rate, lo, hi) - _band_db(truth, FS, lo, hi) for lo, hi in BANDS])


def _rigid_cfg():
    """The default rig with a rigid wheel (no flexible modes): the compensation filter's
    own model of the wheel, so the filter is judged at its design point on it."""
    cfg = load_config(None)
    return dataclasses.replace(cfg, wheel=dataclasses.replace(cfg.wheel, flexible_modes=()))


def _readings(sig, compensation, cfg=None):
    ins = (cfg or load_config(None)).instruments(compensation=compensation)
    return ins, {b.instrument: b for b in ins.process(sig)}


@pytest.fixture(scope="module")
def readings(nominal_signals):
    return {c: _readings(nominal_signals, c) for c in (False, True)}


@pytest.fixture(scope="module")
def rigid_signals(_session_cache):
    """One second of the nominal run of the rigid-wheel rig (same track, same basis)."""
    from solver_bridge.rolling import simulate

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        return simulate(_rigid_cfg().rolling_inputs(), 1.0).arrays


@pytest.fixture(scope="module")
def rigid_readings(rigid_signals):
    return {c: _readings(rigid_signals, c, _rigid_cfg()) for c in (False, True)}


def _floor(sig, cfg=None):
    """Band levels (dB) of each instrument's floor: what it reads where the physics puts
    nothing. Below 1 kHz, its reading of a rig at rest (the sensors' noise); from 1 kHz
    up, its reading of the run's own motion low-passed at 500 Hz, so the quantisation of
    the large low-frequency motion counts too (on a heavy axle box it is the floor)."""
    moving = [k for k in sig if k.endswith(("_force", "_accel")) or k.startswith("rail_accel")]
    quiet = {k: (np.zeros_like(v) if k in moving else v) for k, v in sig.items()}
    sos = signal.butter(8, 500.0, fs=FS, output="sos")
    low = {k: (signal.sosfiltfilt(sos, v, axis=0) if k in moving else v) for k, v in sig.items()}
    hi = np.array([lo >= 1000 for lo, _ in BANDS])
    out = {}
    for c in (False, True):
        (ins, q), (_, m) = _readings(quiet, c, cfg), _readings(low, c, cfg)
        out[c] = {name: np.array([[_band_db((m if h else q)[name].values[:, ax], ins.rate, lo, hi_)
                                   for (lo, hi_), h in zip(BANDS, hi)] for ax in range(blk.values.shape[1])])
                  for name, blk in q.items()}
    return out


@pytest.fixture(scope="module")
def noise_floor(nominal_signals):
    return _floor(nominal_signals)


@pytest.fixture(scope="module")
def rigid_floor(rigid_signals):
    return _floor(rigid_signals, _rigid_cfg())


def _above_floor(truth, floor_db, margin_db=10.0):
    """Bands where the true signal clears the instrument's floor by ``margin_db``."""
    return np.array([_band_db(truth, FS, lo, hi) for lo, hi in BANDS]) > floor_db + margin_db


def _hub_mode_bands(wheel, axis, share=0.5):
    """Bands holding a wheel mode that rides on the hub with at least ``share`` of its
    direction along ``axis``: there the axle carries the rim's reaction."""
    return np.array([any(lo <= m.frequency_hz < hi and m.hub_coupling > 0 and
                         abs((m.direction_x, m.direction_y, m.direction_z)[axis]) >= share
                         for m in wheel.flexible_modes) for lo, hi in BANDS])


def _check_raw_reading(sig, rd, floor, axle_hz, axes=(0, 1, 2)):
    """F_dyn = F - m a_wheel: the contact force well below the wheel-on-axle mode (its
    transmissibility 1 / (1 - (f / f_axle)^2) is +4.6 dB at 800 Hz for a 1.2 kHz axle), a
    transmissibility peak at it, and at least 6 dB low on average an octave above it
    (where the force clears the floor), the more so the higher."""
    ins, b = rd[False]
    dyn = b["wheel1/dynamometer"].values
    for ax in axes:
        e = _errors_db(dyn[:, ax], ins.rate, sig["w1_contact_force"][:, ax])
        # from 300 Hz (above P2, where the whole unsprung mass moves) to 0.6 f_axle: follows the force
        below = np.array([lo >= 300 and hi <= 0.6 * axle_hz[ax] for lo, hi in BANDS])
        assert below.sum() >= 1 and np.all(np.abs(e[below]) < 3.0), ("xyz"[ax], e)
        above = np.array([lo >= 2 * axle_hz[ax] for lo, _ in BANDS])
        above &= _above_floor(sig["w1_contact_force"][:, ax], floor[False]["wheel1/dynamometer"][ax], 6.0)
        assert above.sum() >= 1 and np.mean(e[above]) < -6.0, ("xyz"[ax], e)
        assert np.all(np.diff(e[above]) < 0), ("xyz"[ax], e)


def test_uncompensated_dynamometer_reads_low_above_the_axle_resonance(rigid_signals, rigid_readings, rigid_floor):
    from sensors.dynamometer import axle_model

    _check_raw_reading(rigid_signals, rigid_readings, rigid_floor, axle_model(_rigid_cfg().wheel).axle_hz)


def test_the_wheel_modes_on_the_hub_pass_through_the_dynamometer(nominal_signals, readings, noise_floor,
                                                                  rigid_signals, rigid_readings):
    """The default rig's wheel: its 1-nodal-circle, 0-diameter mode (8127 Hz, mostly
    vertical at the contact) rides on the hub, so the axle (and the dynamometer) carries
    the rim's reaction there: vertically in the 6.3-10 kHz band the reading is well above
    the rigid wheel's. The 1-diameter mode (2337 Hz) rocks the hub - a moment, which the
    force channels do not read - so laterally at it the reading is the rigid wheel's.
    Longitudinally (no wheel mode moves in x) it is the rigid wheel's throughout."""
    from sensors.dynamometer import axle_model

    wheel = load_config(None).wheel
    _check_raw_reading(nominal_signals, readings, noise_floor, axle_model(wheel).axle_hz, axes=(0,))
    ins, b = readings[False]
    ins_r, br = rigid_readings[False]

    def err(ax):
        return (_errors_db(b["wheel1/dynamometer"].values[:, ax], ins.rate, nominal_signals["w1_contact_force"][:, ax]),
                _errors_db(br["wheel1/dynamometer"].values[:, ax], ins_r.rate, rigid_signals["w1_contact_force"][:, ax]))

    e, e_rigid = err(2)
    hub = _hub_mode_bands(wheel, 2)
    assert hub.sum() >= 1 and np.all(e[hub] > e_rigid[hub] + 6.0), (e, e_rigid)
    e, e_rigid = err(1)
    one_d = np.array([lo <= 2337.0 < hi for lo, hi in BANDS])
    assert np.all(np.abs(e[one_d] - e_rigid[one_d]) < 2.0), (e, e_rigid)


def _check_compensation(sig, rd, floor, axes, wheels=(1, 2)):
    ins_off, off = rd[False]
    ins_on, on = rd[True]
    assert "wheel1/dynamometer_compensated" in on and "wheel1/dynamometer_compensated" not in off
    for k in wheels:
        f_true = sig[f"w{k}_contact_force"]
        for ax in axes:
            e_off = _errors_db(off[f"wheel{k}/dynamometer"].values[:, ax], ins_off.rate, f_true[:, ax])
            e_on = _errors_db(on[f"wheel{k}/dynamometer_compensated"].values[:, ax], ins_on.rate, f_true[:, ax])
            # the bands from 1.2 kHz up where the force clears the compensated channel's floor
            hi = np.arange(len(BANDS)) >= 4
            hi &= _above_floor(f_true[:, ax], floor[True][f"wheel{k}/dynamometer_compensated"][ax])
            assert hi.sum() >= 1, (k, "xyz"[ax])
            assert np.mean(np.abs(e_on[hi])) < 0.2 * np.mean(np.abs(e_off[hi])), (k, "xyz"[ax], e_off, e_on)
            # 2 dB in every such band, the wheel-on-box resonance (1.2-1.6 kHz) included
            assert np.all(np.abs(e_on[hi]) < 2.0), (k, "xyz"[ax], e_on)
            assert np.all(np.abs(e_on[:4]) < 0.5), (k, "xyz"[ax], e_on)  # and leaves the band below alone


def test_compensation_recovers_the_force_above_1_2_khz(rigid_signals, rigid_readings, rigid_floor):
    # at its design point (a rigid wheel on the twin's own axle) the filter is exact but
    # for the DAQ's noise and quantisation
    _check_compensation(rigid_signals, rigid_readings, rigid_floor, axes=(0, 1, 2))


def test_compensation_of_the_default_wheel_with_its_hub_riding_modes(nominal_signals, readings, noise_floor):
    """The default rig's wheel: its 1-nodal-circle, 0-diameter mode rides on the hub, so
    its reaction passes through the axle. The filter models them (at its design point, the
    twin's own wheel): 2 dB in every band above the compensated channel's floor from
    1.2 kHz, both wheels, all three axes, and the band below left alone."""
    _check_compensation(nominal_signals, readings, noise_floor, axes=(0, 1, 2))


def test_a_rigid_wheel_filter_misses_the_rims_inertia(nominal_signals, readings, noise_floor):
    # the same readings through the rigid-wheel filter of before (comp_wheel_modes = false):
    # at the hub-riding mode (8127 Hz, vertical share 0.8) it misses the rim's own inertia
    # by more than 6 dB, where the modal filter is within 2 dB
    cfg = load_config(None)
    cfg = dataclasses.replace(cfg, dynamometer=dataclasses.replace(cfg.dynamometer, comp_wheel_modes=False))
    ins_r, rig = _readings(nominal_signals, True, cfg)
    ins_on, on = readings[True]
    f_true = nominal_signals["w1_contact_force"][:, 2]
    e_rigid = _errors_db(rig["wheel1/dynamometer_compensated"].values[:, 2], ins_r.rate, f_true)
    e_modal = _errors_db(on["wheel1/dynamometer_compensated"].values[:, 2], ins_on.rate, f_true)
    hub = _hub_mode_bands(cfg.wheel, 2) & _above_floor(f_true, noise_floor[True]["wheel1/dynamometer_compensated"][2])
    assert hub.any()
    assert np.all(np.abs(e_rigid[hub]) > 6.0) and np.all(np.abs(e_modal[hub]) < 2.0), (e_rigid, e_modal)


@pytest.mark.parametrize("both_on_hub", [False, True])
def test_modal_filter_against_the_solvers_wheel_model(both_on_hub):
    """The filter's closed form (hub + hub-riding modes, the contact force eliminated)
    against the solver's own assembly matrices: with the box held, the compensated force
    per newton of contact force is one newton, delayed by the stated delay: the exact
    estimator to 1e-6 from 100 Hz to 9 kHz, the filter to 8 % from 100 Hz to 7.5 kHz (its
    regularisation's bias and the FIR fit; the 8 kHz band is noise-limited). On the
    default wheel (one mode on the hub) nothing is given up; on a wheel whose 1-diameter
    mode also reacted on the hub (``both_on_hub``) two modes' hub reactions cancel near
    4.1 kHz - there the contact force does not reach the axle, the exact inverse has a
    lightly damped pole and the filter gives that direction up (where its filter factor
    keeps less than 99 % of the exact inverse)."""
    from sensors.dynamometer import HUB_MODE_REGULARISATION, axle_model, estimator_response, hub_mode_matrix
    from solver_bridge.wheel_assembly import wheel_assembly_model

    wheel = load_config(None).wheel
    if both_on_hub:
        wheel = dataclasses.replace(wheel, flexible_modes=tuple(
            dataclasses.replace(m, hub_coupling=1.0) if m.frequency_hz == 2337.0 else m for m in wheel.flexible_modes))
    wm = wheel_assembly_model(wheel)
    axle = axle_model(wheel)
    assert len(axle.modes) == sum(m.hub_coupling > 0 for m in wheel.flexible_modes) == (2 if both_on_hub else 1)
    w_idx = np.arange(3, wm.n)
    f = np.linspace(100.0, 9000.0, 900)
    sc = 1.0 / np.sqrt([m.stiffness_n_per_m for m in axle.modes])
    given_up = np.array([np.linalg.svd(hub_mode_matrix(axle.modes, 2j * np.pi * fi) * np.outer(sc, sc),
                                       compute_uv=False).min() < 3 * HUB_MODE_REGULARISATION for fi in f])
    if both_on_hub:
        assert 0 < given_up.sum() < 0.35 * f.size and 3500 < f[given_up].mean() < 4700
    else:
        assert not given_up.any()
    exact = estimator_response(axle, f, regularisation=0.0)
    for n, fi in enumerate(f):
        s = 2j * np.pi * fi
        Z = wm.K + s * wm.C + s * s * wm.M
        G = -Z[np.ix_([0, 1, 2], [3, 4, 5])] @ np.linalg.solve(Z[np.ix_(w_idx, w_idx)], wm.W[w_idx])[:3]
        assert np.abs(exact[n, :, :3] @ G - np.eye(3)).max() < 1e-6, fi
    for fs in (25600.0, 51200.0):
        comp = InertiaCompensation(fs, DynamometerParameters(compensation=True), axle)
        H = comp.response(f)
        worst, sharp = [], []
        for n, fi in enumerate(f):
            s = 2j * np.pi * fi
            Z = wm.K + s * wm.C + s * s * wm.M
            kc = -Z[np.ix_([0, 1, 2], [3, 4, 5])]  # the axle: k + c s between box and hub
            G = kc @ np.linalg.solve(Z[np.ix_(w_idx, w_idx)], wm.W[w_idx])[:3]  # F_dyn per N of contact force
            err = H[n, :, :3] @ G - np.exp(-s * comp.delay_samples / fs) * np.eye(3)
            worst.append(np.abs(err).max())
            # within 1 % of a hub-riding mode's own resonance (damping ratio 0.002) the estimator's
            # response turns over narrower than a 2.5 ms FIR resolves
            sharp.append(any(abs(fi / m.frequency_hz - 1.0) < 0.01 for m in wheel.flexible_modes if m.hub_coupling > 0))
        worst, sharp = np.array(worst), np.array(sharp)
        assert sharp.sum() <= 0.03 * f.size
        ok = ~given_up & ~sharp & (f <= 7500.0)  # above it the FIRs' fit to the band edge: 5 % at 8 kHz, times the mode's |G|
        assert worst[ok].max() < 0.08, (fs, f[ok][np.argmax(worst[ok])], worst[ok].max())
        if both_on_hub:
            assert worst[given_up].max() > 0.1  # it does give that direction up


def test_axle_box_accelerometers_see_the_box_not_the_wheel(nominal_signals, readings, noise_floor):
    ins, b = readings[False]
    aba = b["wheel1/axlebox"]
    assert aba.channels == ("W1_ABA_X", "W1_ABA_Y", "W1_ABA_Z")
    for ax in range(3):
        box = _errors_db(aba.values[:, ax], ins.rate, nominal_signals["w1_axlebox_accel"][:, ax])
        wheel = _errors_db(aba.values[:, ax], ins.rate, nominal_signals["w1_wheel_centre_accel"][:, ax])
        # reads the axle box to 4 kHz within 0.5 dB, wherever the box's motion clears the
        # sensor's floor by 15 dB (the floor adds 0.14 dB there)
        seen = _above_floor(nominal_signals["w1_axlebox_accel"][:, ax], noise_floor[False]["wheel1/axlebox"][ax], 15.0)
        below_4k = np.arange(len(BANDS)) < 7
        assert seen[:4].sum() >= 2, ("xyz"[ax], box)  # not vacuous: the box's motion is read somewhere below 1.2 kHz
        assert np.all(np.abs(box[below_4k & seen]) < 0.5), ("xyz"[ax], box)
        # far below the wheel above 1.6 kHz, where the wheel's motion is loud enough to tell
        loud = _above_floor(nominal_signals["w1_wheel_centre_accel"][:, ax], noise_floor[False]["wheel1/axlebox"][ax],
                            20.0)
        above = (np.arange(len(BANDS)) >= 5) & loud
        assert above.sum() >= 1, ("xyz"[ax], wheel)
        assert np.all(wheel[above] < -10.0), ("xyz"[ax], wheel)


def test_rail_sensor_and_passby_windows(nominal_signals, readings):
    ins, b = readings[False]
    rail = b["track/s075/rail"]
    assert rail.channels == ("S075_RAIL_X", "S075_RAIL_Y", "S075_RAIL_Z")
    for ax in range(3):
        e = _errors_db(rail.values[:, ax], ins.rate, nominal_signals["rail_accel_s075"][:, ax])
        assert np.all(np.abs(e[:7]) < 0.5), e
    cfg = load_config(None)
    spans = np.asarray(cfg.track.layout.spans_m())
    arc75 = float(np.sum(spans[:74]))
    circ = float(np.sum(spans))
    # 1 s at 13 km/h covers 3.6 m of the 12.6 m ring: wheel 1 starts at sleeper 1 and
    # never gets there; wheel 2, half a ring ahead (6.3 m), passes sleeper 75 (9.2 m)
    # once, about 0.82 s in, with a whole span of samples either side
    assert not passby_windows(nominal_signals["w1_position"], arc75, float(spans[74]), circ)
    pos = nominal_signals["w2_position"]
    wins = passby_windows(pos, arc75, float(spans[74]), circ)
    assert len(wins) == 1 and 0 < wins[0][0] and wins[0][1] < len(pos), wins
    for a, z in wins:
        d = (pos[a:z] - arc75 + 0.5 * circ) % circ - 0.5 * circ
        assert np.all(np.abs(d) <= 0.5 * spans[74] + 1e-12)
        assert z - a == pytest.approx(spans[74] / (13 / 3.6) * FS, rel=0.01)
        assert np.mean(pos[a:z]) % circ == pytest.approx(arc75, abs=2e-3)
    synthetic = np.arange(0, 3 * circ, 1e-3)
    w = passby_windows(synthetic, arc75, float(spans[74]), circ)
    assert len(w) == 3
    for a, z in w:
        assert (z - a) * 1e-3 == pytest.approx(spans[74], abs=2e-3)
        assert np.mean(synthetic[a:z]) % circ == pytest.approx(arc75, abs=2e-3)


def _bank(fs_daq=25600.0, noise=0.0, sens=1e-3, rng=10.0, bits=24, offset=0.0, seed=3):
    cal = ChannelCalibration(sens, offset, rng, noise)
    return DAQBank(FS, DAQSettings(sample_rate_hz=fs_daq, adc_bits=bits), [cal, cal], seed)


def test_clipping_is_flagged_not_wrapped():
    t = np.arange(int(FS)) / FS
    x = 15e3 * np.sin(2 * np.pi * 50 * t)  # 15 kN on a +-10 kN (1 mV/N, +-10 V) channel
    b = _bank().process(np.column_stack([x, 0.1 * x]))
    v = b.value[:, 0]
    over = (b.code[:, 0] == 2**23 - 1) | (b.code[:, 0] == -(2**23))
    assert b.clipped[:, 0].any() and not b.clipped[:, 1].any()
    assert np.array_equal(b.clipped[:, 0], over)
    assert b.clipped[:, 0].mean() == pytest.approx(1 - 2 * np.arcsin(10 / 15) / np.pi, abs=0.01)
    assert v.max() == pytest.approx(10e3, rel=1e-6) and v.min() == pytest.approx(-10e3, rel=1e-6)
    # a wrapped ADC would flip sign at the rails; a clipping one keeps the sign of the input
    xs = signal.sosfilt(anti_alias_sos(FS, DAQSettings()), x)[::2]
    assert np.all(np.sign(v[over]) == np.sign(xs[over]))
    assert b.code[:, 0].max() == 2**23 - 1 and b.code[:, 0].min() == -(2**23)


def test_a_channel_read_as_a_sum_of_two_arrays_is_that_signal():
    """The rigid wheel's dynamometer is formed inside the DAQ loop (contact force plus
    weight times the wheel centre's acceleration): within one code of the same DAQ fed
    the pre-formed signal, noise included, sample by sample."""
    rng = np.random.default_rng(5)
    a = 4500.0 + 300.0 * rng.standard_normal((6000, 3))
    acc = 20.0 * rng.standard_normal((6000, 3))
    summed = _bank(noise=2e-5).process_columns((a, acc), np.array([0, 0]), np.array([2, 1]),
                                               np.array([1, -1]), np.array([-12.5, 0.0]))
    ref = _bank(noise=2e-5).process(np.column_stack([a[:, 2] - 12.5 * acc[:, 2], a[:, 1]]))
    assert np.abs(summed.code.astype(np.int64) - ref.code).max() <= 1
    assert np.array_equal(summed.code[:, 1], ref.code[:, 1])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_block_is_refused_and_leaves_the_daq_as_it_was(bad):
    x = np.random.default_rng(6).standard_normal((4000, 2)) * 100.0
    clean = _bank(noise=2e-5)
    want = np.concatenate([clean.process(x[:2000]).value, clean.process(x[2000:]).value])
    b = _bank(noise=2e-5)
    first = b.process(x[:2000]).value
    y = x[2000:].copy()
    y[1500, 1] = bad
    with pytest.raises(ValueError, match="non-finite"):
        b.process(y)
    assert np.array_equal(np.concatenate([first, b.process(x[2000:]).value]), want)


def test_quantisation_error_within_half_an_lsb():
    rng = np.random.default_rng(0)
    x = rng.uniform(-3e3, 3e3, (20000, 2))  # band-limited white noise peaks above its input: keep it in range
    aa = anti_alias_sos(FS, DAQSettings(sample_rate_hz=FS))
    assert aa.shape[0] >= 1  # a DAQ at the simulation rate keeps its anti-alias band
    for bits in (12, 16, 24):
        bank = _bank(fs_daq=FS, bits=bits)  # at the simulation rate: filtered, not decimated
        b = bank.process(x)
        lsb = 2 * 10.0 / 2**bits / 1e-3  # N per code
        ref = signal.sosfilt(aa, x, axis=0, zi=signal.sosfilt_zi(aa)[:, :, None] * x[0])[0]
        err = np.abs(b.value - ref)
        assert err.max() <= 0.5 * lsb * (1 + 1e-9)
        assert err.max() > 0.4 * lsb  # and really quantised
        assert np.allclose(b.value, b.code * lsb)
        assert np.abs(b.value - x).max() > 10 * lsb  # and the band limit really acts
    # with the anti-alias filter, against scipy's sosfilt of the same design
    bank = _bank(bits=16)
    b = bank.process(x)
    assert not b.clipped.any()
    aa = anti_alias_sos(FS, DAQSettings())
    ref = signal.sosfilt(aa, x, axis=0, zi=signal.sosfilt_zi(aa)[:, :, None] * x[0])[0][::2]
    lsb = 2 * 10.0 / 2**16 / 1e-3
    assert np.abs(b.value - ref).max() <= 0.5 * lsb * (1 + 1e-6)


def test_anti_alias_rejects_content_above_nyquist():
    t = np.arange(int(FS)) / FS
    for f_in, expect_db in ((15000.0, None), (20000.0, None), (5000.0, 0.0), (9500.0, 0.0)):
        x = 1000.0 * np.sin(2 * np.pi * f_in * t)
        v = _bank().process(np.column_stack([x, x])).value[2000:, 0]
        gain_db = 20 * np.log10(np.std(v) / np.std(x))
        if expect_db is None:  # above the DAQ's 12.8 kHz Nyquist: would alias into the band
            assert gain_db < -80.0, (f_in, gain_db)
        else:
            assert abs(gain_db) < 0.1, (f_in, gain_db)


def test_noise_floor_level_whiteness_and_independence():
    bank = _bank(noise=2e-5)
    b = bank.process(np.zeros((4 * int(FS), 2)))
    n = b.value  # N: 2e-5 V / 1 mV/N = 0.02 N rms
    assert np.std(n, axis=0) == pytest.approx([0.02, 0.02], rel=0.03)
    assert abs(np.corrcoef(n[:, 0], n[:, 1])[0, 1]) < 0.02
    f, p = signal.welch(n[:, 0], 25600.0, nperseg=1024)
    band = (f > 200) & (f < 12000)
    assert np.std(10 * np.log10(p[band])) < 0.5  # white within half a dB
    z = np.empty((400000, 1))
    fill_normal(channel_states(11, 1), z)
    from scipy import stats

    assert stats.kstest(z[:, 0], "norm").pvalue > 0.01
    assert abs(stats.kurtosis(z[:, 0])) < 0.03


def test_cascade_matches_scipy():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((5000, 3))
    sos = [signal.butter(4, 0.2, output="sos"), signal.ellip(6, 0.1, 60, 0.3, output="sos"), signal.butter(1, 0.1, output="sos")]
    y = np.empty_like(x)
    st = stack_sections(sos)
    zi = np.zeros((3, st.shape[1], 2))
    cascade(x, st, zi, y)
    for c in range(3):
        assert np.allclose(y[:, c], signal.sosfilt(sos[c], x[:, c]), rtol=1e-10, atol=1e-12)


def _split_run(sig, cuts, comp):
    ins = load_config(None).instruments(compensation=comp)
    outs = []
    for a, z in zip(cuts[:-1], cuts[1:]):
        outs.append(ins.process({k: v[a:z] for k, v in sig.items() if np.ndim(v) and len(v) == len(sig["t"])}))
    return {b.instrument: np.concatenate([o[i].values for o in outs]) for i, b in enumerate(outs[0])}, \
        {b.instrument: np.concatenate([o[i].clipped for o in outs]) for i, b in enumerate(outs[0])}


def test_streaming_gives_the_same_samples_for_any_blocking(nominal_signals):
    n = len(nominal_signals["t"])
    sig = {k: v[: n // 2] for k, v in nominal_signals.items() if np.ndim(v) and len(v) == n}
    sig["t"] = nominal_signals["t"][: n // 2]
    m = len(sig["t"])
    rng = np.random.default_rng(5)
    cuts_many = np.unique(np.concatenate([[0, m], rng.integers(1, m, 37), [1, 2, 3]]))
    for comp in (False, True):
        one_v, one_c = _split_run(sig, [0, m], comp)
        many_v, many_c = _split_run(sig, list(cuts_many), comp)
        for name in one_v:
            assert np.array_equal(one_v[name], many_v[name]), name
            assert np.array_equal(one_c[name], many_c[name]), name


def test_compensation_filter_design_is_documented_and_stable():
    from sensors.dynamometer import axle_model
    from solver_bridge.rolling_parameters import WheelAssembly

    axle = axle_model(WheelAssembly())
    # every section of every IIR stage stable (the DAQ's anti-alias filters, decimating
    # or at the simulation rate); the compensation is FIR only: two FIRs per axis
    for fs in (25600.0, 51200.0):
        comp = InertiaCompensation(fs, DynamometerParameters(compensation=True), axle)
        sos = anti_alias_sos(FS, DAQSettings(sample_rate_hz=fs))
        assert sos.ndim == 2 and sos.shape[1] == 6 and sos.shape[0] >= 1
        for sec in sos:
            assert np.all(np.abs(np.roots(sec[3:])) < 1.0), (fs, sec)
        assert np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)) == pytest.approx(1.0, abs=1e-12)
        assert comp.band.sum() == pytest.approx(1.0, abs=1e-12) and np.allclose(comp.band, comp.band[::-1])
        # the discrete path against the estimator it stands for: the dynamometer path and
        # the box path in the same ratio as 1 + m s^2 / (k + c s) to m, to 0.1 dB and 0.5
        # degrees from 100 Hz to the band edge, axle resonance included (the compensated
        # force there is a 4 % difference of large terms)
        f = np.linspace(100.0, comp.p.comp_band_hz, 400)
        H, T = comp.response(f), comp.target(f)
        nyq = comp.response(np.array([0.485 * fs]))[0]
        for ax in range(3):
            hf, hb = H[:, ax, ax], H[:, ax, 3 + ax]
            tf, tb = T[:, ax, ax], T[:, ax, 3 + ax]
            ratio = (hf / hb) / (tf / tb)
            assert np.abs(20 * np.log10(np.abs(ratio))).max() < 0.1, (fs, ax)
            assert np.abs(np.degrees(np.angle(ratio))).max() < 0.5, (fs, ax)
            # and the whole is the band limit: flat (0.06 dB) in band, at least 25 dB down near Nyquist
            assert np.abs(20 * np.log10(np.abs(hb / comp.mass))).max() < 0.06
            assert 20 * np.log10(np.abs(nyq[ax, 3 + ax] / comp.mass)) < -25.0
        assert np.abs(H[:, :, :3] - np.eye(3) * H[:, :, :3]).max() == 0.0  # a rigid wheel: no axis feeds another
        # a constant delay, the one stated
        for f0 in (100.0, 1000.0, 5000.0, 9000.0):
            assert comp.delay_s(f0) == pytest.approx(comp.delay_samples / fs, rel=1e-6)
        # the stated delay is the path's: a band-limited pulse through the box path comes
        # out delay_s later (its centre of energy)
        n = 4096
        t = np.arange(n) / fs
        pulse = np.exp(-0.5 * ((t - 0.05) / 2e-4) ** 2)  # ~1 kHz wide
        c2 = InertiaCompensation(fs, DynamometerParameters(compensation=True), axle)
        y = c2.process(np.zeros((n, 3)), np.column_stack([pulse] * 3))[:, 2] / comp.mass
        lag = np.sum(t * y**2) / np.sum(y**2) - np.sum(t * pulse**2) / np.sum(pulse**2)
        assert lag == pytest.approx(comp.delay_s(500.0), rel=0.05, abs=0.5 / fs), (fs, lag, comp.delay_s(500.0))
        assert comp.delay_s(1000.0) < 1e-3
    with pytest.raises(ValueError, match="comp_band_hz"):
        InertiaCompensation(12800.0, DynamometerParameters(compensation=True), axle)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def sim_file(tmp_path_factory, nominal_signals):
    p = tmp_path_factory.mktemp("sim") / "sim.npz"
    np.savez(p, **{k: v[:12800] if np.ndim(v) else v for k, v in nominal_signals.items()})
    return p


def test_cli_instruments_writes_readings(sim_file, tmp_path):
    out = tmp_path / "ins.npz"
    r = _cli("instruments", "--sim", str(sim_file), "--compensation", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["daq_rate_hz"] == 25600.0
    names = [i["instrument"] for i in s["instruments"]]
    assert "wheel2/dynamometer_compensated" in names and "track/s075/rail" in names
    with np.load(out) as z:
        assert z["wheel1_dynamometer"].shape == (6400, 3)
        assert list(z["wheel1_axlebox_channels"]) == ["W1_ABA_X", "W1_ABA_Y", "W1_ABA_Z"]


SENSOR_OK = """
[daq]
sample_rate_hz = 51200.0

[[sensor]]
name = "DYN_Z"
type = "dynamometer"
location = "wheel1"
axis = "z"
unit = "N"
sensitivity_v_per_unit = 1e-3
range_v = 10.0
"""


@pytest.mark.parametrize("edit, field", [
    (('type = "dynamometer"', 'type = "strain_gauge"'), "type"),
    (("sample_rate_hz = 51200.0", "sample_rate_hz = 20000.0"), "daq.sample_rate_hz"),
    (("sensitivity_v_per_unit = 1e-3", "sensitivity_v_per_unit = 0.0"), "sensitivity_v_per_unit"),
    (('axis = "z"', 'axis = "w"'), "axis"),
    (('location = "wheel1"', 'location = "sleeper75"'), "location"),
])
def test_bad_sensor_file_is_a_one_line_error(sim_file, tmp_path, edit, field):
    bad = tmp_path / "sensors.toml"
    bad.write_text(SENSOR_OK.replace(*edit))
    out = tmp_path / "ins.npz"
    r = _cli("instruments", "--sim", str(sim_file), "--sensors", str(bad), "--out", str(out))
    assert r.returncode == 2, r.stderr
    msg = r.stderr.strip()
    assert "\n" not in msg and str(bad) in msg and field in msg, msg
    assert not out.exists()
    ok = tmp_path / "ok.toml"
    ok.write_text(SENSOR_OK)
    assert _cli("instruments", "--sim", str(sim_file), "--sensors", str(ok), "--out", str(out)).returncode == 0


def test_bad_simulation_file_and_rig_daq_settings(sim_file, tmp_path):
    z = dict(np.load(sim_file))
    z["w1_contact_force"][100, 2] = np.nan
    nan = tmp_path / "nan.npz"
    np.savez(nan, **z)
    r = _cli("instruments", "--sim", str(nan), "--out", str(tmp_path / "o.npz"))
    assert r.returncode == 2 and "w1_contact_force" in r.stderr and "NaN" in r.stderr
    del z["w1_axlebox_accel"]
    miss = tmp_path / "miss.npz"
    np.savez(miss, **z)
    r = _cli("instruments", "--sim", str(miss), "--out", str(tmp_path / "o.npz"))
    assert r.returncode == 2 and "w1_axlebox_accel" in r.stderr
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(sim_file.read_bytes()[:5000])
    r = _cli("instruments", "--sim", str(trunc), "--out", str(tmp_path / "o.npz"))
    assert r.returncode == 2 and "trunc.npz" in r.stderr
    rig = tmp_path / "rig.toml"
    rig.write_text("[daq]\nsample_rate_hz = 16000.0\n")
    r = _cli("instruments", "--sim", str(sim_file), "--config", str(rig), "--out", str(tmp_path / "o.npz"))
    assert r.returncode == 2 and "daq.sample_rate_hz" in r.stderr and "\n" not in r.stderr.strip()
    rig.write_text("[daq]\nsample_rate_hz = 51200.0\n[dynamometer]\ncompensation = true\n")
    r = _cli("instruments", "--sim", str(sim_file), "--config", str(rig), "--out", str(tmp_path / "o.npz"), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["daq_rate_hz"] == 51200.0 and any(i["instrument"].endswith("compensated") for i in s["instruments"])


def test_default_sensor_set_is_the_rigs():
    s = default_sensor_set()
    names = [x.name for x in s.sensors]
    assert len(names) == 15 and len(set(names)) == 15
    ins = Instruments(FS, s)
    assert set(ins.groups) == {"wheel1/dynamometer", "wheel1/axlebox", "wheel2/dynamometer", "wheel2/axlebox",
                               "track/s075/rail"}


def _static_signals(n: int, fs: float = FS) -> dict:
    """A rig standing still under its preload, braking and steering forces: constant
    contact forces, no motion."""
    f = np.tile([230.0, -100.0, 4500.0], (n, 1))
    zero = np.zeros((n, 3))
    sig = {"t": np.arange(n) / fs, "rail_accel_s075": zero}
    for k in (1, 2):
        sig.update({f"w{k}_contact_force": f, f"w{k}_wheel_centre_accel": zero, f"w{k}_axlebox_accel": zero,
                    f"w{k}_wheel_accel": zero})
    return sig


@pytest.mark.parametrize("rate", [25600.0, 51200.0])
def test_recordings_start_settled(rate):
    # every filter state starts at the first sample's steady state: a static load reads
    # as itself from the first sample on (within the noise floor), the compensated
    # channel included; before, W1_DYN_Z read 11, 357, 2146, 4886, 5169 N
    cfg = load_config(None)
    cfg = dataclasses.replace(cfg, daq=dataclasses.replace(cfg.daq, sample_rate_hz=rate))
    ins = cfg.instruments(compensation=True)
    out = {b.instrument: b for b in ins.process(_static_signals(8192))}
    for name, b in out.items():
        want = np.array([230.0, -100.0, 4500.0]) if "dynamometer" in name else np.zeros(3)
        tail = b.values[len(b.values) // 2:]
        noise = 6.0 * tail.std(axis=0)  # six noise rms
        assert np.all(np.abs(tail.mean(axis=0) - want) < 0.1 * noise + 1e-9), (name, tail.mean(axis=0))
        assert np.all(np.abs(b.values[:5] - want) < noise), (name, b.values[:5], noise)


def test_recordings_start_at_their_level(nominal_signals, readings):
    # the rolling run: every dynamometer channel's first sample within 1 % (or 1 N) of the
    # physics it reads at that instant - no start transient - the compensated force within
    # 2 % (or 2 N) of the contact force (at its first sample it knows the box's motion and
    # the axle's load, not the wheel's past). Not "its level 10 ms later": the rig moves
    # (P2, 116 Hz, swings Fz by 160 N in 10 ms)
    m = load_config(None).wheel.wheel_mass_kg
    for comp in (False, True):
        ins, b = readings[comp]
        for name in [k for k in b if "dynamometer" in k]:
            k = int(name[5])
            f0 = nominal_signals[f"w{k}_contact_force"][0]
            if "compensated" in name:
                want, rel, floor = f0, 0.02, 2.0
            else:
                want, rel, floor = f0 - m * nominal_signals[f"w{k}_wheel_centre_accel"][0], 0.01, 1.0
            for i, ch in enumerate(b[name].channels):
                x = b[name].values[:, i]
                assert abs(x[0] - want[i]) <= max(rel * abs(want[i]), floor), (ch, x[:5], want[i])


def test_one_source_for_the_wheel_mass_and_a_filter_of_the_rig_teams_own():
    # the dynamometer's mass below the sensor is the wheel model's; the compensation's
    # estimates in [dynamometer] change the filter only, never the physical reading
    from twin.config import config_from_toml

    n = 4096
    rng = np.random.default_rng(3)
    sig = _static_signals(n)
    for k in (1, 2):
        sig[f"w{k}_wheel_centre_accel"] = rng.standard_normal((n, 3)) * 50.0
        sig[f"w{k}_axlebox_accel"] = rng.standard_normal((n, 3)) * 5.0
    base = load_config(None)
    heavy = config_from_toml("[wheel]\nwheel_mass_kg = 4.5\n")
    rig = config_from_toml("[dynamometer]\ncompensation = true\ncomp_axle_bending_hz = 1210.0\n"
                           "comp_axle_damping_ratio = 0.03\ncomp_mass_kg = 3.4\n")
    assert base.instruments().axle.mass_below_kg == base.wheel.wheel_mass_kg
    assert heavy.instruments().axle.mass_below_kg == 4.5

    def dyn(cfg, comp=None):
        return {b.instrument: b.values for b in cfg.instruments(compensation=comp).process(sig)}

    d0, dh, dr = dyn(base, True), dyn(heavy, True), dyn(rig)
    assert np.array_equal(d0["wheel1/dynamometer"], dr["wheel1/dynamometer"])  # the filter's estimates: reading unchanged
    assert not np.allclose(d0["wheel1/dynamometer"], dh["wheel1/dynamometer"])  # the wheel model's mass: it changes
    assert not np.allclose(d0["wheel1/dynamometer_compensated"], dr["wheel1/dynamometer_compensated"])
    with pytest.raises(Exception, match="dynamometer.mass_below_kg"):
        config_from_toml("[dynamometer]\nmass_below_kg = 3.5\n")


def test_dynamometer_reads_the_solvers_axle_force_where_it_gives_one():
    # a wheel whose flexible modes react on the hub: the solver's force through the axle
    # is the reading, not the rigid wheel's F - m a
    n = 4096
    sig = _static_signals(n)
    rng = np.random.default_rng(4)
    axle = np.array([230.0, -100.0, 4500.0]) + rng.standard_normal((n, 3)) * 20.0
    ins = load_config(None).instruments()
    rigid = {b.instrument: b.values for b in load_config(None).instruments().process(sig)}
    sig["w1_axle_force"] = axle
    got = {b.instrument: b.values for b in ins.process(sig)}
    ref = signal.sosfilt(ins.bank.sos, axle, axis=0, zi=ins.bank.zi_unit[:, :, None] * axle[0])[0][::2]
    assert np.abs(got["wheel1/dynamometer"] - ref).max() < 0.2  # its DAQ reading (noise floor 0.02 N rms)
    assert np.array_equal(got["wheel2/dynamometer"], rigid["wheel2/dynamometer"])  # wheel 2: no such array
