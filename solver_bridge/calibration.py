"""Fitting track parameters to a measured hammer test (peak list or FRF).

This is how in-service track parameters are read from hammer tests: vary a bounded,
documented set of stiffnesses (and the uncertain geometry) until the model's
accelerance peaks sit on the measured ones, then read the fitted values.

Matching peaks to targets is the delicate part: a beam model of a ring has many small
peaks, and pairing each measured peak with the nearest model peak would let almost any
parameter set "fit". Pairs are therefore chosen by an order-preserving assignment
that also asks the model peak to be the *same kind of mode* as the measured one,
whenever the target says which kind (full-track, sleeper bending, rail on fastening,
pinned-pinned, a bending wavelength). Each mismatch of kind costs as much as a 10%
frequency error, so the fit prefers the physically right peak.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from solver_bridge.frf import Peak, describe_peak, find_accelerance_peaks, frequency_grid, hammer_vectors, point_receptance
from solver_bridge.schema import ParameterError, validate
from solver_bridge.track_model import assemble
from solver_bridge.track_parameters import TrackParameters

KIND_MISMATCH_COST = math.log(1.10)
ANTI_PREFIX = "anti-resonance"


class _BudgetSpent(Exception):
    """The fit used its evaluation budget; the best point so far is the result."""


class TargetError(ValueError):
    """A calibration target file is unreadable or malformed (message names the file)."""


@dataclass(frozen=True)
class FitParameter:
    """One fitted parameter: dotted path into :class:`TrackParameters` and its bounds.

    With ``relative_to`` set, the fitted coordinate is the ratio of this field to the
    field at that path (bounds are bounds of the ratio), applied after the absolute
    parameters: that is how "an unclipped seat is never stiffer than a clipped one"
    is a bound rather than a hope.
    """

    path: str
    lo: float
    hi: float
    unit: str
    why: str
    relative_to: str | None = None

    def read(self, record: Any) -> float:
        v = get_path(record, self.path)
        return v / get_path(record, self.relative_to) if self.relative_to else v


# The fitted set for vertical hammer tests. Each entry mainly moves one peak, which is
# what makes the fit well posed with six targets.
VERTICAL_FIT: tuple[FitParameter, ...] = (
    FitParameter("pad.spring.k_z_n_per_m", 4e6, 8e7, "N/m", "full-track resonance (T1)"),
    FitParameter("fastening.clipped.k_z_n_per_m", 5e7, 2e9, "N/m", "rail on fastening (T4)"),
    FitParameter("fastening.unclipped.k_z_n_per_m", 0.01, 1.0, "-", "unclipped-seat treatment (T4, T5), as a share of the clipped seat", "fastening.clipped.k_z_n_per_m"),
    FitParameter("rail.shear_coeff_vertical", 0.15, 0.8, "-", "pinned-pinned, set by shear at a 2-span wavelength (T6)"),
    FitParameter("sleeper.height_m", 0.012, 0.05, "m", "sleeper bending (T3); sleeper geometry is not published"),
    FitParameter("sleeper.width_m", 0.015, 0.08, "m", "sleeper mass under the rail seat (T1, T4); not published"),
    FitParameter("sleeper.length_m", 0.22, 0.45, "m", "sleeper bending against its mass (T3, T1); not published"),
    FitParameter("joints.bending_vertical_nm_per_rad", 1e2, 1e7, "N m/rad", "section modes (T2)"),
)
LATERAL_FIT: tuple[FitParameter, ...] = (
    FitParameter("pad.spring.k_y_n_per_m", 1e6, 8e7, "N/m", "full-track lateral resonance"),
    FitParameter("fastening.clipped.k_y_n_per_m", 5e6, 5e8, "N/m", "rail lateral on fastening"),
    FitParameter("fastening.unclipped.k_y_n_per_m", 0.003, 1.0, "-", "unclipped-seat treatment, share of the clipped seat", "fastening.clipped.k_y_n_per_m"),
    FitParameter("rail.shear_coeff_lateral", 0.15, 0.8, "-", "lateral pinned-pinned"),
    FitParameter("joints.bending_lateral_nm_per_rad", 1e2, 1e7, "N m/rad", "section modes"),
)
LONGITUDINAL_FIT: tuple[FitParameter, ...] = (
    FitParameter("pad.spring.k_x_n_per_m", 1e5, 3e7, "N/m", "sleeper longitudinal on the pads"),
    FitParameter("fastening.clipped.k_x_n_per_m", 5e6, 5e8, "N/m", "rail longitudinal on fastening"),
    FitParameter("fastening.unclipped.k_x_n_per_m", 0.003, 1.0, "-", "unclipped-seat treatment, share of the clipped seat", "fastening.clipped.k_x_n_per_m"),
    FitParameter("joints.axial_n_per_m", 1e5, 1e10, "N/m", "compression modes of the sections"),
)
FIT_SETS = {"z": VERTICAL_FIT, "y": LATERAL_FIT, "x": LONGITUDINAL_FIT}
# a tube sleeper (sleeper.wall_thickness_m > 0) adds its wall to the vertical set: with it
# the sleeper's mass (T1) and its bending (T3) are set apart
TUBE_WALL = FitParameter("sleeper.wall_thickness_m", 8e-4, 8e-3, "m",
                         "sleeper mass apart from its bending (T1 against T3); a tube of this wall")


def fit_set(params: TrackParameters, direction: str) -> tuple[FitParameter, ...]:
    """The fitted set for ``direction`` on this track: the tube's wall joins the vertical
    set when the sleeper is a tube (a solid sleeper has no wall to fit)."""
    fit = FIT_SETS[direction]
    if direction == "z" and params.sleeper.wall_thickness_m > 0.0:
        fit = fit + (TUBE_WALL,)
    return fit


def get_path(record: Any, path: str) -> float:
    for part in path.split("."):
        record = getattr(record, part)
    return float(record)


def set_path(record: Any, path: str, value: float) -> Any:
    """Copy of a frozen record tree with the field at dotted ``path`` replaced."""
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(record, **{head: value})
    return dataclasses.replace(record, **{head: set_path(getattr(record, head), rest, value)})


def apply_fit(record: Any, fit: tuple[FitParameter, ...], values: np.ndarray) -> Any:
    """Copy of ``record`` with the fitted values set: the absolute parameters first, then
    the relative ones as ratios to the (already set) fields they refer to."""
    for fp, v in zip(fit, values):
        if not fp.relative_to:
            record = set_path(record, fp.path, float(v))
    for fp, v in zip(fit, values):
        if fp.relative_to:
            record = set_path(record, fp.path, float(v) * get_path(record, fp.relative_to))
    return record


@dataclass(frozen=True)
class Target:
    """A measured peak: frequency (Hz), and optionally its name, mode description and
    kind (``peak`` or ``anti-resonance``: a minimum of the accelerance)."""

    f_hz: float
    name: str = ""
    mode: str = ""
    kind: str = "peak"

    @property
    def anti(self) -> bool:
        return self.kind.startswith("anti")


@dataclass(frozen=True)
class Targets:
    direction: str
    peaks: tuple[Target, ...]
    source: str


def _fail(path: Path, why: str) -> TargetError:
    return TargetError(f"{path}: {why}")


def load_targets(path: str | Path, direction: str = "z") -> Targets:
    """Read a target file: a JSON peak list or a measured FRF as CSV.

    JSON: either ``{"peaks": [{"f_hz":..., "name":..., "mode":...}, ...]}`` or the
    project's reference file (``hammer_vertical_measured_peaks``: ``{"T1z": {"f":...,
    "mode":...}}``). CSV: columns frequency (Hz), magnitude[, phase]; a header row is
    allowed; its peaks (1 dB prominence) become the targets.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise _fail(p, f"cannot read target file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise _fail(p, "not a text file (expected JSON or CSV)") from None
    if p.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise _fail(p, f"not valid JSON ({exc.msg} at line {exc.lineno})") from None
        try:
            items = _json_targets(doc, direction, p)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            if isinstance(exc, TargetError):
                raise
            raise _fail(p, f"malformed peak entry ({exc!r})") from None
        for t in items:
            if not (math.isfinite(t.f_hz) and t.f_hz > 0):
                raise _fail(p, f"peak {t.name}: frequency must be positive and finite")
        return Targets(direction, tuple(sorted(items, key=lambda t: t.f_hz)), str(p))
    return _csv_targets(text, direction, p)


def _json_targets(doc: Any, direction: str, p: Path) -> list[Target]:
    items: list[Target] = []
    key = {"z": "hammer_vertical_measured_peaks", "y": "hammer_lateral_measured_peaks", "x": "hammer_longitudinal_measured_peaks"}[direction]
    if isinstance(doc, dict) and key in doc:
        for name, v in doc[key].items():
            items.append(Target(float(v["f"]), name, str(v.get("mode", "")), str(v.get("kind", "peak"))))
    elif isinstance(doc, dict) and isinstance(doc.get("peaks"), list):
        for i, v in enumerate(doc["peaks"]):
            if not isinstance(v, dict) or "f_hz" not in v:
                raise _fail(p, f"peaks[{i}] has no f_hz")
            items.append(Target(float(v["f_hz"]), str(v.get("name", f"P{i + 1}")), str(v.get("mode", "")),
                                str(v.get("kind", "peak"))))
    else:
        raise _fail(p, f"no 'peaks' list and no '{key}' table")
    if not items:
        raise _fail(p, "no target peaks")
    return items


def _csv_targets(text: str, direction: str, p: Path) -> Targets:
    rows: list[tuple[float, float]] = []
    for i, row in enumerate(csv.reader(text.splitlines())):
        if not row or row[0].strip().startswith("#"):
            continue
        try:
            f, mag = float(row[0]), float(row[1])
        except (ValueError, IndexError):
            if i == 0:
                continue  # header
            raise _fail(p, f"line {i + 1}: expected frequency,magnitude[,phase]") from None
        if not (math.isfinite(f) and math.isfinite(mag)) or f <= 0 or mag <= 0:
            raise _fail(p, f"line {i + 1}: frequency and magnitude must be positive and finite")
        rows.append((f, mag))
    if len(rows) < 5:
        raise _fail(p, "an FRF needs at least 5 rows of frequency,magnitude")
    arr = np.asarray(rows)
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise _fail(p, "frequencies must increase")
    peaks = find_accelerance_peaks(arr[:, 0], arr[:, 1].astype(complex), 1.0)
    if not peaks:
        raise _fail(p, "the FRF has no peaks")
    return Targets(direction, tuple(Target(f, f"P{i + 1}") for i, (f, _) in enumerate(peaks)), str(p))


_LAMBDA = re.compile(r"wavelength\D{0,12}?([\d.]+)\s*(m|spans?)\b")


def kind_matches(target: Target, peak: Peak, span_m: float) -> bool:
    """Whether a model peak is the kind of mode the target describes (True if unknown)."""
    t, m = target.mode.lower(), peak.mode.lower()
    if target.anti != m.startswith(ANTI_PREFIX):
        return False
    if target.anti:
        return True  # an anti-resonance's mode lives in a neighbouring subsystem: no kind to check
    if not t:
        return True
    if "pinned" in t:
        return "pinned" in m
    if "full-track" in t:
        return m.startswith("full-track")
    if "sleeper" in t and "bending" in t:
        return m.startswith("sleeper")
    if "fastening" in t or "rail against sleeper" in t:
        return "fastening" in m
    mt = _LAMBDA.search(t)
    if mt and peak.wavelength_m:
        lam = float(mt.group(1)) * (span_m if mt.group(2).startswith("span") else 1.0)
        return abs(math.log(peak.wavelength_m / lam)) < math.log(1.4)
    return True


def match_peaks(targets: tuple[Target, ...], peaks: list[Peak], span_m: float) -> list[tuple[Peak | None, bool]]:
    """Order-preserving assignment of model peaks to targets (sorted by frequency),
    minimising log-frequency error plus a cost per mismatch of mode kind."""
    nt, npk = len(targets), len(peaks)
    if npk == 0:
        return [(None, False)] * nt
    cost = np.empty((nt, npk))
    ok = np.empty((nt, npk), dtype=bool)
    for i, t in enumerate(targets):
        for j, pk in enumerate(peaks):
            ok[i, j] = kind_matches(t, pk, span_m)
            cost[i, j] = abs(math.log(pk.f_hz / t.f_hz)) + (0.0 if ok[i, j] else KIND_MISMATCH_COST)
            if t.anti != pk.mode.startswith(ANTI_PREFIX):
                cost[i, j] += 1.0  # a maximum never stands in for a minimum, nor the reverse
    if npk < nt:  # fewer peaks than targets: nearest per target, no order constraint
        js = np.argmin(cost, axis=1)
        return [(peaks[j], bool(ok[i, j])) for i, j in enumerate(js)]
    inf = float("inf")
    best = np.full((nt, npk), inf)
    back = np.zeros((nt, npk), dtype=int)
    best[0] = cost[0]
    for i in range(1, nt):
        run_min, run_arg = inf, -1
        for j in range(npk):
            if j >= 1 and best[i - 1, j - 1] < run_min:
                run_min, run_arg = best[i - 1, j - 1], j - 1
            best[i, j] = cost[i, j] + run_min
            back[i, j] = run_arg
    j = int(np.argmin(best[-1]))
    picks = [j]
    for i in range(nt - 1, 0, -1):
        j = back[i, j]
        picks.append(j)
    picks.reverse()
    return [(peaks[j], bool(ok[i, j])) for i, j in enumerate(picks)]


def model_peaks(params: TrackParameters, direction: str, fmin_hz: float, fmax_hz: float, n_freq: int,
                anti: bool = False) -> list[Peak]:
    """Peaks of the hammer accelerance at the sensor sleeper, each classified; with
    ``anti`` also its anti-resonances (minima of 1 dB prominence, mode named
    ``anti-resonance``), in one frequency-sorted list."""
    model = assemble(params)
    b = hammer_vectors(model, direction, params.layout.sensor_sleeper)
    f = frequency_grid(fmin_hz, fmax_hz, n_freq)
    acc = -((2 * np.pi * f) ** 2) * point_receptance(model, b, b, f)
    out = [describe_peak(model, b, direction, fp, mp) for fp, mp in find_accelerance_peaks(f, acc, 1.0)]
    if anti:
        out += [Peak(fp, 1.0 / mp, ANTI_PREFIX, {}, None) for fp, mp in find_accelerance_peaks(f, 1.0 / acc, 1.0)]
    return sorted(out, key=lambda p: p.f_hz)


@dataclass
class CalibrationResult:
    params: TrackParameters
    fitted: dict[str, float]
    initial: dict[str, float]
    targets: Targets
    matches: list[tuple[Peak | None, bool]]
    evaluations: int
    history: list[float] = field(default_factory=list)

    def rows(self) -> list[dict[str, Any]]:
        out = []
        for t, (pk, ok) in zip(self.targets.peaks, self.matches):
            out.append({
                "name": t.name,
                "target_hz": t.f_hz,
                "model_hz": pk.f_hz if pk else None,
                "error_pct": 100.0 * (pk.f_hz / t.f_hz - 1.0) if pk else None,
                "target_mode": t.mode,
                "model_mode": pk.mode if pk else None,
                "kind_matches": ok,
            })
        return out

    def as_dict(self) -> dict[str, Any]:
        errs = [abs(r["error_pct"]) for r in self.rows() if r["error_pct"] is not None]
        return {
            "direction": self.targets.direction,
            "target_file": self.targets.source,
            "fitted": self.fitted,
            "initial": self.initial,
            "peaks": self.rows(),
            "max_abs_error_pct": max(errs) if errs else None,
            "mean_abs_error_pct": float(np.mean(errs)) if errs else None,
            "evaluations": self.evaluations,
        }


def calibrate(
    params: TrackParameters,
    targets: Targets,
    fit: tuple[FitParameter, ...] | None = None,
    max_evaluations: int = 80,
    n_freq: int = 300,
    progress: Any = None,
    global_samples: int = 0,
    seed: int = 0,
) -> CalibrationResult:
    """Least-squares fit of ``fit`` (default: the set for the target's direction).

    Parameters move in normalised log coordinates within their bounds; residuals are
    the log frequency errors of the matched peaks plus the mode-kind mismatch costs.
    ``max_evaluations`` counts every model evaluation of the local fit (finite-difference
    Jacobians included); the best point seen is returned.
    Peak matching makes the objective piecewise smooth, so ``global_samples`` > 0 first
    scans a scrambled Sobol design of the box and starts the local fit from its best
    point (the starting configuration competes too).
    """
    fit = fit_set(params, targets.direction) if fit is None else fit
    validate(params)
    span = params.layout.circumference_m / params.layout.n_sleepers
    fmin = 0.6 * targets.peaks[0].f_hz
    fmax = min(1.25 * targets.peaks[-1].f_hz, params.mesh.max_frequency_hz)
    lo = np.array([p.lo for p in fit])
    hi = np.array([p.hi for p in fit])
    x0 = np.array([p.read(params) for p in fit])
    x0 = np.clip(x0, lo, hi)
    u0 = np.log(x0 / lo) / np.log(hi / lo)
    history: list[float] = []
    best: list[Any] = [float("inf"), u0]
    cache: dict[bytes, tuple[np.ndarray, list[tuple[Peak | None, bool]]]] = {}

    def build(u: np.ndarray) -> TrackParameters:
        return apply_fit(params, fit, lo * (hi / lo) ** np.clip(u, 0.0, 1.0))

    def evaluate(u: np.ndarray) -> tuple[np.ndarray, list[tuple[Peak | None, bool]]]:
        key = np.round(u, 12).tobytes()
        if key in cache:
            return cache[key]
        if len(history) >= budget:
            raise _BudgetSpent
        try:
            peaks = model_peaks(build(u), targets.direction, fmin, fmax, n_freq, anti=any(t.anti for t in targets.peaks))
        except ParameterError:
            peaks = []  # a corner of the box no rig can take (a tube's wall over half its section)
        matches = match_peaks(targets.peaks, peaks, span)
        res = []
        for t, (pk, ok) in zip(targets.peaks, matches):
            res.append(math.log(pk.f_hz / t.f_hz) if pk else 0.5)
            res.append(0.0 if ok else KIND_MISMATCH_COST)
        r = np.asarray(res)
        history.append(float(r @ r))
        if history[-1] < best[0]:
            best[0], best[1] = history[-1], np.array(u, dtype=float)
        if progress:
            progress(len(history), float(np.sqrt(np.mean(r[0::2] ** 2))))
        cache[key] = (r, matches)
        return cache[key]

    budget = max_evaluations + (global_samples + 1 if global_samples > 0 else 0)
    if global_samples > 0:
        from scipy.stats import qmc

        design = qmc.Sobol(len(fit), scramble=True, seed=seed).random(global_samples)
        cands = [u0] + list(design)
        for u in cands:
            evaluate(u)
        u0 = best[1]
    try:
        least_squares(lambda u: evaluate(u)[0], u0, bounds=(0.0, 1.0), diff_step=0.02, x_scale=1.0)
    except _BudgetSpent:
        pass
    best_u = best[1]
    _, matches = evaluate(best_u)
    fitted_params = build(best_u)
    return CalibrationResult(
        params=fitted_params,
        fitted={p.path: get_path(fitted_params, p.path) for p in fit},
        initial={p.path: get_path(params, p.path) for p in fit},
        targets=targets,
        matches=matches,
        evaluations=len(history),
        history=history,
    )
