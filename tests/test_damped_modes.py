"""The damped (complex) modes keep the track's non-proportional damping: exact against a
direct solve of the same modal system, and - with the residual flexibility of the modes
above the basis's top - close to the full model's direct solve at the rail head."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import find_peaks

from solver_bridge.damped_modes import DampedModes, damped_modes, damped_receptance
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


def _kernel_receptance(run, load_shape: np.ndarray, read_shape: np.ndarray, d: int, f: np.ndarray,
                       n_steps: int = 16384) -> np.ndarray:
    """Receptance (m/N) of the rolling kernel's own damped track, direction d: a unit
    impulse on the rail through :func:`solver_bridge.damped_kernel.fused_d` (the pass
    every rolling step makes), the acceleration it reads at ``read_shape`` transformed
    (the impulse as the first-order hold sees it: a triangle over two steps)."""
    from solver_bridge.damped_kernel import fused_d

    nc = load_shape.shape[1]
    qp, vp, fc = np.zeros(nc), np.zeros(nc), np.zeros(nc)
    zero = np.zeros_like(load_shape)
    F, res, acc = np.zeros((2, 3)), np.zeros(20), np.zeros(n_steps)
    for s in range(n_steps):
        F[0, d] = -1.0 / run.dt if s == 0 else 0.0  # the kernel's F acts on the wheel: -F on the rail
        fused_d(qp, vp, run.pc, run.rc, read_shape, load_shape, load_shape, 0.0, zero, zero, 0.0, load_shape,
                load_shape, 0.0, zero, zero, 0.0, F, res, fc)
        acc[s] = res[d]
    t = np.arange(n_steps) * run.dt
    a = np.exp(-2j * np.pi * np.outer(f, t)) @ acc * run.dt / np.sinc(f * run.dt) ** 2
    return a / -(2 * np.pi * f) ** 2


@pytest.mark.slow
def test_the_rolling_kernels_damped_track_matches_the_direct_solve_at_the_rail_head():
    """With ``coupled_damping`` the rolling kernel steps the damped modes, and the modes
    above 12 kHz sit at the contact as a static compliance: its point receptance at the
    rail head over the sensor sleeper, stepped by the kernel's own pass, against the
    direct solve the hammer calibration uses, per 1/3-octave band 100 Hz - 6.3 kHz -
    vertical within 1 dB (measured 0.7), the rail sensor's view of a load half a span
    before it within 1 dB (0.5), lateral within 1.5 dB (1.2, 2 kHz), longitudinal
    within 3 dB (2.6 at 160 Hz: the sleeper modes the rail-share rule drops; 1.3 with
    keep_all_below_hz = 400) - and every vertical direct-solve peak of 3 dB prominence
    within 2 %. (The diagonal damping the kernel steps by default is 6.4, 3.0, 3.7 and
    3.5 dB off; bench/modal_track.py.)"""
    import dataclasses

    from solver_bridge.damped_modes import residual_receptance
    from solver_bridge.frf import point_receptance
    from solver_bridge.rolling import RollingRun
    from solver_bridge.track_modal import node_point_shape
    from twin.config import load_config

    cfg = load_config(None)
    inp = cfg.rolling_inputs()
    run = RollingRun(dataclasses.replace(inp, simulation=dataclasses.replace(inp.simulation, coupled_damping=True,
                                                                              settle_s=0.0)))
    tr, model = run.track, run.model
    assert tr.residual is not None and tr.residual.shape[0] == model.mesh.n_rail_nodes  # joints' twin nodes too
    assert run.q.size == 2 * run.pc.shape[1] + run.rc.shape[1] > 1.9 * tr.n_modes
    f = np.geomspace(CENTRES[0] * 2 ** (-1 / 6), CENTRES[-1] * 2 ** (1 / 6), 24 * CENTRES.size)
    node = int(model.mesh.rail_node_at_sleeper[cfg.track.layout.sensor_sleeper - 1])
    half = cfg.track.mesh.rail_elements_per_span // 2
    off = model.rail_point_offset("head")
    # the kernel's residual table at the sensor's arc is the basis's residual there (the
    # patch averages it over +-a; the rail's ends of a 16 mm element barely differ)
    arc = float(model.mesh.rail_arc_m[node])
    i = int(round(arc / run.knot_m)) % run.rq_tab.shape[0]
    point = [residual_receptance(tr, node, off, np.eye(3)[c], node, off, np.eye(3)[c]) for c in range(3)]
    assert np.allclose(np.diag(run.rq_tab[i]), point, rtol=0.05), (np.diag(run.rq_tab[i]), point)
    for a, d, tol in ((node, 2, 1.0), (node - half, 2, 1.0), (node, 1, 1.5), (node, 0, 3.0)):
        e = np.eye(3)[d]
        kernel = _kernel_receptance(run, run.kernel_shape(node_point_shape(tr, a, off)),
                                    run.kernel_shape(node_point_shape(tr, node, off)), d, f)
        kernel = kernel + (residual_receptance(tr, a, off, e, node, off, e) if a == node else 0.0)
        direct = point_receptance(model, model.point_vector(a, off, e), model.point_vector(node, off, e), f)
        err = _bands(f, kernel) - _bands(f, direct)
        assert np.max(np.abs(err)) <= tol, (a, d, np.round(err, 1))
        if d == 2 and a == node:
            ip, _ = find_peaks(20 * np.log10(np.abs(direct)), prominence=3.0)
            im, _ = find_peaks(20 * np.log10(np.abs(kernel)), prominence=1.0)
            assert ip.size >= 3
            for i in ip:
                assert np.min(np.abs(f[im] / f[i] - 1)) <= 0.02, f[i]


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
