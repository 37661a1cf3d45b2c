"""One calibration of the rig against everything measured at once: the hammer peaks in
all three directions at the instrumented sleeper and the rolling P2 band.

Fitting one direction at a time lets each fit move parameters the others depend on (the
sleeper's size sets vertical, lateral and longitudinal peaks alike), so the result
depends on the order. Here one least-squares problem holds every residual: the log
frequency error of each measured peak (anti-resonances matched to minima of the
accelerance), the cost of a mode-kind mismatch, and the log distance of the linear P2
estimate (:mod:`solver_bridge.p2`) from the middle of the measured band.

Each fitted parameter comes back with a 1-sigma uncertainty from the Jacobian at the
solution (``s^2 (J^T J)^-1`` in the normalised log coordinates, ``s^2`` the residual
variance per degree of freedom) and a flag when it sits at a bound. Bounds are the rig's
physics (what a sleeper or a pad of this rig can be), not the search's convenience: a
parameter pinned at one says that the model lacks something there, and the report says
what the parameter was meant to set.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from solver_bridge.calibration import (
    ANTI_PREFIX,
    KIND_MISMATCH_COST,
    LATERAL_FIT,
    LONGITUDINAL_FIT,
    TUBE_WALL,
    VERTICAL_FIT,
    FitParameter,
    Target,
    TargetError,
    Targets,
    apply_fit,
    load_targets,
    match_peaks,
)
from solver_bridge.frf import (
    Peak,
    collocated_receptances,
    describe_peak,
    find_accelerance_peaks,
    frequency_grid,
    hammer_vectors,
)
from solver_bridge.p2 import peak_hz, transfer_from_track
from solver_bridge.rolling_parameters import ContactParameters, OperatingCondition, WheelAssembly
from solver_bridge.schema import ParameterError, validate
from solver_bridge.track_model import assemble
from solver_bridge.track_parameters import TrackParameters

DIRECTIONS = ("z", "y", "x")


@dataclass(frozen=True)
class RigModel:
    """What the joint calibration varies: the track and the wheel assembly, at the
    operating condition and contact of the P2 measurement."""

    track: TrackParameters
    wheel: WheelAssembly
    condition: OperatingCondition = field(default_factory=OperatingCondition)
    contact: ContactParameters = field(default_factory=ContactParameters)


def _track(fit: tuple[FitParameter, ...]) -> tuple[FitParameter, ...]:
    return tuple(dataclasses.replace(p, path="track." + p.path,
                                     relative_to=("track." + p.relative_to) if p.relative_to else None) for p in fit)


JOINT_FIT: tuple[FitParameter, ...] = (
    _track(VERTICAL_FIT) + _track(LATERAL_FIT) + _track(LONGITUDINAL_FIT)
    + (FitParameter("wheel.guiding_block_mass_kg", 2.0, 60.0, "kg",
                    "unsprung mass below the primary suspension (P2); a steel block on two guiding shafts"),)
)


def joint_fit_for(track: TrackParameters) -> tuple[FitParameter, ...]:
    """The joint set on this track: a tube sleeper's wall joins it (``calibration.fit_set``)."""
    if track.sleeper.wall_thickness_m > 0.0:
        return JOINT_FIT + _track((TUBE_WALL,))
    return JOINT_FIT


@dataclass(frozen=True)
class RigTargets:
    """Measured peaks per direction and the P2 band (Hz)."""

    hammer: dict[str, Targets]
    p2_band_hz: tuple[float, float] | None
    source: str


def load_rig_targets(path: str | Path, directions: tuple[str, ...] = DIRECTIONS, p2: bool = True) -> RigTargets:
    """Read every direction's peaks and the P2 band from one JSON file (the project's
    reference format). A direction or the band it is asked for and does not hold is a
    :class:`TargetError` naming the file and what is missing."""
    p = Path(path)
    if p.suffix.lower() != ".json":
        raise TargetError(f"{p}: a joint calibration needs a JSON target file (peaks per direction and the P2 band)")
    hammer = {}
    keys = {"z": "hammer_vertical_measured_peaks", "y": "hammer_lateral_measured_peaks",
            "x": "hammer_longitudinal_measured_peaks"}
    doc = None
    for d in directions:
        try:
            hammer[d] = load_targets(p, d)
        except TargetError as exc:
            if "no 'peaks' list" in str(exc):
                raise TargetError(f"{p}: no {keys[d]} table: the {d} direction cannot be fitted") from None
            raise
    band = None
    if p2:
        doc = json.loads(p.read_text())
        raw = doc.get("rolling_p2_measured_hz") if isinstance(doc, dict) else None
        if (not isinstance(raw, list) or len(raw) != 2 or not all(isinstance(v, (int, float)) for v in raw)
                or not 0 < raw[0] < raw[1]):
            raise TargetError(f"{p}: no rolling_p2_measured_hz band [low, high] in Hz: P2 cannot be fitted")
        band = (float(raw[0]), float(raw[1]))
    return RigTargets(hammer, band, str(p))


