"""The fast model's track (issue 21): a rational fit with poles shared round the ring
stands for the exact rolling model's track at the moving contact."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from solver_bridge.moving_track import (
    PAIRS,
    Patch,
    cached_moving_track,
    exact_receptance,
    fit_moving_track,
    fit_sensor_path,
    moving_load_exact,
    moving_load_fitted,
)
from solver_bridge.rolling import KNOT_M, steady_contact
from solver_bridge.track_modal import modal_track
from solver_bridge.track_model import assembled
from twin.config import load_config

# the whole ring's fit (about a minute) and two moving-load runs through every mode
pytestmark = pytest.mark.slow

CENTRES = 1000.0 * 2.0 ** (np.arange(-10, 11) / 3.0)  # 100 Hz .. 10 kHz


def _bands(f, num, den):
    out = []
    for c in CENTRES:
        m = (f >= c * 2 ** (-1 / 6)) & (f < c * 2 ** (1 / 6))
        out.append(10 * np.log10(num[m].sum() / den[m].sum()))
    return np.array(out)


@pytest.fixture(scope="module")
def fitted(_session_cache):
    cfg = load_config(None)
    sim = cfg.simulation
    model = assembled(cfg.track)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        tr = modal_track(model, sim.modal_fmax_hz, sim.rail_share_min, keep_below_hz=sim.keep_all_below_hz)
    patch = Patch(steady_contact(cfg.rolling_inputs()).patch.a_m, KNOT_M)
    joints = tuple(float(x) for x in model.mesh.joint_arc_m)
    mt = fit_moving_track(tr, patch=patch, joints_arc_m=joints)
    j = cfg.track.layout.sensor_sleeper - 1
    s0 = float(model.mesh.rail_arc_m[int(model.mesh.rail_node_at_sleeper[j])])
    return tr, mt, patch, joints, s0


def test_fitted_receptance_between_its_table_points_and_across_the_joints(fitted):
    tr, mt, patch, joints, _ = fitted
    f = np.geomspace(80.0, 11500.0, 500)
    rng = np.random.default_rng(5)
    for arcs, worst_db in ((rng.uniform(0, tr.circumference_m, 16), 1.5),
                           (np.array([x + d for x in joints for d in (-0.8e-3, 0.2e-3, 1.7e-3)]), 0.75)):
        he = exact_receptance(tr, arcs, f, patch)
        for q, a in enumerate(arcs):
            hf = mt.receptance(a, f)
            for c in range(3):
                h = he[:, q, c]
                err = _bands(f, np.abs(hf[:, c, c] - h) ** 2 + np.abs(h) ** 2, np.abs(h) ** 2)
                assert err.max() < worst_db, (a, "xyz"[c], err.round(2))


def test_moving_load_through_the_fit_follows_the_exact_modes(fitted):
    """A broadband force moving at 13 km/h over the instrumented sleeper's spans: the
    rail head's displacement band by band, and the sleeper passing under the steady
    forces alone (the moving-frame form reads the force's past through the receptance at
    the present position)."""
    tr, mt, patch, _, s0 = fitted
    fs = 51200.0
    n = int(0.08 * fs)
    x = s0 + 13.0 / 3.6 * np.arange(n) / fs
    rng = np.random.default_rng(2)
    mean = np.array([230.0, 100.0, 4500.0])
    force = mean + rng.normal(size=(n, 3)) * np.array([30.0, 30.0, 300.0])
    ue, uf = moving_load_exact(tr, x, force, 1 / fs, patch), moving_load_fitted(mt, x, force, 1 / fs)
    cut = int(0.03 * fs)
    # x, the rail's slope under the head, needs the fine table (at 2.6 mm: 1.5-3.6 dB off)
    for c, limit in ((0, 1.5), (1, 0.5), (2, 0.5)):
        fw, pa = welch(ue[cut:, c], fs, nperseg=2048)
        _, pb = welch(uf[cut:, c], fs, nperseg=2048)
        err = _bands(fw, pb, pa)
        assert np.nanmax(np.abs(err)) < limit, ("xyz"[c], err.round(1))
        assert abs(uf[cut:, c].mean() / ue[cut:, c].mean() - 1) < 0.015
    steady = np.tile(mean, (n, 1))
    ue, uf = moving_load_exact(tr, x, steady, 1 / fs, patch)[cut:], moving_load_fitted(mt, x, steady, 1 / fs)[cut:]
    for c in range(3):
        assert abs(np.ptp(uf[:, c]) / np.ptp(ue[:, c]) - 1) < 0.03, "xyz"[c]


def test_the_rail_sensor_path_follows_the_exact_modes_through_a_pass_by(fitted):
    """The sensor's acceleration per contact force, its poles on sources near the sensor,
    computed block-wise after the fact (no feedback into the contact), and in two blocks
    the same as in one."""
    tr, mt, patch, _, s0 = fitted
    span = tr.circumference_m / 100
    near = mt.positions_m[np.abs(mt.positions_m - s0) < 3.5 * span]
    sp = fit_sensor_path(tr, s0, near, span, patch=patch)
    fs = 51200.0
    v = 13.0 / 3.6
    n = int(5.0 * span / v * fs)
    x = s0 - 2.5 * span + v * np.arange(n) / fs
    force = np.array([230.0, 100.0, 4500.0]) + np.random.default_rng(8).normal(size=(n, 3)) * np.array([30, 30, 300])
    _, ae = moving_load_exact(tr, x, force, 1 / fs, patch, sensor_arc_m=s0)
    af, _ = sp.response(x, force, 1 / fs)
    cut = int(0.01 * fs)
    for c in range(3):
        fw, pa = welch(ae[cut:, c], fs, nperseg=2048)
        _, pb = welch(af[cut:, c], fs, nperseg=2048)
        err = _bands(fw, pb, pa)
        assert np.nanmax(np.abs(err)) < 1.0, ("xyz"[c], err.round(1))
    h = n // 2
    a1, st = sp.response(x[:h], force[:h], 1 / fs)
    a2, _ = sp.response(x[h:], force[h:], 1 / fs, state=st)
    assert np.allclose(np.concatenate([a1, a2]), af, rtol=0, atol=1e-9 * np.abs(af).max())


def test_the_fit_is_cached_bit_exact(fitted, tmp_path):
    tr, mt, patch, joints, _ = fitted
    path = tmp_path / "moving.npz"
    args = dict(n_pairs=6, position_step_m=0.05, pole_positions=4, n_iter=2, n_freq=60, patch=patch,
                joints_arc_m=joints)
    first = cached_moving_track(tr, path, **args)
    assert path.exists()
    again = cached_moving_track(tr, path, **args)
    for a, b in ((first.poles, again.poles), (first.residues, again.residues), (first.constant, again.constant),
                 (first.positions_m, again.positions_m)):
        assert np.array_equal(a, b)
    assert PAIRS[2] == (2, 2)
