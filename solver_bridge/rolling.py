"""Rolling simulation: two wheel assemblies running round the ring track.

The track is the modal reduction of the ring FE model (:mod:`solver_bridge.track_modal`),
each wheel assembly its small linear model (:mod:`solver_bridge.wheel_assembly`), and
the two couple through non-linear Hertz and creep contact (:mod:`solver_bridge.contact`)
at points that move along the rail at the rolling speed. Both wheels run on the same
track, half a ring apart (the two ends of the main beam), so each feels the other's
track vibration where it reaches. Excitation comes only from the physics: roughness
through the contact filter, the joint dips, and the moving contact over discrete,
partly clipped supports and joints (sleeper passing is not added, it arises).

Start-up: the static equilibrium of the whole reduced system under the preload and the
steady creep forces (from the braking torque, the angle of attack and the ring's spin), then
``settle_s`` of simulated run-in is discarded, so no start transient is in the output.

:class:`RollingRun` yields :class:`Block` s of physical signals; :func:`simulate` runs
a whole duration into arrays.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from solver_bridge.contact import CreepLaw, HertzPatch, creep_forces, creep_law, hertz_patch, ring_spin_creepage
from solver_bridge.damped_kernel import knot_compliance_d, pair_tables, real_tables
from solver_bridge.damped_modes import RealForm, cached_real_form, damped_cache_path, kernel_columns
from solver_bridge.first_order_hold import foh as _foh
from solver_bridge.first_order_hold import modal_foh as _modal_foh
from solver_bridge.lumping import LumpedTrack, joint_coherence, lumped_track
from solver_bridge.rolling_parameters import ContactParameters, OperatingCondition, Roughness, Simulation, WheelAssembly
from solver_bridge.roughness import Profile, add_joint_dips, contact_filtered, load_profile_csv, synthetic_profile
from solver_bridge.schema import ParameterError
from solver_bridge.time_kernel import advance, compliance_table, init_knots, knot_compliance, residual_table
from solver_bridge.track_modal import ModalTrack, basis_path, head_node_order, modal_track
from solver_bridge.track_model import assembled
from solver_bridge.track_parameters import TrackParameters
from solver_bridge.wheel_assembly import WheelAssemblyModel, wheel_assembly_model

JOINT_RAMP_M = 0.05  # lumped modes: distance from a joint over which its partial coherence is phased in
KNOT_M = 5e-4  # mode-shape knots along the rail (linear in between; finer knots keep the kinks below the step error)
N_WHEELS = 2
# output samples per block of every rolling run (``vtrack run``'s solver, ``simulate``,
# in-process recordings, the gap's twin runs): the kernel's fused steps round a step at a
# block's end differently from one inside it (1e-9 of the force), so one block length
# keeps the three bit-identical
BLOCK_SAMPLES = 5120


@dataclass(frozen=True)
class RollingInputs:
    """Everything a rolling run depends on."""

    track: TrackParameters
    wheel: WheelAssembly
    condition: OperatingCondition
    contact: ContactParameters = field(default_factory=ContactParameters)
    roughness: Roughness = field(default_factory=Roughness)
    simulation: Simulation = field(default_factory=Simulation)


@dataclass
class Block:
    """One block of output samples (SI): time, per-wheel arrays (wheel, sample, xyz)."""

    t_s: NDArray[np.float64]
    contact_force_n: NDArray[np.float64]  # (2, n, 3) force on the wheel
    wheel_accel_m_s2: NDArray[np.float64]  # (2, n, 3) tread point next to the contact
    axlebox_accel_m_s2: NDArray[np.float64]  # (2, n, 3)
    wheel_centre_accel_m_s2: NDArray[np.float64]  # (2, n, 3) the wheel's centre of mass (hub and modal rim masses)
    position_m: NDArray[np.float64]  # (2, n) distance rolled from sleeper 1's arc, unwrapped
    rail_accel_m_s2: NDArray[np.float64]  # (n, 3) head of the rail above the sensor sleeper
    penetration_m: NDArray[np.float64]  # (2, n) Hertz approach; <= 0 is loss of contact


@dataclass(frozen=True)
class SteadyContact:
    """The contact at the static start: the Hertz patch at the preload, its creep law,
    the ring's spin creepage (1/m), the steady longitudinal creepage and the force on
    the wheel (Fx, Fy, Fz), N."""

    patch: HertzPatch
    law: CreepLaw
    spin_per_m: float
    nu_x: float
    force_n: NDArray[np.float64]


def steady_contact(inputs: RollingInputs) -> SteadyContact:
    """The steady rolling contact of the operating condition, without the track: the
    longitudinal force is set by the braking torque (``torque_transmission_ratio`` of it
    reaching the tread at the wheel radius: force balance of the wheel's spin), the
    longitudinal creepage is whatever gives that force, and the lateral force follows
    from the angle of attack, the ring's spin and that creepage through the creep law
    (whose slope ``creep_reduction_factor`` scales). This is the start of every run."""
    cond, con = inputs.condition, inputs.contact
    mat = inputs.track.material
    r = inputs.wheel.wheel_radius_m
    patch = hertz_patch(cond.preload_n, r, con.rail_crown_radius_m, mat.youngs_modulus_pa, mat.poisson_ratio)
    law = creep_law(patch, mat.shear_modulus_pa, cond.friction_coefficient, mat.poisson_ratio,
                    con.creep_reduction_factor)
    # the main beam carries the wheel round the ring: a steady spin creepage of 1/R
    # (solver_bridge.contact.ring_spin_creepage has the sign)
    spin = ring_spin_creepage(0.5 * inputs.track.layout.ring_diameter_m)
    psi, n = cond.angle_of_attack_rad, cond.preload_n
    fx_target = -con.torque_transmission_ratio * cond.braking_torque_nm / r
    lim = law.mu * n
    if abs(fx_target) >= 0.999 * lim:
        raise ParameterError(
            "condition.braking_torque_nm",
            f"the torque needs {abs(fx_target):.0f} N of creep force, more than friction gives ({lim:.0f} N)",
        )
    nux = 0.0
    if fx_target != 0.0:
        g = lambda nu: creep_forces(law, n, nu, psi, spin)[0] - fx_target  # noqa: E731
        hi = 1e-4
        while g(-hi if fx_target > 0 else hi) * g(0.0) > 0 and hi < 1.0:
            hi *= 2
        nux = float(brentq(g, 0.0, -hi if fx_target > 0 else hi, xtol=1e-14))
    fy = float(creep_forces(law, n, nux, psi, spin)[1])
    return SteadyContact(patch, law, spin, nux, np.array([fx_target, fy, n]))


class RollingRun:
    """A prepared rolling run; iterate :meth:`blocks` to advance it."""

    def __init__(self, inputs: RollingInputs, use_cache: bool = True, energy: bool = False,
                 duration_s: float = 0.0, track: ModalTrack | None = None,
                 aoa_variation: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
                 rail_profile_change: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None) -> None:
        """``track``: a reduced track to use instead of the configuration's own (a
        re-analysed one, :mod:`solver_bridge.reanalysis`); ``aoa_variation``: extra
        angle of attack (rad) as a function of the arc on the ring (m), for a ring that
        is not a circle - the static start uses the nominal angle; ``rail_profile_change``:
        height (m, positive up) added to the rail's profile as a function of the arc (m),
        for local geometry (a weld, a dip) or an equivalent irregularity."""
        cond, sim = inputs.condition, inputs.simulation
        if cond.speed_m_per_s <= 0.05:
            raise ParameterError("condition.speed_m_per_s", "a rolling simulation needs a speed above 0.05 m/s")
        if cond.preload_n <= 0.0:
            raise ParameterError("condition.preload_n", "a rolling simulation needs a preload above 0 N")
        if sim.coupled_damping and sim.lump_above_hz > 0.0:
            raise ParameterError("simulation.coupled_damping",
                                 "the damped modes are stepped exactly: set lump_above_hz = 0 to use them")
        self.inputs = inputs
        # a measured profile is checked before anything expensive is built
        self._rail_csv = None
        if inputs.roughness.profile_csv:
            self._rail_csv = load_profile_csv(
                inputs.roughness.profile_csv, cond.speed_m_per_s * (duration_s + sim.settle_s),
                inputs.track.layout.circumference_m)
        model = assembled(inputs.track)
        self.model = model
        self.track: ModalTrack = track if track is not None else modal_track(
            model, sim.modal_fmax_hz, sim.rail_share_min, use_cache=use_cache, keep_below_hz=sim.keep_all_below_hz)
        self.aoa_variation = aoa_variation
        self.rail_profile_change = rail_profile_change
        tr = self.track
        self.fs = sim.output_rate_hz
        self.sub = sim.steps_per_sample
        self.dt = 1.0 / (self.fs * self.sub)
        self.v = cond.speed_m_per_s
        # knots divide the ring evenly (knot i and i + n_knots are one place), so the
        # per-knot compliance can be tabulated once for the ring
        self.n_knots = max(int(round(tr.circumference_m / KNOT_M)), 1)
        self.knot_m = tr.circumference_m / self.n_knots
        if self.v * self.dt >= self.knot_m:
            raise ParameterError(
                "simulation.steps_per_sample",
                f"a step of {self.dt * 1e6:.1f} us moves the wheel {self.v * self.dt * 1e3:.3f} mm, more than the "
                f"{self.knot_m * 1e3:.3g} mm shape knots: raise output_rate_hz or steps_per_sample")
        # rail sensor: head of the rail above the sensor sleeper
        j = inputs.track.layout.sensor_sleeper - 1
        node = int(model.mesh.rail_node_at_sleeper[j])
        self.sensor_arc = float(model.mesh.rail_arc_m[node])
        # exact modes below the split, lumped oscillators per wheel above it
        split = sim.lump_above_hz
        if 0.0 < split < float(tr.omega.max()) / (2 * np.pi):
            self.lumped: LumpedTrack | None = lumped_track(tr, split, self.sensor_arc, use_cache=use_cache)
            self.low = self.lumped.low
        else:
            self.lumped = None
            self.low = np.arange(tr.n_modes)
        c = np.ascontiguousarray
        self.rail_shapes = c(tr.rail_shapes[:, :, self.low]) if self.lumped is not None else tr.rail_shapes
        nm = self.low.size
        w = tr.omega[self.low]
        # the damped modes (solver_bridge.damped_kernel): the kernel's columns are then the
        # real form's shape columns instead of the modes
        self.real_form: RealForm | None = None
        self.pc = np.zeros((10, 0))
        self.rc = np.zeros((6, 0))
        self.cols = np.zeros((0, 0))
        self.dmat = np.zeros((0, 0))
        if sim.coupled_damping:
            bp = basis_path(inputs.track, sim.modal_fmax_hz, sim.rail_share_min, sim.keep_all_below_hz)
            own = use_cache and track is None
            self.real_form = cached_real_form(tr, damped_cache_path(bp) if own else None)
            rf = self.real_form
            self.cols = kernel_columns(rf)
            npr = rf.sigma.size
            Ap = np.zeros((npr, 2, 2))
            Ap[:, 0, 0] = Ap[:, 1, 1] = rf.sigma
            Ap[:, 0, 1] = rf.omega_d
            Ap[:, 1, 0] = -rf.omega_d
            T, G0, G1 = _foh(Ap, np.broadcast_to(np.diag([1.0, -1.0]), (npr, 2, 2)), self.dt)
            self.pc = pair_tables(T, G0, G1, rf.sigma, rf.omega_d)
            t, g0, g1 = _foh(rf.real_pole[:, None, None], rf.real_sign[:, None, None], self.dt)
            self.rc = real_tables(t[:, 0, 0], g0[:, 0, 0], g1[:, 0, 0], rf.real_pole, rf.real_sign)
            self.dmat = c(tr.damping_matrix if tr.damping_matrix is not None else np.diag(2.0 * tr.zeta * tr.omega))
            n_rail = tr.rail_shapes.shape[0]
            self.rail_shapes = c((tr.rail_shapes.reshape(-1, tr.n_modes) @ self.cols).reshape(n_rail, 6, -1))
            nm = self.cols.shape[1]
        self.p11, self.p12, self.p21, self.p22, self.b0q, self.b0v, self.b1q, self.b1v = _modal_foh(
            w, tr.zeta[self.low], self.dt)
        self.omega2 = c(w**2)
        self.two_zw = c(2.0 * tr.zeta[self.low] * w)
        lt = self.lumped
        npm = lt.n_pseudo if lt is not None else 0
        if lt is not None:
            (self.pp11, self.pp12, self.pp21, self.pp22, self.pb0q, self.pb0v, self.pb1q,
             self.pb1v) = _modal_foh(lt.omega, lt.zeta, self.dt)
            self.pomega2 = c(lt.omega**2)
            self.ptwo_zw = c(2.0 * lt.zeta * lt.omega)
            self.ltab, self.mtab, self.pitch = lt.shapes, lt.sensor, lt.pitch_m
        else:
            z = np.zeros(0)
            (self.pp11, self.pp12, self.pp21, self.pp22, self.pb0q, self.pb0v, self.pb1q, self.pb1v,
             self.pomega2, self.ptwo_zw) = (z,) * 10
            self.ltab = self.mtab = np.zeros((1, 3, 0))
            self.pitch = 1.0
        # three banks of lumped states per wheel (index 3 k + bank): shared (0), and each
        # side of a joint its own (1, 2) - the two sides' high modes are only partly
        # coherent (solver_bridge.lumping.joint_coherence); off the joints only the shared
        # bank is loaded
        nbk = 3 * N_WHEELS
        self.pq = np.zeros((nbk, npm))
        self.pqd = np.zeros((nbk, npm))
        self.pfm = np.zeros((nbk, npm))
        self.pknots = np.zeros((nbk, 3, 3, npm))
        self.psens = np.zeros((nbk, 3, 3, npm))
        self.pact = np.zeros((nbk, 3), dtype=np.int64)
        self.pfrozen = np.zeros(nbk, dtype=np.int64)
        self.joint_arcs = np.ascontiguousarray(model.mesh.joint_arc_m, dtype=np.float64)
        self.coherence = (joint_coherence(tr, split, self.joint_arcs) if lt is not None else np.zeros(0))
        # wheel assembly
        wa: WheelAssemblyModel = wheel_assembly_model(inputs.wheel)
        self.wa = wa
        nd = wa.n
        Minv = np.linalg.inv(wa.M)
        Aw = np.zeros((2 * nd, 2 * nd))
        Aw[:nd, nd:] = np.eye(nd)
        Aw[nd:, :nd] = -Minv @ wa.K
        Aw[nd:, nd:] = -Minv @ wa.C
        Bw = np.zeros((2 * nd, 4))
        Bw[nd:, :3] = Minv @ wa.W
        Bw[nd:, 3] = 1.0  # placeholder column for the constant loads, scaled below
        self.Minv = Minv
        # contact: Hertz patch, creep law, the ring's spin and the steady creep state
        sc = steady_contact(inputs)
        self.patch = sc.patch
        self.law = sc.law
        self.psi = cond.angle_of_attack_rad
        self.spin = sc.spin_per_m
        self.F0 = sc.force_n
        self.nux0 = nux0 = sc.nu_x
        # wheel positions: wheel 1 at start_arc, wheel 2 half a ring on
        C = tr.circumference_m
        self.s0 = np.array([sim.start_arc_m, sim.start_arc_m + 0.5 * C])
        # static equilibrium ---------------------------------------------------------
        shapes0 = [self.kernel_shape(tr.head_shape(s)) for s in self.s0]
        self._static_track(shapes0)
        ur0 = [sh @ self.q for sh in shapes0]
        self._build_roughness(inputs)
        r_start = [float(self.rough_profile_at(k, np.array([0.0]))[0]) for k in range(N_WHEELS)]
        delta0 = (cond.preload_n / self.patch.c_hertz) ** (2.0 / 3.0)
        self.X = np.zeros((N_WHEELS, 2 * nd))
        self.dvec = np.zeros(nd)
        for k in range(N_WHEELS):
            z0, d = self._static_wheel(wa, ur0[k][2] + r_start[k] - delta0)
            self.X[k, :nd] = z0
            self.X[k, nd + 6] = -nux0 * self.v
            self.dvec = d
        Bw[nd:, 3] = Minv @ self.dvec
        Phi_w, B0w, B1w = _foh(Aw, Bw, self.dt)
        self.Ad = c(Phi_w)
        self.Bw0 = c(B0w[:, :3])
        self.Bw1 = c(B1w[:, :3])
        self.Bd = c(B0w[:, 3] + B1w[:, 3])
        self.F = np.tile(self.F0, (N_WHEELS, 1))
        # knots
        self.s_arc = self.s0.copy()
        self.knot_idx = np.floor(self.s0 / self.knot_m).astype(np.int64)
        # each wheel's ring of three knot shapes (behind, ahead, and the one being left)
        self.knots = np.zeros((N_WHEELS, 3, 3, nm))
        self.slot = np.zeros(N_WHEELS, dtype=np.int64)
        self.gq_a = np.zeros((N_WHEELS, 3, 3))
        self.gq_b = np.zeros((N_WHEELS, 3, 3))
        self.gv_a = np.zeros((N_WHEELS, 3, 3))
        self.gv_b = np.zeros((N_WHEELS, 3, 3))
        # the contact patch's view of the rail: point shapes at knots within +-a averaged
        # with the Hertz weight sqrt(1 - (x/a)^2) (the filter the roughness goes through)
        a_patch = self.patch.a_m if inputs.roughness.contact_filter else 0.0
        self.nside = int(np.floor(a_patch / self.knot_m))
        x = np.arange(-self.nside, self.nside + 1) * self.knot_m
        wts = np.sqrt(np.clip(1.0 - (x / a_patch) ** 2, 0.0, None)) if a_patch > 0 else np.ones(1)
        self.wts = c(wts / wts.sum())
        nr = 2 * self.nside + 1
        self.praw = np.zeros((N_WHEELS, nr, 3, npm))
        self.pbank = np.zeros((N_WHEELS, nr), dtype=np.int64)
        self.pws = np.zeros((N_WHEELS, nr, npm))
        self.pwp = np.zeros((N_WHEELS, nr, npm))
        self.pnear = np.zeros((N_WHEELS, nr), dtype=np.int64)
        self.gq_tab = np.zeros((self.n_knots, 3, 3))
        self.gv_tab = np.zeros((self.n_knots, 3, 3))
        compliance_table(self.n_knots, self.knot_m, C, tr.elem_start_m, tr.elem_length_m, tr.elem_nodes,
                         self.rail_shapes, tr.head_height_m, self.wts, self.nside, self.b1q, self.b1v, self.pc, self.rc,
                         self.gq_tab, self.gv_tab)
        # with the damped modes, the modes above the basis's top as a static compliance at
        # the contact (the basis's residual flexibility through the patch): without it the
        # vertical point receptance is 6 dB low at 6.3 kHz (bench/modal_track.py)
        self.rq_tab = np.zeros((0, 3, 3))
        if self.real_form is not None and tr.residual is not None:
            order = head_node_order(tr.rail_arc_m, tr.residual.shape[0])
            node_pos = np.full(int(tr.elem_nodes.max()) + 1, -1, dtype=np.int64)
            node_pos[order] = np.arange(order.size)
            self.rq_tab = np.zeros((self.n_knots, 3, 3))
            residual_table(self.n_knots, self.knot_m, C, tr.elem_start_m, tr.elem_length_m, tr.elem_nodes,
                           tr.head_height_m, self.wts, self.nside, tr.residual, node_pos, self.rq_tab)
        for k in range(N_WHEELS):
            init_knots(k, int(self.knot_idx[k]), self.knot_m, C, tr.elem_start_m, tr.elem_length_m, tr.elem_nodes,
                       self.rail_shapes, tr.head_height_m, self.praw, self.pbank, self.pws, self.pwp, self.pnear,
                       self.ltab, self.pitch, self.wts, self.nside, self.knots, self.pknots, self.pact, self.psens,
                       self.mtab, self.joint_arcs, self.coherence, JOINT_RAMP_M)
            for sl, gq, gv in ((0, self.gq_a, self.gv_a), (1, self.gq_b, self.gv_b)):
                if self.real_form is not None:
                    knot_compliance_d(self.knots[k, sl], self.pc, self.rc, gq[k], gv[k])
                else:
                    knot_compliance(self.knots[k, sl], self.b1q, self.b1v, gq[k], gv[k], False)
                for ib in range(3 * k, 3 * k + 3):
                    if self.pact[ib, sl]:
                        knot_compliance(self.pknots[ib, sl], self.pb1q, self.pb1v, gq[k], gv[k], True)
        # the static start sits at knot-interpolated shapes; re-solve the track statics
        # with exactly the kernel's interpolation so the start is an equilibrium of it
        phis = [self._interp_shape(k) for k in range(N_WHEELS)]
        self._static_track(phis)
        u_lumped = np.zeros(N_WHEELS)
        for k in range(N_WHEELS if npm else 0):
            al = (self.s_arc[k] - self.knot_idx[k] * self.knot_m) / self.knot_m
            for ib in range(3 * k, 3 * k + 3):
                L = self.pknots[ib, 0] + al * (self.pknots[ib, 1] - self.pknots[ib, 0])
                self.pfm[ib] = -(L.T @ self.F0)
                self.pq[ib] = self.pfm[ib] / self.pomega2
                u_lumped[k] += L[2] @ self.pq[ib]
        for k in range(N_WHEELS):
            u_res = -(self.residual_flexibility(k) @ self.F0)[2]  # the residual flexibility's static share
            z0, d = self._static_wheel(wa, phis[k][2] @ self.q + u_lumped[k] + u_res + r_start[k] - delta0)
            self.X[k, :nd] = z0
            self.dvec = d
        Bw[nd:, 3] = Minv @ self.dvec
        Phi_w, B0w, B1w = _foh(Aw, Bw, self.dt)
        self.Bd = c(B0w[:, 3] + B1w[:, 3])
        self.sensor_shape = c(self.kernel_shape(tr.head_shape(self.sensor_arc)))
        self.Wc = c(wa.W)
        self.Wpt = c(wa.wheel_point_map())
        # the sample's outputs straight from the wheel state and the contact force, rows:
        # axle box (x, y, z), wheel centre (x, y, z), wheel sensor point (x, y, z); the
        # accelerations are z'' = M^-1 (d + W F - C z' - K z)
        S = np.zeros((9, nd))
        S[0:3, 0:3] = np.eye(3)
        S[3:6] = wa.centre_of_mass_map().T
        S[6:9] = self.Wpt.T
        SM = S @ Minv
        self.out_state = c(np.hstack([-SM @ wa.K, -SM @ wa.C]))
        self.out_force = c(SM @ wa.W)
        self.out_const = c(SM @ self.dvec)
        # energy account and diagnostics (time_kernel.advance); [12 + k]: wheel k's contact
        # solves that stopped unconverged
        self.energy = np.zeros(12 + N_WHEELS)
        self.energy[11] = 1.0 if energy else 0.0
        self.step = 0
        self.t = 0.0
        # the contact solve's memory (time_kernel.advance): no Jacobian yet, the force's
        # history the starting force
        self.Jinv = np.zeros((N_WHEELS, 3, 3))
        self.Fprev = self.F.copy()
        self.Fprev2 = self.F.copy()
        self.contact_loss_samples = np.zeros(N_WHEELS, dtype=np.int64)
        settle = int(round(sim.settle_s * self.fs))
        if settle:
            for _ in self._raw_blocks(settle, 4096):
                pass
        self.t_output0 = self.t

    # --- helpers ----------------------------------------------------------------------
    def kernel_shape(self, shape: NDArray[np.float64]) -> NDArray[np.float64]:
        """A (3, n_modes) rail point shape of the basis as the kernel's columns: the
        exact modes', or the damped blocks' columns."""
        if self.real_form is not None:
            return np.ascontiguousarray(shape @ self.cols)
        return np.ascontiguousarray(shape[:, self.low])

    def _static_track(self, shapes: list[NDArray[np.float64]]) -> None:
        """The track at rest under the steady forces F0 at the wheels' shapes (kernel
        columns): q = f / omega^2 per mode, or per damped pair or pole x = -A^-1 B f with
        its v = A x = -B f (whose modal sum is zero)."""
        f = -sum(sh.T @ self.F0 for sh in shapes)
        self.fm = np.ascontiguousarray(f)
        if self.real_form is None:
            self.q = f / self.omega2
            self.qd = np.zeros_like(f)
            return
        rf = self.real_form
        npr = rf.sigma.size
        Bf = np.concatenate([f[:npr], -f[npr:2 * npr], rf.real_sign * f[2 * npr:]])
        # pair: A^-1 = [[sigma, -omega], [omega, sigma]] / (sigma^2 + omega^2)
        sg, om = rf.sigma, rf.omega_d
        mag = sg**2 + om**2
        p, r = Bf[:npr], Bf[npr:2 * npr]
        x = np.concatenate([-(sg * p - om * r) / mag, -(om * p + sg * r) / mag, -Bf[2 * npr:] / rf.real_pole])
        self.q = np.ascontiguousarray(x)
        self.qd = np.ascontiguousarray(-Bf)

    def _creep(self, nux: float, nuy: float, n: float) -> NDArray[np.float64]:
        """Steady creep forces (Fx, Fy) at the preload's patch, the ring's spin included."""
        return creep_forces(self.law, n, nux, nuy, self.spin)

    @property
    def contact_unconverged_solves(self) -> NDArray[np.int64]:
        """Per wheel: contact solves (one per wheel and step, the run-in included) that
        stopped at the iteration cap without meeting the tolerance."""
        return self.energy[12:12 + N_WHEELS].astype(np.int64)

    def residual_flexibility(self, k: int) -> NDArray[np.float64]:
        """The static compliance (3 x 3, m/N) of the modes above the basis's top at wheel
        k's contact, as the kernel interpolates it (zero without the damped modes)."""
        if not self.rq_tab.shape[0]:
            return np.zeros((3, 3))
        n = self.rq_tab.shape[0]
        i = int(self.knot_idx[k])
        al = (self.s_arc[k] - i * self.knot_m) / self.knot_m
        return self.rq_tab[i % n] + al * (self.rq_tab[(i + 1) % n] - self.rq_tab[i % n])

    def _interp_shape(self, k: int) -> NDArray[np.float64]:
        al = (self.s_arc[k] - self.knot_idx[k] * self.knot_m) / self.knot_m
        return self.shape_a(k) + al * (self.shape_b(k) - self.shape_a(k))

    def shape_a(self, k: int) -> NDArray[np.float64]:
        """Wheel k's knot shape behind it (3, n_modes), a view into the ring."""
        return self.knots[k, self.slot[k]]

    def shape_b(self, k: int) -> NDArray[np.float64]:
        """Wheel k's knot shape ahead of it."""
        return self.knots[k, (self.slot[k] + 1) % 3]

    def _static_wheel(self, wa: WheelAssemblyModel, z_contact: float) -> tuple[NDArray, NDArray]:
        """Static wheel state with the contact at height ``z_contact`` under F0, and the
        constant loads (preload on the axle box, brake on the tread coordinate) that
        make it an equilibrium."""
        nd = wa.n
        free = [i for i in range(nd) if i != 6]
        # unknowns: z (without s) and the preload actuator force on the axle box z
        Kf = wa.K[np.ix_(free, free)]
        A = np.zeros((len(free) + 1, len(free) + 1))
        A[: len(free), : len(free)] = Kf
        ez = np.zeros(len(free))
        ez[free.index(2)] = 1.0
        A[: len(free), -1] = -ez
        A[-1, : len(free)] = wa.W[free, 2]
        rhs = np.concatenate([wa.W[free] @ self.F0, [z_contact]])
        sol = np.linalg.solve(A, rhs)
        z = np.zeros(nd)
        z[free] = sol[:-1]
        d = wa.K @ z - wa.W @ self.F0
        d[[i for i in range(nd) if i not in (2, 6)]] = 0.0
        return z, d

    def _build_roughness(self, inputs: RollingInputs) -> None:
        rough = inputs.roughness
        C = self.track.circumference_m
        r = inputs.wheel.wheel_radius_m
        if self._rail_csv is not None:
            rail = self._rail_csv
        else:
            rail = synthetic_profile(C, rough, rough.seed, -3.0)
        # joint dips at the joints' arcs
        rail = add_joint_dips(rail, np.asarray(self.model.mesh.joint_arc_m), rough.joint_dip_m, rough.joint_dip_length_m)
        if self.rail_profile_change is not None:
            x = np.arange(rail.height_m.size) * rail.dx_m
            rail = Profile(rail.height_m + self.rail_profile_change(np.mod(x, C)), rail.dx_m)
        a = self.patch.a_m if rough.contact_filter else 0.0
        self.rail_profile = contact_filtered(rail, a)
        self.wheel_profiles = [
            contact_filtered(synthetic_profile(2 * math.pi * r, rough, rough.seed + 1 + k, -3.0), a) for k in range(N_WHEELS)
        ]

    def rough_profile_at(self, k: int, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Combined roughness (m) under wheel k at times t (s) since the start."""
        s = self.s0[k] + self.v * t
        return self.rail_profile.at(s) + self.wheel_profiles[k].at(self.v * t)

    # --- running ----------------------------------------------------------------------
    def _raw_blocks(self, n_samples: int, block: int) -> Iterator[Block]:
        tr = self.track
        done = 0
        while done < n_samples:
            n = min(block, n_samples - done)
            nsteps = n * self.sub
            # times from the step count, not a running sum: a run cut into blocks of any
            # size sees the same roughness at the same step, bit for bit
            tsteps = self.dt * (self.step + np.arange(1, nsteps + 2))
            rough = np.stack([self.rough_profile_at(k, tsteps) for k in range(N_WHEELS)])
            r_prev = np.stack([self.rough_profile_at(k, np.array([self.t]))[0:1] for k in range(N_WHEELS)])
            r_dt = np.diff(np.concatenate([r_prev, rough[:, :nsteps]], axis=1), axis=1) / self.dt
            psi = np.full((N_WHEELS, nsteps), self.psi)
            if self.aoa_variation is not None:
                for k in range(N_WHEELS):
                    psi[k] += self.aoa_variation(np.mod(self.s0[k] + self.v * tsteps[:nsteps], tr.circumference_m))
            out_f = np.empty((N_WHEELS, n, 3))
            out_w = np.empty((N_WHEELS, n, 3))
            out_ab = np.empty((N_WHEELS, n, 3))
            out_wc = np.empty((N_WHEELS, n, 3))
            out_arc = np.empty((N_WHEELS, n))
            out_rail = np.empty((n, 3))
            out_delta = np.empty((N_WHEELS, n))
            advance(
                n, self.sub, self.dt, self.v, tr.circumference_m, self.knot_m,
                self.p11, self.p12, self.p21, self.p22, self.b0q, self.b0v, self.b1q, self.b1v, self.omega2, self.two_zw,
                self.q, self.qd, self.fm, self.pc, self.rc, self.cols, self.dmat,
                tr.elem_start_m, tr.elem_length_m, tr.elem_nodes, self.rail_shapes, tr.head_height_m, self.sensor_shape,
                self.s_arc, self.knot_idx, self.knots, self.slot, self.gq_a, self.gq_b, self.gv_a, self.gv_b,
                self.Ad, self.Bw0, self.Bw1, self.Bd, self.X, self.F, self.Wc,
                self.out_state, self.out_force, self.out_const, self.wa.C, self.dvec,
                self.patch.c_hertz, self.law.f11, self.law.f22, self.law.f23, self.spin, self.law.mu, psi,
                self.patch.delta_m,
                np.ascontiguousarray(rough[:, :nsteps]), np.ascontiguousarray(r_dt),
                self.pp11, self.pp12, self.pp21, self.pp22, self.pb0q, self.pb0v, self.pb1q, self.pb1v, self.pomega2,
                self.ptwo_zw, self.pq, self.pqd, self.pfm, self.pknots, self.psens, self.ltab, self.mtab, self.pitch,
                self.gq_tab, self.gv_tab, self.praw, self.wts, self.nside, self.rq_tab,
                self.pbank, self.pact, self.pfrozen, self.joint_arcs, self.pws, self.pwp, self.pnear, self.coherence,
                JOINT_RAMP_M, self.Jinv, self.Fprev, self.Fprev2,
                out_f, out_w, out_ab, out_wc, out_arc, out_rail, out_delta, self.energy,
            )
            t = (self.step // self.sub + np.arange(1, n + 1)) / self.fs
            self.step += nsteps
            self.t = self.step * self.dt
            done += n
            self.contact_loss_samples += np.sum(out_delta <= 0.0, axis=1)
            yield Block(t, out_f, out_w, out_ab, out_wc, out_arc, out_rail, out_delta)

    def blocks(self, duration_s: float, block_samples: int = BLOCK_SAMPLES) -> Iterator[Block]:
        """Advance ``duration_s`` of output, in blocks of ``block_samples``."""
        if self._rail_csv is not None and self._rail_csv.length_m < self.track.circumference_m - 1e-9:
            need = self.v * (self.t + duration_s)
            if need > self._rail_csv.length_m:
                raise ParameterError("roughness.profile_csv", f"profile covers {self._rail_csv.length_m:.3f} m, the run needs {need:.3f} m")
        n = int(round(duration_s * self.fs))
        for b in self._raw_blocks(n, block_samples):
            b.t_s = b.t_s - self.t_output0
            yield b

    # --- linear analysis at the contact --------------------------------------------
    def contact_transfer(self, f_hz: NDArray[np.float64], wheel: int = 0) -> NDArray[np.complex128]:
        """Vertical contact force per unit roughness, F/r (N/m), of the linearised
        system at the wheel's start position: 1 / (1/k_H + alpha_track + alpha_wheel)."""
        from solver_bridge.p2 import transfer_from_track
        from solver_bridge.track_modal import modal_receptance

        f = np.asarray(f_hz, float)
        sh = self.track.head_shape(self.s0[wheel])[2]
        if self.real_form is not None:
            a_t = self.real_form.receptance(sh, sh, f)
        else:
            a_t = modal_receptance(self.track, sh, sh, f)
        i = self.inputs
        return transfer_from_track(f, a_t, i.track.material, i.wheel, i.condition, i.contact)

    def p2_resonance_hz(self, fmin_hz: float = 30.0, fmax_hz: float = 600.0) -> float:
        """P2: the unsprung mass (wheel, axle box and guiding block together)
        bouncing on the contact spring in series with the track - the peak of F/r."""
        f = np.linspace(fmin_hz, fmax_hz, 1200)
        return float(f[np.argmax(np.abs(self.contact_transfer(f)))])

    # --- energy -----------------------------------------------------------------------
    def stored_energy(self) -> float:
        """Kinetic plus potential energy of track, wheels and Hertz springs (J), in the
        frame of the main beam (the steady spin of the wheels excluded)."""
        if self.real_form is not None:  # the kept modes' own coordinates from the blocks'
            q, qd = self.cols @ self.q, self.cols @ self.qd
            e = 0.5 * float(np.sum(qd**2 + self.track.omega**2 * q**2))
        else:
            e = 0.5 * float(np.sum(self.qd**2 + self.omega2 * self.q**2))
        e += 0.5 * float(np.sum(self.pqd**2 + self.pomega2 * self.pq**2))  # lumped oscillators
        nd = self.wa.n
        for k in range(N_WHEELS):
            z, zd = self.X[k, :nd], self.X[k, nd:].copy()
            zd[6] -= -self.nux0 * self.v  # spin relative to the steady creep rotation
            e += 0.5 * float(zd @ self.wa.M @ zd + z @ self.wa.K @ z)
        for k in range(N_WHEELS):
            e += 0.5 * float(self.F[k] @ self.residual_flexibility(k) @ self.F[k])
        for k in range(N_WHEELS):
            n = self.F[k, 2]
            if n > 0:
                delta = (n / self.patch.c_hertz) ** (2 / 3)
                e += 0.4 * self.patch.c_hertz * delta**2.5
        return e


@dataclass
class SimulationResult:
    """Arrays of a whole run (see :func:`simulate`) and its summary."""

    arrays: dict[str, NDArray[np.float64]]
    summary: dict[str, object]


def nearest_sleeper(arc_m: NDArray[np.float64], sleeper_arc_m: NDArray[np.float64], circumference_m: float) -> NDArray[np.int64]:
    """1-based index of the sleeper nearest to each arc position (sleeper arcs sorted,
    the first at 0; the ring wraps)."""
    n = sleeper_arc_m.size
    hi = np.searchsorted(sleeper_arc_m, arc_m, side="right") % n  # next sleeper, wrapping
    lo = (hi - 1) % n
    d_lo = (arc_m - sleeper_arc_m[lo]) % circumference_m
    d_hi = (sleeper_arc_m[hi] - arc_m) % circumference_m
    return (np.where(d_hi < d_lo, hi, lo) + 1).astype(np.int64)


def simulate(inputs: RollingInputs, duration_s: float, progress=None, use_cache: bool = True,
             run_factory: Callable[[], RollingRun] | None = None) -> SimulationResult:
    """Run ``duration_s`` and collect the npz arrays of the CLI contract (``run_factory``:
    builds the run instead, e.g. with effects switched on)."""
    t_setup = time.perf_counter()
    run = run_factory() if run_factory else RollingRun(inputs, use_cache=use_cache, duration_s=duration_s)
    t0 = time.perf_counter()
    setup_s = t0 - t_setup
    blocks = []
    n_total = int(round(duration_s * run.fs))
    for b in run.blocks(duration_s):
        blocks.append(b)
        if progress:
            progress(sum(x.t_s.size for x in blocks), n_total)
    wall = time.perf_counter() - t0
    cat = lambda name, axis: np.concatenate([getattr(b, name) for b in blocks], axis=axis)  # noqa: E731
    t = cat("t_s", 0)
    f = cat("contact_force_n", 1)
    wacc = cat("wheel_accel_m_s2", 1)
    ab = cat("axlebox_accel_m_s2", 1)
    wc = cat("wheel_centre_accel_m_s2", 1)
    pos = cat("position_m", 1)
    rail = cat("rail_accel_m_s2", 0)
    delta = cat("penetration_m", 1)
    C = run.track.circumference_m
    spans = np.asarray(inputs.track.layout.spans_m(), float)
    sleeper_arc = np.concatenate([[0.0], np.cumsum(spans)[:-1]])
    arrays: dict[str, NDArray[np.float64]] = {"t": t, "fs": np.array(run.fs)}
    wheels = []
    unconverged = run.contact_unconverged_solves
    for k in range(N_WHEELS):
        arc = np.mod(pos[k], C)
        arrays[f"w{k + 1}_contact_force"] = f[k]
        arrays[f"w{k + 1}_wheel_accel"] = wacc[k]
        arrays[f"w{k + 1}_axlebox_accel"] = ab[k]
        arrays[f"w{k + 1}_wheel_centre_accel"] = wc[k]
        arrays[f"w{k + 1}_position"] = arc
        arrays[f"w{k + 1}_sleeper"] = nearest_sleeper(arc, sleeper_arc, C)
        arrays[f"w{k + 1}_lap"] = np.floor(pos[k] / C).astype(np.int64)
        lost = delta[k] <= 0.0
        wheels.append({
            "wheel": k + 1,
            "mean_force_n": {"x": float(f[k, :, 0].mean()), "y": float(f[k, :, 1].mean()), "z": float(f[k, :, 2].mean())},
            "contact_loss_samples": int(lost.sum()),
            "contact_loss_events": int(np.sum(lost[1:] & ~lost[:-1]) + (1 if lost.size and lost[0] else 0)),
            "contact_unconverged_solves": int(unconverged[k]),
        })
    arrays["rail_accel_s075" if inputs.track.layout.sensor_sleeper == 75 else f"rail_accel_s{inputs.track.layout.sensor_sleeper:03d}"] = rail
    summary = {
        "duration_s": float(t.size / run.fs),
        "fs_hz": run.fs,
        "dt_s": run.dt,
        "setup_s": setup_s,
        "wall_s": wall,
        "real_time_factor": float(t.size / run.fs / wall) if wall > 0 else None,
        "track_modes": int(run.low.size),  # integrated exactly
        "track_damping": "coupled" if run.real_form is not None else "diagonal",
        "track_columns": int(run.q.size),  # the kernel's state columns (two per damped pair)
        "lumped_oscillators_per_wheel": int(run.pq.shape[1]),
        "track_modes_below_fmax": run.track.n_modes_total,
        "hertz": {"a_mm": run.patch.a_m * 1e3, "b_mm": run.patch.b_m * 1e3, "p0_gpa": run.patch.p0_pa / 1e9},
        "wheels": wheels,
        # contact solves (both wheels, run-in included) that stopped at the iteration cap
        # without meeting the tolerance: non-zero means the forces there are not solved
        "contact_unconverged_solves": int(unconverged.sum()),
    }
    return SimulationResult(arrays, summary)