@dataclass
class Evaluation:
    """One model evaluation: residuals, matched peaks per direction, the P2 estimate."""

    residuals: NDArray[np.float64]
    matches: dict[str, list[tuple[Peak | None, bool]]]
    p2_hz: float | None


def evaluate_rig(rig: RigModel, targets: RigTargets, n_freq: int = 300, fmin_hz: float = 40.0,
                 fmax_hz: float = 10000.0) -> Evaluation:
    """Residuals of a rig model against the joint targets (one assembly, one
    factorisation per frequency for every direction and the P2 contact)."""
    model = assemble(rig.track)
    sl = rig.track.layout.sensor_sleeper
    dirs = list(targets.hammer)
    loads = [hammer_vectors(model, d, sl) for d in dirs]
    mid = int(model.mesh.rail_node_at_sleeper[sl - 1]) + rig.track.mesh.rail_elements_per_span // 2
    head = model.rail_point_offset("head")
    loads.append(hammer_vectors(model, "z", sl))
    loads.append(model.point_vector(mid, head, np.array([0.0, 0.0, 1.0])))
    # hammer peaks on a log grid up to 1.25 x the highest target; P2 on its own coarse
    # grid (its peak is refined by a parabola), one set of factorisations for both
    top = min(fmax_hz, 1.25 * max(t.f_hz for tg in targets.hammer.values() for t in tg.peaks))
    f_h = frequency_grid(0.6 * min(t.f_hz for tg in targets.hammer.values() for t in tg.peaks), top, n_freq)
    f_p = frequency_grid(fmin_hz, 0.9 * f_h[0], 40) if targets.p2_band_hz else np.zeros(0)
    f = np.concatenate([f_p, f_h])
    rec = collocated_receptances(model, np.array(loads), f)
    span = rig.track.layout.circumference_m / rig.track.layout.n_sleepers
    res: list[float] = []
    matches: dict[str, list[tuple[Peak | None, bool]]] = {}
    for i, d in enumerate(dirs):
        tg = targets.hammer[d]
        sel = f >= 0.6 * tg.peaks[0].f_hz
        fd = f[sel]
        acc = -((2 * np.pi * fd) ** 2) * rec[sel, i]
        raw = find_accelerance_peaks(fd, acc, 1.0)
        # only the two peaks nearest each described target are worth classifying (a
        # forced response each): the others are never its match
        fr = np.array([fp for fp, _ in raw])
        want: set[int] = set()
        for t in tg.peaks:
            if t.mode and not t.anti and fr.size:
                want.update(int(j) for j in np.argsort(np.abs(np.log(fr / t.f_hz)))[:2])
        peaks: list[Peak] = [describe_peak(model, loads[i], d, fp, mp) if j in want else Peak(fp, mp, "", {}, None)
                             for j, (fp, mp) in enumerate(raw)]
        if any(t.anti for t in tg.peaks):
            peaks += [Peak(fp, 1.0 / mp, ANTI_PREFIX, {}, None) for fp, mp in find_accelerance_peaks(fd, 1.0 / acc, 1.0)]
        peaks.sort(key=lambda p: p.f_hz)
        m = match_peaks(tg.peaks, peaks, span)
        matches[d] = m
        for t, (pk, ok) in zip(tg.peaks, m):
            res.append(math.log(pk.f_hz / t.f_hz) if pk else 0.5)
            res.append(0.0 if ok else KIND_MISMATCH_COST)
        if d == "z":
            # the measured full-track resonance is the accelerance's dominant peak below
            # 1 kHz: the twin's largest peak there must be the one standing for it (else a
            # strong resonance the rig does not show would be left in, and a bump fitted)
            t1 = next((t for t in tg.peaks if "full-track" in t.mode.lower()), None)
            low = [p for p in peaks if 200.0 <= p.f_hz <= 1000.0 and not p.mode.startswith(ANTI_PREFIX)]
            if t1 is not None and low:
                res.append(math.log(max(low, key=lambda p: p.mag).f_hz / t1.f_hz))
    p2 = None
    if targets.p2_band_hz is not None:
        lo, hi = targets.p2_band_hz
        low = np.arange(f.size) < f_p.size
        a_t = 0.5 * (rec[low, -2] + rec[low, -1])
        fl = f[low]
        p2 = peak_hz(fl, transfer_from_track(fl, a_t, rig.track.material, rig.wheel, rig.condition, rig.contact))
        res.append(math.log(p2 / math.sqrt(lo * hi)))
    return Evaluation(np.asarray(res), matches, p2)


