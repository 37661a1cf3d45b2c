"""The damped (complex) modes keep the track's non-proportional damping: exact against a
direct solve of the same modal system, and - with the residual flexibility of the modes
above the basis's top - close to the full model's direct solve at the rail head."""

from __future__ import annotations

import numpy as np
from scipy.signal import find_peaks

from solver_bridge.damped_modes import DampedModes, damped_modes, damped_point_receptance, damped_receptance
from solver_bridge.track_modal import ModalTrack


def _toy_track(damping: np.ndarray, omega: np.ndarray) -> ModalTrack:
    n = omega.size
    z = np.zeros(1)
    return ModalTrack(omega, np.diag(damping) / (2 * omega), np.zeros((1, 6, n)), z, np.zeros((1, 2), np.int64), z, z,
                      0.0, 1.0, n, damping_matrix=damping)


def test_damped_modes_equal_the_coupled_modal_solve():
    # two modes 3 % apart with a damper that couples them strongly, and one overdamped
    omega = 2 * np.pi * np.array([1000.0, 1030.0, 300.0])
    D = np.array([[800.0, 700.0, 50.0], [700.0, 900.0, 0.0], [50.0, 0.0, 6000.0]])
    dm = damped_modes(_toy_track(D, omega))
    assert isinstance(dm, DampedModes)
    assert np.sum(~dm.conjugated) == 2  # 6000 > 2 * omega_3: one motion, two real poles
    f = np.geomspace(100.0, 5000.0, 200)
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=3), rng.normal(size=3)
    exact = np.array([a @ np.linalg.solve(np.diag(omega**2) + 2j * np.pi * fi * D - (2 * np.pi * fi) ** 2 * np.eye(3), b)
                      for fi in f])
    got = damped_receptance(dm, a, b, f)
    assert np.max(np.abs(got / exact - 1)) < 1e-9
    # the diagonal alone is what the coupling changes (it is not a small correction here)
    diag = np.sum(a * b / (omega**2 - (2 * np.pi * f[:, None]) ** 2 + 2j * np.pi * f[:, None] * np.diag(D)), axis=1)
    assert np.max(np.abs(20 * np.log10(np.abs(diag / exact)))) > 3.0


def test_damped_modes_of_proportional_damping_are_the_classical_modes():
    omega = 2 * np.pi * np.array([200.0, 700.0, 2500.0])
    zeta = np.array([0.02, 0.1, 0.05])
    dm = damped_modes(_toy_track(np.diag(2 * zeta * omega), omega))
    order = np.argsort(dm.poles.imag)
    assert np.allclose(np.abs(dm.poles[order]), omega, rtol=1e-12)
    assert np.allclose(-dm.poles[order].real / np.abs(dm.poles[order]), zeta, rtol=1e-10)


CENTRES = 1000.0 * 2.0 ** (np.arange(-10, 9) / 3.0)  # 100 Hz .. 6.3 kHz


def _bands(f: np.ndarray, h: np.ndarray) -> np.ndarray:
    return np.array([10 * np.log10(np.mean(np.abs(h[(f >= c * 2 ** (-1 / 6)) & (f < c * 2 ** (1 / 6))]) ** 2))
                     for c in CENTRES])


def test_damped_track_with_residual_matches_the_direct_solve_at_the_rail_head():
    """The default track's kept modes, damped as the dampers damp them, plus the static
    flexibility of the modes above 12 kHz: the vertical point receptance over the sensor
    sleeper within 1 dB of the direct solve per 1/3-octave band (100 Hz - 6.3 kHz), the
    rail sensor's view of a load half a span before and after it and the lateral point
    receptance within 1.5 dB (measured: 0.5, 0.5, 1.2 and 1.0 dB; bench/modal_track.py),
    every vertical direct-solve peak of 3 dB prominence within 2 %. (The diagonal damping
    the kernel steps today is 6.4, 3.0, 3.8 and 3.7 dB off.)"""
    from solver_bridge.frf import point_receptance
    from solver_bridge.track_modal import modal_track
    from solver_bridge.track_model import assemble
    from twin.config import load_config

    cfg = load_config(None)
    model = assemble(cfg.track)
    tr = modal_track(model, cfg.simulation.modal_fmax_hz, cfg.simulation.rail_share_min)
    assert tr.residual is not None and tr.residual.shape[0] == model.mesh.n_rail_nodes  # joints' twin nodes too
    dm = damped_modes(tr)
    f = np.geomspace(CENTRES[0] * 2 ** (-1 / 6), CENTRES[-1] * 2 ** (1 / 6), 24 * CENTRES.size)
    node = int(model.mesh.rail_node_at_sleeper[cfg.track.layout.sensor_sleeper - 1])
    half = cfg.track.mesh.rail_elements_per_span // 2
    for a, where, d, tol in ((node, "head", 2, 1.0), (node - half, "head", 2, 1.5), (node + half, "head", 2, 1.5),
                             (node, "gauge", 1, 1.5)):
        e = np.zeros(3)
        e[d] = 1.0
        off = model.rail_point_offset(where)
        direct = point_receptance(model, model.point_vector(a, off, e), model.point_vector(node, off, e), f)
        modal = damped_point_receptance(tr, dm, a, off, e, node, off, e, f)
        err = _bands(f, modal) - _bands(f, direct)
        assert np.max(np.abs(err)) <= tol, (a, where, np.round(err, 1))
        if d == 2:
            ip, _ = find_peaks(20 * np.log10(np.abs(direct)), prominence=3.0)
            im, _ = find_peaks(20 * np.log10(np.abs(modal)), prominence=1.0)
            assert ip.size >= 3
            for i in ip:
                assert np.min(np.abs(f[im] / f[i] - 1)) <= 0.02, (where, f[i])


def test_real_blocks_carry_the_damped_modes_exactly():
    """The real first-order form a kernel steps (two real shape columns per complex pair,
    one per real pole) has the damped modes' receptance."""
    from solver_bridge.damped_modes import real_form

    omega = 2 * np.pi * np.array([1000.0, 1030.0, 300.0])
    D = np.array([[800.0, 700.0, 50.0], [700.0, 900.0, 0.0], [50.0, 0.0, 6000.0]])
    dm = damped_modes(_toy_track(D, omega))
    rf = real_form(dm)
    assert rf.columns.shape[1] == 2 * int(np.sum(dm.conjugated)) + int(np.sum(~dm.conjugated))
    f = np.geomspace(100.0, 5000.0, 200)
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=3), rng.normal(size=3)
    assert np.max(np.abs(rf.receptance(a, b, f) / damped_receptance(dm, a, b, f) - 1)) < 1e-9
