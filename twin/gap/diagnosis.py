"""The sim-to-real gap diagnosis: where the gap lies, which unmodelled effect explains
it, and how far it shrinks on data not used for the fit.

1. **Where.** The measured record is cut into segments (``features.SEGMENT_S``),
   alternately given to a fit half (A) and a held-out half (B). The twin is run with
   ``n_seeds`` roughness seeds (the measured roughness is unknown): their spread, with
   the measured segments' own scatter, is the control band of every feature (band
   level per channel, force per ring sector, high-frequency force per sleeper). A
   feature's gap counts only where it leaves the band: ``|z| > Z_SIGNIFICANT``; the
   report names a cell ("where", "unexplained") only at a family-wise 5 % over all the
   cells (:func:`report_threshold`, about |z| > 4 for a thousand cells).
2. **Which effect.** Each candidate's response (its change of every feature) is known
   exactly for sensor effects and from solver runs at a few parameter values for
   physics effects (same roughness seed as the baseline, so the change is free of
   roughness scatter; linear interpolation between them). Its parameters are fitted to
   half A (least squares in z) and it is scored on half B: the drop of chi-square,
   less ``ln(N)`` per parameter (BIC). Forward selection adds effects while one still
   scores above ``MIN_SCORE`` - each later candidate scored with the effects already
   chosen fitted again beside it (backfitting), so a first effect that took up part of
   an overlapping one's signature does not hide it; no candidate above it: the gap is
   reported as unexplained where it stays significant.
3. **How far it shrinks.** The twin is re-run with the selected effects at their fitted
   parameters, and the held-out gap before and after is compared per band and overall.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twin.config import RigConfig
from solver_bridge.effects import (BASELINE_PUBLISHED, BASELINE_TWIN, LIBRARY, Effect, Parameter, candidates,
                                   check_baseline, effect, ring_distance)
from recordings.compare import nominal_centre_hz
from twin.gap.features import (BAND_CENTRES_HZ, N_SECTORS, SLEEPER_AXES, SLEEPER_BANDS_HZ, SegmentFeatures,
                               segment_features)

N_SLEEPER_BANDS = len(SLEEPER_BANDS_HZ)
from twin.gap.record import Record, RecordError

Z_SIGNIFICANT = 3.0
# What the report claims ("where", "unexplained") holds over all the cells at once: at
# |z| > 3 a thousand cells of a recording of the twin itself would give about three
# by chance. A cell is named when it leaves the band at a family-wise 5 % (two-sided,
# Bonferroni over the cells the held-out half saw) - never below Z_SIGNIFICANT.
FAMILY_ALPHA = 0.05


def report_threshold(n_cells: int) -> float:
    """The |z| above which a cell is named in the report, for ``n_cells`` cells."""
    from scipy.stats import norm

    return max(Z_SIGNIFICANT, float(norm.isf(0.5 * FAMILY_ALPHA / max(n_cells, 1))))
MIN_SCORE = 10.0  # held-out chi-square drop (after the BIC penalty) for an effect to count
MAX_EFFECTS = 3
# Accepting an effect (judged on the held-out half, with every selected effect applied):
# its footprint is where its fitted response moves a feature by at least FOOTPRINT_Z
# held-out sigmas - where its physics says it acts. It "explains" when it removes at least
# ACCEPT_SHARE of the held-out chi-square over the footprint's significant cells and leaves
# at most ACCEPT_RESIDUAL of those cells significant; it "partly explains" from PARTIAL_SHARE;
# below that it is rejected. A residual inside the footprint of an effect fitted at the edge
# of its prior is that effect's, not evidence for a later one.
FOOTPRINT_Z = 1.0
LOCAL_REACH = 3  # sleepers from its site a local defect's own gap may reach (beyond: elsewhere on the ring)
ACCEPT_SHARE = 0.5
ACCEPT_RESIDUAL = 0.25
PARTIAL_SHARE = 0.2
# A gap spread thinly over many band cells (a damping, a footprint: every cell 1-3 sigma)
# names no single cell, yet is plain along the effect's own response: the held-out gap
# projected on the fitted response, in sigmas (a matched filter, N(0, 1) without a gap).
# It counts in the 1/3-octave band cells (the halves are different stretches of time),
# and in the sleeper and ring cells only for an effect the same all round the ring: a
# sleeper's passes in the two halves roll over the same rail (its roughness), so a local
# effect sited where the fit half's rail was rough finds the same rough spot held out.
ACCEPT_RULE = (f"An effect counts where its fitted response moves the features by at least {FOOTPRINT_Z:g} held-out "
               f"sigma (its footprint): it explains when, with every selected effect applied, it removes at least "
               f"{100 * ACCEPT_SHARE:.0f} % of the held-out chi-square over the footprint's cells the report names (a "
               f"family-wise {100 * FAMILY_ALPHA:.0f} % over all cells) and "
               f"leaves at most {100 * ACCEPT_RESIDUAL:.0f} % of them significant; it partly explains from "
               f"{100 * PARTIAL_SHARE:.0f} %; otherwise it is rejected and the gap reported unexplained. Where the "
               "footprint has no such cell, a gap spread thinly counts when the held-out gap projected on the fitted "
               "response reaches the same threshold (in sigmas), over the 1/3-octave band cells, and for an effect "
               "the same all round the ring over its sleeper and ring cells too: the effect explains when it "
               f"removes at least {100 * ACCEPT_SHARE:.0f} % of that projection's square and leaves it below the "
               "threshold. A local effect (one sleeper) is rejected when, with every selected effect applied, "
               f"sleeper cells more than {LOCAL_REACH} sleepers from its site still leave the band, two at least and "
               "as many as it explained at its own (a gap the ring has throughout, such as at every joint), and, "
               "more than a sleeper from the rail sensor, when no gap shows within its reach (no cell the report "
               "names, and the gap along its response over those sleeper cells below the threshold). A parameter at the edge of its prior range is reported as such, and the residual in its "
               "footprint is not credited to another effect.")
SURROGATE_S = 4.0  # length of the effect-response runs (s of simulated time)
GRID = 41  # fit grid per continuous parameter
FLOOR = {"bands": 0.3, "ring": 5.0, "sleeper": 0.7}  # model-form floor of each feature's band (dB, N, dB)
# a physics effect's response is sampled at these fractions of its prior range ...
KNOTS = (0.0, 0.5, 1.0)
# ... except a resonance's frequency, whose peak moves band by band on the 1/3-octave
# scale: sampled at every third of an octave and interpolated in log(frequency) - between
# knots farther apart the interpolation is two half-peaks, not one that moved (the
# wheelset's mode: 4 s runs at 700 and 1300 Hz against the knots 400 / 1000 / 1600 Hz,
# rms error 48 % and 86 % of the response, 5 % and 15 % from seven knots). (A damping
# ratio in log(zeta) did no better than linear: 9-12 % against 4-10 %.)
LOG_KNOTS = {"wheelset_flexibility": 7}
CONDITION_TOLERANCE = {"preload_n": (0.01, 10.0), "speed_m_per_s": (0.01, 0.01), "angle_of_attack_rad": (0.05, 1e-4),
                       "braking_torque_nm": (0.02, 0.5), "friction_coefficient": (0.05, 0.01)}


HUBER_Z = 5.0


def loss(z: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    """Chi-square with Huber tails (|z| above HUBER_Z counts linearly): a feature whose
    control band is under-estimated must not decide the ranking alone."""
    a = np.abs(z)
    return np.sum(np.where(a <= HUBER_Z, a * a, 2 * HUBER_Z * a - HUBER_Z**2), axis=axis)


class GapInputError(ValueError):
    """Input the diagnosis cannot use (one line)."""


# --- feature vectors -----------------------------------------------------------------

@dataclass
class Layout:
    """The flat feature vector's labels: (group, channel, bin)."""

    channels: list[str]
    ring_channels: list[str]
    n_sleepers: int

    @property
    def sizes(self) -> dict[str, int]:
        return {"bands": len(self.channels) * len(BAND_CENTRES_HZ), "ring": len(self.ring_channels) * N_SECTORS,
                "sleeper": N_SLEEPER_BANDS * self.n_sleepers}

    def flat(self, f: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        return np.concatenate([np.ravel(f["bands"]), np.ravel(f["ring"]), np.ravel(f["sleeper"])])

    def groups(self) -> NDArray[np.int64]:
        s = self.sizes
        return np.concatenate([np.full(s["bands"], 0), np.full(s["ring"], 1), np.full(s["sleeper"], 2)])

    def unflat(self, v: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        s = self.sizes
        a, b = s["bands"], s["bands"] + s["ring"]
        return {"bands": v[:a].reshape(len(self.channels), -1), "ring": v[a:b].reshape(len(self.ring_channels), -1),
                "sleeper": v[b:]}


# the sensor faults the checks find (twin.gap.checks): a channel so read is no evidence of
# the twin's physics, so its cells stay out of the fit and of the report's gap. Mains hum
# is not among them: its lines are narrow, the rest of the channel is sound.
SENSOR_FAULTS = ("gain", "axis", "dead", "dropout", "clipping")


def faulty_cells(layout: Layout, findings: Sequence[Any]) -> NDArray[np.bool_]:
    """The feature cells a sensor fault found by the checks makes unusable: the channel's
    band levels, its ring sectors, and for a wheel's dynamometer axis the sleeper bands
    read on that axis (the held-out half's sleeper levels are wheel 2's, the fit half's
    wheel 1's). An axis fault (swapped or reversed) spoils the whole dynamometer. With a
    gain fault in the fit, a wheel's Z 5-20 % high came out as more roughness (10 s,
    gain 1.05-1.2: "partly explained by roughness_level"), swapped axes as a
    frequency-dependent damping."""
    bad = np.zeros(sum(layout.sizes.values()), bool)
    u = layout.unflat(bad)  # views on bad
    sl = u["sleeper"].reshape(N_SLEEPER_BANDS, -1)
    for f in findings:
        if f.kind not in SENSOR_FAULTS:
            continue
        chans = [f.channel]
        if f.kind == "axis":
            inst = f.channel.rsplit("/", 1)[0]
            chans = [c for c in layout.channels if c.rsplit("/", 1)[0] == inst]
        for c in chans:
            if c in layout.channels:
                u["bands"][layout.channels.index(c)] = True
            if c in layout.ring_channels:
                u["ring"][layout.ring_channels.index(c)] = True
            parts = c.split("/")
            if len(parts) == 3 and parts[0].startswith("wheel") and parts[1] == "dynamometer":
                for j, ax in enumerate(SLEEPER_AXES):
                    if ax == parts[2]:
                        sl[j] = True
    return bad


def _pooled_var(layout: Layout, var: NDArray[np.float64], dof: int) -> NDArray[np.float64]:
    """Seed variance from a few seeds (``dof`` = seeds - 1) is itself noisy: never below
    the variance its row's median says, nor, for a band, the one the median over the
    channels in that band says (the roughness drives every channel at a frequency alike;
    below 100 Hz a row's median, set by the quieter bands above, would not hold a band's
    scatter). The median of a sample variance with ``dof`` degrees of freedom is
    sigma^2 chi2.median(dof) / dof - 0.69 sigma^2 from three seeds - so a median is
    scaled up by the inverse before it stands for sigma^2."""
    from scipy.stats import chi2

    k = max(dof, 1) / float(chi2.median(max(dof, 1)))
    u = layout.unflat(var.copy())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a band no channel has (the rail's lowest) stays NaN
        u["bands"] = np.fmax(u["bands"], k * np.nanmedian(u["bands"], axis=0, keepdims=True))
    for key in ("bands", "ring"):
        m = u[key]
        med = np.nanmedian(m, axis=1, keepdims=True)
        u[key] = np.fmax(m, k * med)
    sl = u["sleeper"].reshape(N_SLEEPER_BANDS, -1)
    u["sleeper"] = np.fmax(sl, k * np.nanmedian(sl, axis=1, keepdims=True)).ravel()
    return layout.flat(u)


def features_of(rec: Record, cfg: RigConfig) -> SegmentFeatures:
    """The record's segment features on the configuration's ring (sensor sleeper, spans)."""
    lay = cfg.track.layout
    spans = np.asarray(lay.spans_m(), float)
    arc = float(np.sum(spans[: lay.sensor_sleeper - 1]))
    try:
        return segment_features(rec, lay.circumference_m, lay.n_sleepers, arc, float(spans[lay.sensor_sleeper - 1]))
    except ValueError as exc:
        raise GapInputError(f"{rec.path}: {exc}" if rec.path else str(exc)) from None


# --- runs ----------------------------------------------------------------------------

def _features_of_run(cfg: RigConfig, effects: dict[str, dict[str, float]], duration_s: float, seed: int,
                     noise_seed: int | None = None, baseline: str = BASELINE_TWIN) -> SegmentFeatures:
    from twin.gap.twin_run import twin_record

    rec, _ = twin_record(cfg, effects, duration_s, seed, noise_seed, baseline=baseline)
    return features_of(rec, cfg)


def _one_blas_thread() -> None:
    """A pool worker's BLAS on one thread: the pool already fills the cores, and two
    workers' spinning BLAS threads each took a core the other's kernel needed (two 4 s
    effect runs side by side: 46-52 s with the default threads, 39-44 s with one)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")


def local_executor(workers: int) -> Executor:
    import multiprocessing as mp

    # fork would copy the parent's numba/zenoh threads; spawn starts clean workers
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_one_blas_thread)


class Runs:
    """Twin runs in parallel on an executor (local processes by default, or a Dask
    client's ``submit``), each run once per (effects, duration, seed)."""

    def __init__(self, cfg: RigConfig, executor: Any, baseline: str = BASELINE_TWIN) -> None:  # noqa: ANN401
        self.cfg = cfg
        self.baseline = check_baseline(baseline)
        self.ex = executor
        self.futures: dict[str, Any] = {}
        self.n_runs = 0

    @staticmethod
    def key(effects: dict[str, dict[str, float]], duration_s: float, seed: int) -> str:
        return repr((sorted((k, sorted(v.items())) for k, v in effects.items()), round(duration_s, 6), seed))

    def submit(self, effects: dict[str, dict[str, float]], duration_s: float, seed: int) -> str:
        k = self.key(effects, duration_s, seed)
        if k not in self.futures:
            self.futures[k] = self.ex.submit(_features_of_run, self.cfg, effects, duration_s, seed, None, self.baseline)
            self.n_runs += 1
        return k

    def result(self, k: str) -> SegmentFeatures:
        return self.futures[k].result()


class GapSession:
    """Executor, twin runs and the in-process baseline, kept across diagnoses of the same
    configuration and baseline view (the blind check diagnoses many recordings of one
    condition)."""

    def __init__(self, cfg: RigConfig, workers: int = 2, executor: Any = None,  # noqa: ANN401
                 baseline: str = BASELINE_TWIN) -> None:
        self.cfg = cfg
        self.baseline = check_baseline(baseline)
        self.own = executor is None
        self.ex = executor or local_executor(workers)
        self.runs = Runs(cfg, self.ex, baseline)
        self.base: dict[float, Any] = {}

    def close(self) -> None:
        if self.own:
            self.ex.shutdown(wait=False, cancel_futures=True)


# --- effect responses ----------------------------------------------------------------

@dataclass
class Response:
    """An effect's change of the flat feature vector as a function of its parameters."""

    effect: Effect
    grid: list[dict[str, float]]  # parameter points the fit searches
    delta: NDArray[np.float64]  # (len(grid), n_features)
    note: str = ""

    def at(self, params: dict[str, float]) -> NDArray[np.float64]:
        """The response at one of its grid points (a fitted candidate's parameters)."""
        return self.delta[next(i for i, g in enumerate(self.grid) if g == params)]


def _log_scale(e: Effect, p: Parameter | None = None) -> bool:
    return e.name in LOG_KNOTS and (p is None or p is e.parameters[0])


def _knots(e: Effect, p: Parameter | None = None) -> list[float]:
    p = p or e.parameters[0]
    if _log_scale(e, p):
        return [float(x) for x in np.geomspace(p.lo, p.hi, LOG_KNOTS[e.name])]
    return [p.lo + f * (p.hi - p.lo) for f in KNOTS]


def _fit_grid(e: Effect) -> NDArray[np.float64]:
    """The fit's grid over an effect's (first, continuous) parameter, on its knots' scale."""
    p = e.parameters[0]
    return np.geomspace(p.lo, p.hi, GRID) if _log_scale(e) else np.linspace(p.lo, p.hi, GRID)


# ring_out_of_round's runs: the top amplitude at phases 0, pi/4, pi/2, 3 pi/4 and pi/8, i.e.
# the AoA variation's cos and sin patterns of either sign and their sum (_ring_response)
RING_PHASES = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi / 8)


def ring_form(layout: Layout, base: NDArray[np.float64], runs: list[NDArray[np.float64]],
              hi: float) -> Callable[[float, float], NDArray[np.float64]]:
    """ring_out_of_round's feature change at (amplitude, phase) from its runs at ``hi``
    and ``RING_PHASES``. The AoA variation a cos 2(theta - phi) = x cos 2 theta + y sin 2
    theta (x = a cos 2 phi, y = a sin 2 phi) is quasi-static (two cycles per lap), and the
    forces it drives are linear in it: a mean force is linear in (x, y), a band level's
    power quadratic (a sum over the positions it averages of b delta + c delta^2). So each
    cell is a quadratic form in (x, y) - in power for the band and sleeper levels (dB), in
    value for the ring's mean forces - which the five runs fix. Linear scaling of the dB
    changes missed them by 30-220 % at 1-3 mrad (4 s runs; one sign of the variation
    raises a sleeper's lateral level as much as the other: the level is even in it where
    the creep force's own AoA is small), and a lost pad took up the rest."""
    db = layout.groups() != 1  # band and sleeper levels; the ring's sectors are forces (N)

    def lin(f: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.array(f, dtype=float)
        out[db] = 10.0 ** (out[db] / 10.0)
        return out

    v0 = lin(base)
    vc, vs, vmc, vms, vd = (lin(r) for r in runs)
    p1, q11 = (vc - vmc) / (2 * hi), (vc + vmc - 2 * v0) / (2 * hi**2)
    p2, q22 = (vs - vms) / (2 * hi), (vs + vms - 2 * v0) / (2 * hi**2)
    h = hi / math.sqrt(2.0)
    q12 = (vd - v0 - (p1 + p2) * h - (q11 + q22) * h * h) / (h * h)

    def at(a: float, phase: float) -> NDArray[np.float64]:
        x, y = a * math.cos(2 * phase), a * math.sin(2 * phase)
        v = v0 + p1 * x + p2 * y + q11 * x * x + q22 * y * y + q12 * x * y
        out = v - v0
        # a power the form takes below a millionth of the baseline's is the form's
        # extrapolation, not a level: floored there
        with np.errstate(invalid="ignore", divide="ignore"):
            out[db] = 10.0 * np.log10(np.maximum(v[db], 1e-6 * v0[db]) / v0[db])
        return out

    return at


def _ring_response(e: Effect, layout: Layout, base: NDArray[np.float64], runs: list[NDArray[np.float64]]) -> Response:
    """ring_out_of_round's response over its (amplitude, phase) grid (:func:`ring_form`)."""
    amp_p, _ph = e.parameters
    at = ring_form(layout, base, runs, amp_p.hi)
    grid, dl = [], []
    for a in np.linspace(amp_p.lo, amp_p.hi, 13):
        for ph in np.linspace(0, math.pi, 24, endpoint=False):
            grid.append({"amplitude_mrad": float(a), "phase_rad": float(ph)})
            dl.append(at(float(a), float(ph)))
    return Response(e, grid, np.stack(dl), "quadratic in the AoA variation's cos/sin parts (power of a level, "
                                           "value of a mean force)")


def _interp_delta(x_knots: list[float], d_knots: list[NDArray[np.float64]], x: NDArray[np.float64],
                  log: bool = False) -> NDArray[np.float64]:
    """Piecewise-linear interpolation of the knots' feature changes at ``x`` (in log x
    where ``log``: every knot and point then above 0)."""
    xk = np.log(np.asarray(x_knots, float)) if log else np.asarray(x_knots, float)
    x = np.log(np.asarray(x, float)) if log else np.asarray(x, float)
    order = np.argsort(xk)
    xk = xk[order]
    dk = np.stack([d_knots[i] for i in order])
    out = np.empty((x.size, dk.shape[1]))
    for j, xv in enumerate(x):
        i = int(np.clip(np.searchsorted(xk, xv) - 1, 0, len(xk) - 2))
        t = (xv - xk[i]) / (xk[i + 1] - xk[i])
        out[j] = dk[i] + t * (dk[i + 1] - dk[i])
    return out


# --- the diagnosis -------------------------------------------------------------------

@dataclass
class Candidate:
    name: str
    brief_item: int
    params: dict[str, float]
    uncertainty: dict[str, float]
    chi2_fit_before: float
    chi2_fit_after: float
    chi2_held_before: float
    chi2_held_after: float
    penalty: float
    score: float
    note: str = ""
    # the acceptance rule's evidence (see ACCEPT_RULE), set for the selected effects
    verdict: str = ""  # "explains", "partly explains" or "rejected: why"
    share_in_footprint: float | None = None
    residual_in_footprint: float | None = None
    footprint_cells: int = 0
    # where no single cell of the footprint is named: the held-out gap along the fitted
    # response in the band cells, in sigmas, before and (where it counts) with the
    # selected effects applied
    spread_z: float | None = None
    spread_z_after: float | None = None
    # a local effect: the held-out gap along its fitted response over the sleeper cells
    # within its reach (LOCAL_REACH), in sigmas - what it shows at its own sleeper
    site_z: float | None = None
    at_edge: list[str] = field(default_factory=list)  # "name at the upper edge of its prior [lo, hi]"

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class Diagnosis:
    layout: Layout
    selected: list[Candidate]
    ranking: list[Candidate]
    z_before_held: NDArray[np.float64]
    z_after_held: NDArray[np.float64] | None
    gap_db_before: NDArray[np.float64]  # measured - twin, all segments (flat)
    gap_db_after: NDArray[np.float64] | None
    shrinkage_held: float | None
    shrinkage_by_channel: dict[str, float]
    unexplained: list[str]
    where: list[str]
    timing_s: dict[str, float]
    n_runs: int
    measured_features: NDArray[np.float64] = field(repr=False, default=None)  # type: ignore[assignment]
    twin_features: NDArray[np.float64] = field(repr=False, default=None)  # type: ignore[assignment]
    twin_after_features: NDArray[np.float64] | None = field(repr=False, default=None)
    characteristic: list[dict[str, Any]] = field(default_factory=list)
    held_ok: NDArray[np.bool_] | None = field(repr=False, default=None)  # flat: the held-out half saw the cell
    findings: list[Any] = field(default_factory=list)  # twin.gap.checks.Finding: the checks before any fit
    baseline: str = BASELINE_TWIN  # the twin the gap is measured against (solver_bridge.effects.BASELINES)
    rejected: list[Candidate] = field(default_factory=list)  # selected by score, then refused by the rule
    statement: str = ""  # the diagnosis in one sentence (explained / partly explained / unexplained)
    z_report: float = Z_SIGNIFICANT  # |z| above which "where" and "unexplained" name a cell (report_threshold)
    # the effects acting everywhere whose fit was taken off the gap before the local effects were sited
    local_sited_after: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {
            "selected": [c.as_dict() for c in self.selected],
            "ranking": [c.as_dict() for c in self.ranking],
            "explained": bool(self.selected),
            "held_out_shrinkage": self.shrinkage_held,
            "held_out_shrinkage_by_channel": self.shrinkage_by_channel,
            "significant_cells_held_out_before": int(np.sum(np.abs(self.z_before_held) > Z_SIGNIFICANT)),
            "significant_cells_held_out_after": None if self.z_after_held is None
            else int(np.sum(np.abs(self.z_after_held) > Z_SIGNIFICANT)),
            "where": self.where,
            "where_threshold_z": self.z_report,
            "unexplained": self.unexplained,
            "characteristic_bands": self.characteristic,
            "timing_s": self.timing_s,
            "twin_runs": self.n_runs,
            "findings": [f.as_dict() for f in self.findings],
            "baseline": self.baseline,
            "rejected": [c.as_dict() for c in self.rejected],
            "statement": self.statement,
            "acceptance_rule": ACCEPT_RULE,
            "local_effects_sited_after": self.local_sited_after,
        }


def check_condition(rec: Record, cfg: RigConfig, path: str = "measured recording") -> None:
    """The measured operating condition must be the configuration's (within tolerance)."""
    cc = dataclasses.asdict(cfg.condition)
    missing = [k for k in CONDITION_TOLERANCE if k not in rec.condition]
    if missing:
        what = "no operating condition" if not rec.condition else f"operating condition lacks {', '.join(missing)}"
        raise GapInputError(
            f"{path}: {what}; `vtrack gap` needs {', '.join(CONDITION_TOLERANCE)}: import again with "
            + " ".join(f"--condition {k}={cc[k]:g}" for k in missing)
            + " (the values of the measurement; these are the config's) or a [condition] table in the --map file")
    for k, (rel, ab) in CONDITION_TOLERANCE.items():
        try:
            m = float(rec.condition[k])
        except (TypeError, ValueError):
            raise GapInputError(f"{path}: operating condition {k} = {rec.condition[k]!r} is not a number") from None
        if abs(m - cc[k]) > max(rel * abs(cc[k]), ab):
            raise GapInputError(f"{path}: condition.{k} = {m:g} differs from the config's {cc[k]:g} "
                                "(simulate the measured condition: --config with that [condition])")
    if abs(rec.fs_hz - cfg.daq.sample_rate_hz) > 1e-6:
        raise GapInputError(f"{path}: sampled at {rec.fs_hz:g} Hz, the twin's DAQ at {cfg.daq.sample_rate_hz:g} Hz "
                            "(refused, not resampled: set [daq] sample_rate_hz to the recording's rate)")


def _halves(n_seg: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    idx = np.arange(n_seg)
    return idx[idx % 2 == 0], idx[idx % 2 == 1]


def _describe_cells(layout: Layout, mask: NDArray[np.bool_], z: NDArray[np.float64]) -> list[str]:
    """Significant cells in words: channel and band range, ring sectors, sleepers."""
    u = layout.unflat(mask.astype(float))
    zz = layout.unflat(z)
    out = []
    for i, ch in enumerate(layout.channels):
        row = u["bands"][i] > 0
        j = 0
        while j < row.size:
            if row[j]:
                k = j
                while k + 1 < row.size and row[k + 1]:
                    k += 1
                sign = "above" if np.mean(zz["bands"][i, j:k + 1]) > 0 else "below"
                out.append(f"{ch} {nominal_centre_hz(BAND_CENTRES_HZ[j]):g}-{nominal_centre_hz(BAND_CENTRES_HZ[k]):g} Hz "
                           f"(1/3-octave band centres): measured {sign} the twin")
                j = k + 1
            else:
                j += 1
    for i, ch in enumerate(layout.ring_channels):
        sec = np.flatnonzero(u["ring"][i] > 0)
        if sec.size:
            out.append(f"{ch} mean force along the ring, sectors {', '.join(str(s + 1) for s in sec)} of {N_SECTORS}")
    for j, ((lo, hi), ax) in enumerate(zip(SLEEPER_BANDS_HZ, SLEEPER_AXES)):
        sl = np.flatnonzero(u["sleeper"][j * layout.n_sleepers:(j + 1) * layout.n_sleepers] > 0)
        if sl.size:
            out.append(f"{'vertical' if ax == 'Z' else 'lateral'} force {lo / 1e3:g}-{hi / 1e3:g} kHz at sleepers "
                       f"{', '.join(str(s + 1) for s in sl[:12])}"
                       + (" ..." if sl.size > 12 else ""))
    return out


def _edges(e: Effect, params: dict[str, float]) -> list[str]:
    """The fitted parameters that sit on an end of their prior range (a periodic phase
    and a searched sleeper have none)."""
    out = []
    for p in e.parameters:
        if p.discrete or p.name == "phase_rad":
            continue
        v = params[p.name]
        tol = 1e-9 * (p.hi - p.lo)
        if v <= p.lo + tol or v >= p.hi - tol:
            out.append(f"{p.name} at the {'lower' if v <= p.lo + tol else 'upper'} edge of its prior "
                       f"[{p.lo:g}, {p.hi:g}] {p.unit}")
    return out


def _along(z: NDArray[np.float64], w: NDArray[np.float64]) -> float:
    """``z`` projected on the unit vector along ``w`` (a matched filter, in sigmas)."""
    n = float(np.sqrt(np.sum(w**2)))
    return float(np.sum(z * w) / n) if n > 0 else 0.0


def _spread_cells(e: Effect, band_cells: NDArray[np.bool_], sleeper_cells: NDArray[np.bool_] | None,
                  ring_cells: NDArray[np.bool_] | None) -> NDArray[np.bool_]:
    """Where a gap spread along ``e``'s response counts: the band cells, and for an effect
    that is the same all round the ring its sleeper and ring cells too."""
    out = band_cells.copy()
    if not e.local:
        for m in (sleeper_cells, ring_cells):
            if m is not None:
                out |= m
    return out


def judge(selected: list[Candidate], deltas: list[NDArray[np.float64]], zB: NDArray[np.float64],
          z_after: NDArray[np.float64], sB: NDArray[np.float64], okB: NDArray[np.bool_],
          z_gap: float = Z_SIGNIFICANT, band_cells: NDArray[np.bool_] | None = None,
          sleeper_cells: NDArray[np.bool_] | None = None, ring_cells: NDArray[np.bool_] | None = None,
          sensor_sleeper: int | None = None, n_sleepers: int | None = None) -> None:
    """Set each selected candidate's verdict by the acceptance rule (ACCEPT_RULE), in
    the order they were selected; ``deltas``: each one's fitted response (flat),
    ``zB`` / ``z_after``: the held-out gap in sigmas before / with all of them applied;
    ``z_gap``: the |z| of a cell the report names (an effect explains only a gap the
    report would name: :func:`report_threshold`); ``band_cells``: the 1/3-octave band
    cells, where a gap spread along the footprint may count (None: none); ``sleeper_cells``:
    the sleeper-by-sleeper cells, where a local effect must leave no gap of its kind
    elsewhere (None: not checked); ``ring_cells``: the ring sectors. The sleeper and ring
    cells count in the spread for an effect the same all round the ring, not for a local
    one (whose site was chosen where the fit half's rail was rough). ``sensor_sleeper``
    and ``n_sleepers``: where the rail sensor sits on the ring; a local effect away from it
    must explain a gap at its own sleeper (None: not checked)."""
    spent = np.zeros(zB.size, bool)  # footprints of effects fitted at their prior's edge
    sleeper_no = np.zeros(zB.size, int)  # each sleeper cell's sleeper (1-based); the cells run band by band
    if sleeper_cells is not None and n_sleepers:
        idx = np.flatnonzero(sleeper_cells)
        sleeper_no[idx] = np.arange(idx.size) % n_sleepers + 1
    for c, d in zip(selected, deltas):
        c.at_edge = _edges(LIBRARY[c.name], c.params)
        fp = okB & (np.abs(np.nan_to_num(d)) >= FOOTPRINT_Z * np.where(okB, sB, np.inf))
        sig = fp & (np.abs(zB) > z_gap) & ~spent
        c.footprint_cells = int(np.sum(fp))
        c.spread_z = c.spread_z_after = c.site_z = None
        w_all = np.where(okB, np.nan_to_num(d) / np.where(okB, sB, np.inf), 0.0)  # its response in sigmas
        if not sig.any() and band_cells is not None:
            # every cell it moves, weighted by how far (a matched filter needs no footprint cut)
            fb = okB & _spread_cells(LIBRARY[c.name], band_cells, sleeper_cells, ring_cells) & ~spent
            w = np.where(fb, np.nan_to_num(d) / np.where(okB, sB, np.inf), 0.0)
            t = _along(np.where(fb, zB, 0.0), w)
            c.spread_z = t  # said even where it falls short: the evidence the verdict weighed
            if t >= z_gap:
                ta = _along(np.where(fb, z_after, 0.0), w)
                c.spread_z_after = ta
                if c.at_edge:
                    spent |= fp
                share = float(1.0 - max(ta, 0.0) ** 2 / t**2)
                c.share_in_footprint, c.residual_in_footprint = share, float(abs(ta) >= z_gap)
                why = _local_rejection(c, sig, fp, zB, z_after, w_all, okB, z_gap, sleeper_cells, sleeper_no,
                                       sensor_sleeper, n_sleepers)
                c.verdict = why or _verdict(share, c.residual_in_footprint, "along its response")
                continue
        if not sig.any():
            shadowed = (fp & spent & (np.abs(zB) > z_gap)).any()
            c.verdict = ("rejected: it acts only where an effect at its prior's edge left a residual" if shadowed
                         else "rejected: it acts nowhere the held-out gap is significant")
            if c.at_edge:
                spent |= fp
            c.share_in_footprint = c.residual_in_footprint = None
            continue
        if c.at_edge:
            spent |= fp
        share = float(1.0 - loss(z_after[sig]) / loss(zB[sig]))
        resid = float(np.mean(np.abs(z_after[sig]) > z_gap))
        c.share_in_footprint, c.residual_in_footprint = share, resid
        why = _local_rejection(c, sig, fp, zB, z_after, w_all, okB, z_gap, sleeper_cells, sleeper_no, sensor_sleeper,
                               n_sleepers)
        c.verdict = why or _verdict(share, resid, "where it acts")


def _local_rejection(c: Candidate, sig: NDArray[np.bool_], fp: NDArray[np.bool_], zB: NDArray[np.float64],
                     z_after: NDArray[np.float64], w: NDArray[np.float64], okB: NDArray[np.bool_], z_gap: float,
                     sleeper_cells: NDArray[np.bool_] | None, sleeper_no: NDArray[np.int64],
                     sensor_sleeper: int | None, n_sleepers: int | None) -> str | None:
    """Why a local effect (one sleeper) does not explain, by where its gap lies on the
    ring (None: it may; not local, or no sleeper cells: not checked). ``sig``: the
    significant cells it was judged on (none on the spread path), ``fp``: its footprint,
    ``w``: its fitted response in held-out sigmas, ``sleeper_no``: each sleeper cell's
    sleeper. Sets ``c.site_z``."""
    if sleeper_cells is None or not LIBRARY[c.name].local:
        return None
    site = c.params.get(LIBRARY[c.name].parameters[0].name)
    # its own gap: the sleeper cells within its reach (a clip fewer also nudges the ring's
    # modes, and with them the cells at every joint)
    if site is not None and n_sleepers is not None:
        near = sleeper_cells & (ring_distance(sleeper_no, site, n_sleepers) <= LOCAL_REACH)
    else:  # the ring unknown: its fitted footprint
        near = sleeper_cells & fp
    sig_here = int(np.sum(sig & near))
    own = okB & near
    c.site_z = _along(np.where(own, zB, 0.0), np.where(own, w, 0.0))
    away = (sensor_sleeper is not None and n_sleepers is not None and site is not None
            and ring_distance(site, sensor_sleeper, n_sleepers) > 1)
    if away and sig_here == 0 and c.site_z < z_gap:
        # away from the rail sensor a local defect shows at its own sleeper - in a cell, or
        # along its response over its reach; a clip fewer anywhere also nudges the ring's
        # longitudinal modes in the sensor's bands, which alone do not place it (10 s, every
        # rail joint softened: a clip "partly explained" at 71 by the rail sensor's X bands,
        # on its cells and along its response)
        return "rejected: it explains no gap at its own sleeper, where a local defect away from the rail sensor shows"
    # one local defect explains a local gap: a sleeper-by-sleeper gap left at as many
    # sleepers beyond its reach (every rail joint, say) is something the ring has
    # throughout - at the sensor's sleeper too (10 s, every joint softened: a rail dip at
    # the sensor "explained" its bands with the joints' gaps left all round)
    alike = okB & sleeper_cells & ~near & (np.abs(z_after) > z_gap)
    if int(np.sum(alike)) >= max(2, sig_here):
        return f"rejected: the same kind of gap stays at {int(np.sum(alike))} sleeper cells elsewhere on the ring - not one local defect"
    return None


def _verdict(share: float, residual: float, where: str) -> str:
    """The rule's verdict from the share of the held-out gap removed and the share of it
    left significant (``where``: the gap it was judged on, for the rejection's text)."""
    if share >= ACCEPT_SHARE and residual <= ACCEPT_RESIDUAL:
        return "explains"
    if share >= PARTIAL_SHARE:
        return "partly explains"
    return f"rejected: it removes {100 * share:.0f} % of the held-out gap {where} (needs {100 * PARTIAL_SHARE:.0f} %)"


def _left_out(findings: Sequence[Any]) -> str:
    """The statement's tail naming the channels a sensor fault kept out of the fit."""
    bad = [f for f in findings if f.kind in SENSOR_FAULTS]
    if not bad:
        return ""
    return " (in the sound channels; left out, a sensor fault found by the checks: " + \
        "; ".join(f"{f.channel} ({f.kind})" for f in bad) + ")"


def statement(selected: list[Candidate], unexplained: list[str], where: list[str]) -> str:
    """The diagnosis in one sentence, by the acceptance rule."""
    ok = [c for c in selected if c.verdict in ("explains", "partly explains")]
    if not where:
        return "no significant gap"
    if not ok:
        return "unexplained: " + "; ".join(where[:6]) + (" ..." if len(where) > 6 else "")
    full = [c.name for c in ok if c.verdict == "explains"]
    part = [c.name for c in ok if c.verdict == "partly explains"]
    head = []
    if full:
        head.append("explained by " + " and ".join(full))
    if part:
        head.append("partly explained by " + " and ".join(part))
    text = ", ".join(head)
    if unexplained or part:
        text += "; the rest unexplained" + (": " + "; ".join(unexplained[:6]) + (" ..." if len(unexplained) > 6 else "")
                                             if unexplained else "")
    return text


def diagnose(measured: Record, cfg: RigConfig, effect_names: Sequence[str] | None = None, n_seeds: int = 3,
             workers: int = 2, executor: Any = None, progress: Callable[[str], None] | None = None,  # noqa: ANN401
             verify: bool = True, session: GapSession | None = None, baseline: str | None = None) -> Diagnosis:
    """Diagnose ``measured`` against the twin of ``cfg`` with the named library effects
    (default: every candidate of the baseline). ``baseline``: "twin" (the configured
    twin, as ``vtrack run`` streams it; the default) or "published-model" (see
    :func:`twin.gap.twin_run.instrument_blocks`); a session brings its own."""
    from solver_bridge.effect_run import run_physics
    from twin.gap.twin_run import instrument_record
    from solver_bridge.effects import apply_effects

    t_all = time.perf_counter()
    say = progress or (lambda _m: None)
    if session is not None and baseline is not None and baseline != session.baseline:
        raise ValueError(f"baseline {baseline!r} differs from the session's {session.baseline!r}")
    view = session.baseline if session is not None else check_baseline(baseline or BASELINE_TWIN)
    names = list(effect_names) if effect_names is not None else candidates(view)
    for n in names:
        if n not in LIBRARY:
            raise GapInputError(f"--effects: {n!r} is not in the library ({', '.join(LIBRARY)})")
        if n not in candidates(view):
            raise GapInputError(f"--effects: {n}: {LIBRARY[n].modelled_by_twin}, so it is no candidate against the "
                                f"configured twin (it is one with --baseline {BASELINE_PUBLISHED})")
    # effects the configuration already switches on are part of the twin, not candidates
    names = [n for n in names if n not in cfg.effects]
    check_condition(measured, cfg, measured.path or "measured recording")
    from twin.gap.checks import data_findings

    findings = data_findings(measured, cfg)
    for f in findings:
        say(f"check: {f.message}")
    if any(f.blocks_fitting for f in findings):
        names = []  # the twin would run at another condition than the data's: report that, fit nothing
    circ, n_sl = cfg.track.layout.circumference_m, cfg.track.layout.n_sleepers
    meas = features_of(measured, cfg)
    D = measured.duration_s
    Ds = min(D, SURROGATE_S)
    sess = session or GapSession(cfg, workers, executor, view)
    runs = sess.runs
    n_runs0 = runs.n_runs
    timing: dict[str, float] = {}
    try:
        # baseline seeds (seed 0 in this process: its physics feeds the sensor effects)
        t0 = time.perf_counter()
        keys = [runs.submit({}, D, s) for s in range(1, n_seeds)]
        base_in = cfg.rolling_inputs()
        base_in = dataclasses.replace(base_in, roughness=dataclasses.replace(base_in.roughness, seed=0))
        ch0 = apply_effects(base_in, cfg.effects)
        # physics effect responses: submitted now, so the pool works while this process does seed 0
        phys_keys: dict[str, list[tuple[dict[str, float], str]]] = {}
        for n in names:
            e = LIBRARY[n]
            if e.kind != "physics" or e.local:
                continue
            if n == "ring_out_of_round":
                hi = e.parameters[0].hi
                pts = [{"amplitude_mrad": hi, "phase_rad": ph} for ph in RING_PHASES]
            else:
                pts = [{e.parameters[0].name: v} for v in _knots(e)]
            phys_keys[n] = [(p, runs.submit({n: p}, Ds, 0)) for p in pts]
        if D not in sess.base:
            phys0 = run_physics(ch0, D)
            rec0 = instrument_record(cfg, ch0, phys0, 1000, baseline=view)
            sess.base[D] = (phys0, features_of(rec0, cfg), rec0)
        phys0, f0_seg, rec0 = sess.base[D]
        base_feats = [f0_seg] + [runs.result(k) for k in keys]
        timing["baseline_s"] = time.perf_counter() - t0
        say(f"baseline: {n_seeds} seeds x {D:.1f} s")
        layout = Layout(meas.channels, meas.ring_channels, n_sl)
        if base_feats[0].channels != meas.channels:
            missing = sorted(set(base_feats[0].channels) - set(meas.channels))
            raise GapInputError(f"{measured.path or 'measured recording'}: channels missing: {', '.join(missing) or '?'}")
        A, B = _halves(meas.n_segments)
        if any(b.n_segments != meas.n_segments for b in base_feats):
            raise GapInputError(f"{measured.path or 'measured recording'}: twin and measurement cut into different "
                                "segment counts")
        # the twin over the same segments as each half: same start, same speed, so the same
        # stretches of the ring (a half covers the ring unevenly; its twin covers it alike)
        grp = layout.groups()
        floor = np.array([FLOOR["bands"], FLOOR["ring"], FLOOR["sleeper"]])[grp]

        def twin_stats(idx, wheel=None):  # noqa: ANN001, ANN202
            F = np.stack([layout.flat(b.combine(idx, wheel)) for b in base_feats])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a feature no seed reached is NaN, and stays out
                return np.nanmean(F, axis=0), _pooled_var(layout, np.nanvar(F, axis=0, ddof=1), n_seeds - 1) * (1 + 1 / n_seeds)

        mu, _v = twin_stats(None)
        muA, varA = twin_stats(A, 1)
        muB, varB = twin_stats(B, 2)

        def half(idx, var_seed, wheel):  # noqa: ANN001, ANN202
            f = layout.flat(meas.combine(idx, wheel))
            sp = meas.segment_spread(idx)
            v = np.concatenate([np.ravel(sp["bands"]) ** 2, np.ravel(sp["ring"]) ** 2, np.zeros(N_SLEEPER_BANDS * n_sl)])
            sig = np.sqrt(var_seed + np.nan_to_num(v) + floor**2)
            return f, sig

        yA, sA = half(A, varA, 1)  # fit: even segments, and wheel 1's sleeper passes
        yB, sB = half(B, varB, 2)  # held out: odd segments, and wheel 2's
        gA, gB = yA - muA, yB - muB
        okA, okB = np.isfinite(gA) & np.isfinite(sA), np.isfinite(gB) & np.isfinite(sB)
        faulty = faulty_cells(layout, findings)
        if faulty.any():
            okA, okB = okA & ~faulty, okB & ~faulty
            say(f"checks: {int(faulty.sum())} feature cells of the faulty channels left out of the fit")
        zA = np.where(okA, gA / sA, 0.0)
        zB = np.where(okB, gB / sB, 0.0)
        y_all = layout.flat(meas.combine())
        base0 = layout.flat(f0_seg.combine())
        # the baseline the 4 s response runs are measured against: the features of the seed-0
        # record's first Ds, computed on that head alone - not the first segments of the whole
        # record's features, whose rail pass-by windows, band-passed sleeper forces and edge
        # weights run on past Ds (a pass-by the short run cuts off counted in one and not the
        # other: a missing clip at sleeper 54 then 'moved' the rail sensor at 75)
        base0_s = base0 if Ds >= D else layout.flat(features_of(rec0.head(Ds), cfg).combine())

        # responses ---------------------------------------------------------------------
        t1 = time.perf_counter()
        responses: dict[str, Response] = {}
        local = [n for n in names if LIBRARY[n].local]
        for n in names:
            e = LIBRARY[n]
            if e.kind == "sensor":
                p = e.parameters[0]
                vals = np.linspace(p.lo, p.hi, 16)
                d = []
                for v in vals:
                    chv = apply_effects(base_in, {**cfg.effects, n: {p.name: float(v)}})
                    r = instrument_record(cfg, chv, phys0, 1000, baseline=view)
                    d.append(layout.flat(features_of(r, cfg).combine()) - base0)
                xs = np.linspace(p.lo, p.hi, GRID)
                responses[n] = Response(e, [{p.name: float(x)} for x in xs], _interp_delta(list(vals), d, xs))
        for n, pk in phys_keys.items():
            e = LIBRARY[n]
            deltas = [layout.flat(runs.result(k).combine()) - base0_s for _p, k in pk]
            if n == "ring_out_of_round":
                responses[n] = _ring_response(e, layout, base0_s, [d + base0_s for d in deltas])
            else:
                p = e.parameters[0]
                off = e.off_value(base_in)  # the response is zero there: a fourth knot for free
                if off is not None and ((_log_scale(e) and off <= 0) or min(abs(off - k) for k in _knots(e)) < 1e-12):
                    off = None  # no knot in log(0), nor a second one at a knot
                xk = ([off] if off is not None else []) + _knots(e)
                dk = ([np.zeros_like(deltas[0])] if off is not None else []) + deltas
                xs = _fit_grid(e)
                responses[n] = Response(e, [{p.name: float(x)} for x in xs],
                                        _interp_delta(xk, dk, xs, log=_log_scale(e)))
        nB = int(np.sum(okB))
        # local effects are sited on the fit half's gap that is left once the effects acting
        # everywhere are fitted: more roughness or a heavier guiding block lifts every
        # sleeper's pass features and buries a lost pad's or a clip's local rise (10 s,
        # roughness +3.2 dB with a pad lost at sleeper 43: sited at 52 on the whole gap)
        sited_after, zA_local = local_gap(responses, gA, sA, okA, gB, sB, okB, nB)
        local_keys = {n: _submit_local(LIBRARY[n], layout, zA_local, cfg, runs, Ds) for n in local}
        for n in local:
            responses[n] = _local_response(LIBRARY[n], layout, runs, base0_s, *local_keys[n])
        timing["responses_s"] = time.perf_counter() - t1
        say(f"responses: {len(responses)} effects" + (f" (local ones sited after {', '.join(sited_after)})"
                                                      if sited_after and local else ""))

        # selection -------------------------------------------------------------------
        t2 = time.perf_counter()
        selected, ranking, _d = _select(responses, gA, sA, okA, gB, sB, okB, nB)
        timing["selection_s"] = time.perf_counter() - t2

        # verification: the twin re-run with the selected effects -----------------------
        t3 = time.perf_counter()
        sig_mask = okB & (np.abs(zB) > Z_SIGNIFICANT)

        def deltas_of(sel):  # noqa: ANN001, ANN202
            return [responses[c.name].at(c.params) for c in sel]

        def verify_set(sel):  # noqa: ANN001, ANN202
            """(z_after held out, gap after, twin after, its record) with ``sel`` applied."""
            if not sel:
                return None, None, None, None
            if not verify:
                dsum = np.nan_to_num(np.sum(deltas_of(sel), axis=0))
                return np.where(okB, (yB - muB - dsum) / sB, 0.0), y_all - (mu + dsum), mu + dsum, None
            eff = {**cfg.effects, **{c.name: c.params for c in sel}}
            chv = apply_effects(base_in, eff)
            physv = run_physics(chv, D) if (chv.physics_changed or chv.inputs != base_in) else phys0
            recv = instrument_record(cfg, chv, physv, 1000, baseline=view)
            fv = features_of(recv, cfg)
            tw = mu + (layout.flat(fv.combine()) - base0)
            twB = muB + (layout.flat(fv.combine(B, 2)) - layout.flat(f0_seg.combine(B, 2)))
            return np.where(okB, (yB - twB) / sB, 0.0), y_all - tw, tw, recv

        z_after, gap_after, twin_after, rec_after = verify_set(selected)
        z_rep = report_threshold(int(np.sum(okB)))
        rejected: list[Candidate] = []
        n_verify = 1 if selected and verify else 0
        band_cells, ring_cells, sleeper_cells = grp == 0, grp == 1, grp == 2
        while selected:  # judge; drop the rejected and verify the rest again (each pass drops one at least)
            judge(selected, deltas_of(selected), zB, z_after, sB, okB, z_rep, band_cells=band_cells,
                  sensor_sleeper=int(cfg.track.layout.sensor_sleeper), n_sleepers=n_sl,
                  sleeper_cells=sleeper_cells, ring_cells=ring_cells)
            bad = [c for c in selected if c.verdict.startswith("rejected")]
            if not bad:
                break
            rejected += bad
            selected = [c for c in selected if not c.verdict.startswith("rejected")]
            say("rejected: " + "; ".join(f"{c.name} ({c.verdict[len('rejected: '):]})" for c in bad))
            z_after, gap_after, twin_after, rec_after = verify_set(selected)
            n_verify += 1 if selected and verify else 0
        shrink = None
        by_ch: dict[str, float] = {}
        if sig_mask.any():
            zb2 = np.sum(zB[sig_mask] ** 2)
            za = zB if z_after is None else z_after
            shrink = float(1.0 - np.sum(za[sig_mask] ** 2) / zb2)
            u_sig = layout.unflat(sig_mask.astype(float))
            u_b = layout.unflat(zB**2)
            u_a = layout.unflat(za**2)
            for i, chn in enumerate(layout.channels):
                m = u_sig["bands"][i] > 0
                if m.any():
                    by_ch[chn] = float(1.0 - u_a["bands"][i][m].sum() / u_b["bands"][i][m].sum())
        timing["verify_s"] = time.perf_counter() - t3
        za = zB if z_after is None else z_after
        unexplained = _describe_cells(layout, okB & (np.abs(za) > z_rep), za)
        where = _describe_cells(layout, okB & (np.abs(zB) > z_rep), zB)
        for c in selected:  # a gap no single cell shows, plain along an accepted effect's response
            if c.spread_z_after is not None and c.verdict in ("explains", "partly explains"):
                d = np.nan_to_num(responses[c.name].at(c.params))
                # the cells that carry most of the projection judge weighed (weight |d| / s at 0.5 sigma)
                fb = okB & _spread_cells(LIBRARY[c.name], band_cells, sleeper_cells, ring_cells) & \
                    (np.abs(d) >= 0.5 * np.where(okB, sB, np.inf))
                cells = _describe_cells(layout, fb, zB)
                where.append(f"a gap spread thinly over {len(cells)} range(s) ({'; '.join(cells[:3])}"
                             f"{' ...' if len(cells) > 3 else ''}): {c.spread_z:.1f} sigma along {c.name}'s response, "
                             f"no single cell beyond |z| {z_rep:.1f}")
        charac = _characteristic(cfg, measured, rec0, rec_after)
        timing["total_s"] = time.perf_counter() - t_all
        return Diagnosis(layout, selected, ranking, zB, z_after, y_all - mu, gap_after, shrink, by_ch, unexplained,
                         where, timing, runs.n_runs - n_runs0 + 1 + n_verify, y_all, mu,
                         twin_after, charac, okB, findings, view, rejected,
                         "no effect fitted: the data's operating condition is not the file's (see the checks)"
                         if any(f.blocks_fitting for f in findings) else statement(selected, unexplained, where)
                         + _left_out(findings),
                         z_rep, sited_after)
    finally:
        if session is None:
            sess.close()


def _select(responses: dict[str, Response], gA, sA, okA, gB, sB, okB, nB: int  # noqa: ANN001
            ) -> tuple[list[Candidate], list[Candidate], NDArray[np.float64]]:
    """Forward selection: the best-scoring effect on the gap left by those already
    chosen, while it scores ``MIN_SCORE`` (at most ``MAX_EFFECTS``). From the second
    round on a candidate is scored with the chosen effects fitted again beside it
    (:func:`_backfit`): its score is the held-out chi-square the whole set then gains
    over the chosen ones alone, less its penalty, and the chosen take the refitted
    parameters with it. Returns the selected, the first round's ranking and the sum of
    the selected responses."""
    selected: list[Candidate] = []
    chosen_delta = np.zeros_like(gA)
    ranking: list[Candidate] = []
    zB_of = lambda g: np.where(okB, g / np.where(okB, sB, 1.0), 0.0)  # noqa: E731
    for _round in range(MAX_EFFECTS):
        trials: list[tuple[Candidate, list[Candidate], NDArray[np.float64]]] = []
        chi_now = float(loss(zB_of(gB - chosen_delta)))
        for n, resp in responses.items():
            if any(c.name == n for c in selected):
                continue
            c = _fit(resp, gA - chosen_delta, sA, okA, gB - chosen_delta, sB, okB, nB)
            if not selected:
                trials.append((c, [c], np.nan_to_num(resp.at(c.params))))
                continue
            # scored with the chosen ones fitted again beside it: what the set gains by it
            sel, dsum = _backfit(responses, [*selected, c], gA, sA, okA, gB, sB, okB, nB)
            joint = float(chi_now - loss(zB_of(gB - dsum)) - sel[-1].penalty)
            trials.append((dataclasses.replace(sel[-1], score=joint), sel, dsum))
        trials.sort(key=lambda t: -t[0].score)
        if not ranking:
            ranking = [t[0] for t in trials]
        if not trials or trials[0][0].score < MIN_SCORE:
            break
        best, sel, chosen_delta = trials[0]
        selected = [*sel[:-1], best]
    return selected, ranking, chosen_delta


BACKFIT_SWEEPS = 4


def _backfit(responses: dict[str, Response], selected: list[Candidate], gA, sA, okA, gB, sB, okB,  # noqa: ANN001
             nB: int) -> tuple[list[Candidate], NDArray[np.float64]]:
    """Each selected effect fitted again on the gap the others leave, sweep by sweep
    until no parameter moves (at most ``BACKFIT_SWEEPS``): the first effect chosen was
    fitted to the whole gap, so where two responses overlap it took up part of the
    second's signature at a parameter off its own - a heavier guiding block or a wider
    fastening footprint beside a frequency-dependent damping then scored under
    ``MIN_SCORE`` on what was left, and the first kept its biased value. Returns the
    refitted candidates (their scores now each given the others) and their responses'
    sum."""
    def d(c: Candidate) -> NDArray[np.float64]:
        return np.nan_to_num(responses[c.name].at(c.params))

    sel = list(selected)
    if len(sel) < 2:
        return sel, sum((d(c) for c in sel), np.zeros_like(gA))
    for _sweep in range(BACKFIT_SWEEPS):
        moved = False
        for i, c in enumerate(sel):
            rest = sum((d(o) for j, o in enumerate(sel) if j != i), np.zeros_like(gA))
            new = _fit(responses[c.name], gA - rest, sA, okA, gB - rest, sB, okB, nB)
            moved |= new.params != c.params
            sel[i] = new
        if not moved:
            break
    return sel, sum((d(c) for c in sel), np.zeros_like(gA))


def local_gap(responses: dict[str, Response], gA, sA, okA, gB, sB, okB, nB: int  # noqa: ANN001
              ) -> tuple[list[str], NDArray[np.float64]]:
    """The fit half's gap (in sigmas) local effects are sited on: what is left after the
    forward selection over ``responses`` (the effects acting everywhere), and the names
    it took off (none: the gap as it is)."""
    pre, _r, d = _select(responses, gA, sA, okA, gB, sB, okB, nB)
    s = np.where(okA, sA, 1.0)
    return [c.name for c in pre], np.where(okA, (gA - d) / s, 0.0)


def _fit(resp: Response, gA, sA, okA, gB, sB, okB, nB: int) -> Candidate:  # noqa: ANN001
    """Least squares over the response grid on half A; chi-square drop on half B."""
    dA = np.where(okA, np.nan_to_num(resp.delta), 0.0)
    rA = np.where(okA, gA, 0.0)[None, :] - dA
    chiA = loss(rA / np.where(okA, sA, 1.0), axis=1)
    i = int(np.argmin(chiA))
    chiA0 = float(loss(np.where(okA, gA, 0.0) / np.where(okA, sA, 1.0)))
    zB0 = np.where(okB, gB / np.where(okB, sB, 1.0), 0.0)
    zB1 = np.where(okB, (gB - np.nan_to_num(resp.delta[i])) / np.where(okB, sB, 1.0), 0.0)
    chiB0, chiB1 = float(loss(zB0)), float(loss(zB1))
    # one penalty per fitted parameter; the missing clip's sleeper was searched on half A,
    # on half B it is one fixed choice (a candidate), so it counts once like the others
    k = len(resp.effect.parameters)
    pen = k * math.log(max(nB, 2))
    # uncertainty: the grid points within chi-square + (reduced chi-square) of the best
    dof = max(int(np.sum(okA)) - k, 1)
    tol = max(chiA[i] / dof, 1.0)
    inside = chiA <= chiA[i] + tol
    unc = {}
    for p in resp.effect.parameters:
        vals = np.array([g[p.name] for g, ok in zip(resp.grid, inside) if ok])
        unc[p.name] = float(0.5 * (vals.max() - vals.min())) if vals.size else float("nan")
    return Candidate(resp.effect.name, resp.effect.brief_item, dict(resp.grid[i]), unc, chiA0, float(chiA[i]),
                     chiB0, chiB1, pen, chiB0 - chiB1 - pen, resp.note)


LOCAL_CANDIDATES = 2  # sites of a local effect run, the strongest local gaps first
LOCAL_APART = 2  # sleepers between two of them at least (one local gap spans its site's neighbours)


def _submit_local(e: Effect, layout: Layout, zA, cfg: RigConfig, runs: Runs, Ds: float):  # noqa: ANN001, ANN202
    """Localise first (the sites whose sleeper-pass features leave the band in the fit
    half, and the rail sensor's sleeper), then submit runs of the effect at those sites:
    at its second parameter's knots where it has one (a dip's depth), else as it is (a
    clip or a pad lost)."""
    u = layout.unflat(np.abs(zA))
    zs = np.nan_to_num(u["sleeper"]).reshape(N_SLEEPER_BANDS, -1).sum(axis=0)
    n = zs.size
    local = zs + 0.5 * (np.roll(zs, 1) + np.roll(zs, -1))
    sites = np.array(e.site_choices(cfg.track.layout)) - 1
    if e.parameters[0].sites == "clipped":
        # clipped sleepers are a few apart: the strongest local gap within one sleeper of one
        score = np.array([max(local[(c + d) % n] for d in (-1, 0, 1)) for c in sites])
    elif e.shows_at is not None:
        score = sum(w * zs[(sites + d) % n] for d, w in e.shows_at)
    else:
        score = local[sites]
    # the strongest sites, each at least LOCAL_APART sleepers from the ones before it: the
    # neighbours of one strong local gap would otherwise take every place (10 s, a clip
    # missing at 81 and a pad lost at 60: the pad tried at 81's neighbours, its own gap
    # at 59-60 left "unexplained")
    cand: list[int] = []
    for i in np.argsort(-score, kind="stable"):
        site = int(sites[i])
        if all(ring_distance(site + 1, c, n) > LOCAL_APART for c in cand):
            cand.append(site + 1)
        if len(cand) == LOCAL_CANDIDATES:
            break
    if e.parameters[0].sites == "sleepers" and len(e.parameters) == 1:
        # a hanging sleeper's lateral line peaks at or next to its own sleeper, and a run one
        # sleeper off does not fit it (10 s, a pad lost at 60: its gap's peak at 59, the pad
        # run there scored 2.6): each site's neighbours are run too
        cand = list(dict.fromkeys((c + d - 1) % n + 1 for c in cand for d in (0, -1, 1)))
    # and always the sleeper the rail sensor sits on: its pass-by windows see a local cause
    # there directly, where a short record's sleeper-by-sleeper force may not (10 s, a lost
    # pad at sleeper 75: sited at 53 and "partly explained" by another effect without it;
    # found at 75 with it, held-out score 226)
    sensor = int(cfg.track.layout.sensor_sleeper)
    if sensor - 1 in sites and sensor not in cand:
        cand.append(sensor)
    sp = e.parameters[0].name
    extra = e.parameters[1:]
    keys = []
    for site in cand:
        if extra:
            q = extra[0]
            for v in _knots(e, q)[1:]:
                th = {sp: float(site), q.name: v}
                keys.append((th, runs.submit({e.name: th}, Ds, 0)))
        else:
            keys.append(({sp: float(site)}, runs.submit({e.name: {sp: float(site)}}, Ds, 0)))
    return cand, keys


def _local_response(e: Effect, layout: Layout, runs: Runs, base0_s, cand: list[int],  # noqa: ANN001
                    keys: list) -> Response:  # noqa: ANN001
    sp = e.parameters[0].name
    grid, dl = [], []
    if len(e.parameters) == 1:
        for th, k in keys:
            grid.append(dict(th))
            dl.append(layout.flat(runs.result(k).combine()) - base0_s)
    else:
        q = e.parameters[1]
        xs = np.linspace(q.lo, q.hi, GRID // 4 + 1)
        for site in cand:
            mine = [(th, k) for th, k in keys if th[sp] == site]
            xk = [q.off if q.off is not None else q.lo] + [th[q.name] for th, _k in mine]
            dk = [np.zeros_like(base0_s)] + [layout.flat(runs.result(k).combine()) - base0_s for _th, k in mine]
            for x, d in zip(xs, _interp_delta(xk, dk, xs)):
                grid.append({sp: float(site), q.name: float(x)})
                dl.append(d)
    return Response(e, grid, np.stack(dl),
                    f"sites from the local gap and the rail sensor's sleeper: sleepers {', '.join(map(str, cand))}")


def _characteristic(cfg: RigConfig, measured: Record, twin: Record, after: Record | None) -> list[dict[str, Any]]:
    """The gap in the bands the model's own physics defines (P2, sleeper passing, axle and
    wheel modes), per channel: measured - twin (dB), its spread over quarters of the
    measured record, and the same after the selected effects."""
    from twin.gap.features import band_levels_in, characteristic_bands

    lay = cfg.track.layout
    span = float(np.mean(lay.spans_m()))
    note = ""
    p2_hz: float | None
    try:
        p2_hz = _p2_hz(cfg)
    except Exception as exc:  # noqa: BLE001 (a report extra must not fail the diagnosis: the row says why)
        p2_hz, note = None, f"P2 not computed: {type(exc).__name__}: {exc}"
    bands = characteristic_bands(cfg.wheel, cfg.condition.speed_m_per_s, span, p2_hz)
    m = band_levels_in(measured, bands)
    t = band_levels_in(twin, bands)
    a = band_levels_in(after, bands) if after is not None else None
    out = []
    for j, (name, lo, hi) in enumerate(bands):
        row: dict[str, Any] = {"band": name, "f_lo_hz": round(lo, 1), "f_hi_hz": round(hi, 1), "channels": {}}
        for c in m:
            if c not in t:
                continue
            sd = float(np.std(m[c][:, j], ddof=1) / np.sqrt(m[c].shape[0]))
            g = float(m[c][:, j].mean() - t[c][:, j].mean())
            e = {"gap_db": round(g, 2), "se_db": round(sd, 2)}
            if a is not None and c in a:
                e["gap_after_db"] = round(float(m[c][:, j].mean() - a[c][:, j].mean()), 2)
            row["channels"][c] = e
        out.append(row)
    if note:
        out.insert(0, {"band": "P2", "f_lo_hz": None, "f_hi_hz": None, "channels": {}, "error": note})
    return out


def _p2_hz(cfg: RigConfig) -> float:
    """The model's P2 resonance (unsprung mass on contact and track stiffness), cached."""
    # everything the rolling run's P2 depends on: the effects too (a heavier guiding block lowers it)
    key = ("p2", repr(cfg.wheel), repr(cfg.condition), repr(cfg.track), repr(cfg.contact), repr(sorted(cfg.effects.items())))
    if key not in _P2:
        from twin.gap.twin_run import rolling_run

        _P2[key] = rolling_run(cfg, 0.01).p2_resonance_hz()
    return _P2[key]


_P2: dict[tuple[str, ...], float] = {}