@dataclass
class JointResult:
    rig: RigModel
    targets: RigTargets
    fit: tuple[FitParameter, ...]
    fitted: dict[str, float]
    initial: dict[str, float]
    uncertainty: dict[str, float]  # 1-sigma relative uncertainty (of ln value)
    at_bound: dict[str, str | None]
    evaluation: Evaluation
    evaluations: int
    sensor_scan: list[tuple[float, float]] = field(default_factory=list)  # (spans after joint, cost)

    def peak_rows(self) -> list[dict[str, Any]]:
        out = []
        for d, tg in self.targets.hammer.items():
            for t, (pk, ok) in zip(tg.peaks, self.evaluation.matches[d]):
                out.append({"direction": d, "name": t.name, "kind": t.kind, "target_hz": t.f_hz,
                            "model_hz": pk.f_hz if pk else None,
                            "error_pct": 100.0 * (pk.f_hz / t.f_hz - 1.0) if pk else None,
                            "target_mode": t.mode, "model_mode": pk.mode if pk else None, "kind_matches": ok})
        return out

    def as_dict(self) -> dict[str, Any]:
        rows = self.peak_rows()
        errs = [abs(r["error_pct"]) for r in rows if r["error_pct"] is not None]
        params = []
        for p in self.fit:
            note = None
            if self.at_bound[p.path]:
                note = (f"at its {self.at_bound[p.path]} bound: what it sets ({p.why}) needs physics the model "
                        "does not have, or the bound is wrong")
            params.append({"path": p.path, "value": self.fitted[p.path], "initial": self.initial[p.path],
                           "unit": p.unit, "relative_uncertainty_1sigma": self.uncertainty[p.path],
                           "bounds": [p.lo, p.hi], "relative_to": p.relative_to, "at_bound": self.at_bound[p.path],
                           "note": note, "sets": p.why})
        return {
            "target_file": self.targets.source,
            "parameters": params,
            "peaks": rows,
            "p2": {"model_hz": self.evaluation.p2_hz, "band_hz": self.targets.p2_band_hz},
            "mean_abs_error_pct": float(np.mean(errs)) if errs else None,
            "max_abs_error_pct": float(np.max(errs)) if errs else None,
            "evaluations": self.evaluations,
            "joints_from_sensor_m": list(self.rig.track.joints.arc_positions_from_sensor_m),
            "sensor_position_scan": [{"spans_after_joint": k, "cost": c} for k, c in self.sensor_scan],
        }


class _BudgetSpent(Exception):
    pass


def with_sensor_in_section(track: TrackParameters, spans_after_joint: float) -> TrackParameters:
    """The joints placed so that the instrumented sleeper lies ``spans_after_joint`` mean
    spans after the joint before it, the sections equal (n_sleepers / n_joints each).

    Where the sensor sits in its section decides which section modes the hammer sees: at
    mid-section the odd longitudinal modes of a section have a node there (T3x and T5x
    vanish); the rig's position is not published, so the calibration scans it.
    """
    lay = track.layout
    n_j = len(track.joints.arc_positions_from_sensor_m)
    span = lay.circumference_m / lay.n_sleepers
    per = lay.n_sleepers / n_j
    pos = tuple(float((-spans_after_joint + per * i) * span) for i in range(n_j))
    return dataclasses.replace(track, joints=dataclasses.replace(track.joints, arc_positions_from_sensor_m=pos))


def joint_calibrate(
    rig: RigModel,
    targets: RigTargets,
    fit: tuple[FitParameter, ...] | None = None,
    max_evaluations: int = 200,
    global_samples: int = 0,
    seed: int = 0,
    n_freq: int = 300,
    progress: Callable[[int, float], None] | None = None,
    sensor_positions_spans: tuple[float, ...] = (),
) -> JointResult:
    """Bounded least squares over every direction's peaks and P2 at once (see module
    doc); ``global_samples`` > 0 first scans a scrambled Sobol design of the box
    (seeded) and starts from its best point. The best point seen is the result.

    ``sensor_positions_spans``: where the sensor may sit in its section (spans after the
    joint before it, :func:`with_sensor_in_section`); a discrete choice, so each is
    evaluated at the start and the best is kept for the fit.
    """
    validate(rig.track)
    validate(rig.wheel)
    if fit is None:
        fit = joint_fit_for(rig.track)
    scanned: list[tuple[float, float]] = []
    if sensor_positions_spans:
        for k in sensor_positions_spans:
            cand = dataclasses.replace(rig, track=with_sensor_in_section(rig.track, k))
            e = evaluate_rig(cand, targets, n_freq)
            scanned.append((k, float(e.residuals @ e.residuals)))
            if progress:
                progress(len(scanned), float(np.sqrt(np.mean(e.residuals ** 2))))
        k_best = min(scanned, key=lambda t: t[1])[0]
        rig = dataclasses.replace(rig, track=with_sensor_in_section(rig.track, k_best))
    lo = np.array([p.lo for p in fit])
    hi = np.array([p.hi for p in fit])
    x0 = np.clip(np.array([p.read(rig) for p in fit]), lo, hi)
    span_log = np.log(hi / lo)
    u0 = np.log(x0 / lo) / span_log
    best: list[Any] = [math.inf, u0, None]
    cache: dict[bytes, Evaluation] = {}
    count = [0]

    def build(u: NDArray[np.float64]) -> RigModel:
        return apply_fit(rig, fit, lo * (hi / lo) ** np.clip(u, 0.0, 1.0))

    n_res = [0]

    def ev(u: NDArray[np.float64], spend: bool = True) -> Evaluation:
        key = np.round(u, 12).tobytes()
        if key in cache:
            return cache[key]
        if spend and count[0] >= max_evaluations:
            raise _BudgetSpent
        count[0] += 1
        try:
            e = evaluate_rig(build(u), targets, n_freq)
        except ParameterError:
            # a corner of the box no rig can take (a tube's wall over half its section):
            # every peak missed
            e = Evaluation(np.full(n_res[0] or 1, 0.5), {}, None)
        n_res[0] = n_res[0] or e.residuals.size
        cost = float(e.residuals @ e.residuals)
        if cost < best[0]:
            best[0], best[1], best[2] = cost, np.array(u, float), e
        if progress:
            progress(count[0], float(np.sqrt(np.mean(e.residuals ** 2))))
        cache[key] = e
        return e

    if global_samples > 0:
        from scipy.stats import qmc

        ev(u0)
        for u in qmc.Sobol(len(fit), scramble=True, seed=seed).random(global_samples):
            try:
                ev(u)
            except _BudgetSpent:
                break
        u0 = best[1]
    try:
        least_squares(lambda u: ev(u).residuals, u0, bounds=(0.0, 1.0), diff_step=0.02, x_scale=1.0)
    except _BudgetSpent:
        pass
    ub = best[1]
    e_best = best[2] if best[2] is not None else ev(ub, spend=False)
    # uncertainty: forward-difference Jacobian at the best point (outside the budget)
    h = 0.02
    J = np.empty((e_best.residuals.size, len(fit)))
    for k in range(len(fit)):
        du = np.zeros(len(fit))
        du[k] = h if ub[k] + h <= 1.0 else -h
        J[:, k] = (ev(ub + du, spend=False).residuals - e_best.residuals) / du[k]
    dof = max(1, e_best.residuals.size - len(fit))
    s2 = float(e_best.residuals @ e_best.residuals) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    sig_u = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    final = build(ub)
    fitted = {p.path: p.read(final) for p in fit}
    unc = {p.path: float(sig_u[k] * span_log[k]) for k, p in enumerate(fit)}
    bound = {p.path: ("lower" if ub[k] <= 0.01 else "upper" if ub[k] >= 0.99 else None) for k, p in enumerate(fit)}
    return JointResult(final, targets, fit, fitted, {p.path: p.read(rig) for p in fit}, unc, bound, e_best,
                       count[0] + len(scanned), scanned)


__all__ = ["RigModel", "RigTargets", "JOINT_FIT", "joint_fit_for", "load_rig_targets", "evaluate_rig", "joint_calibrate",
           "JointResult", "Target"]
