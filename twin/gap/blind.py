"""The blind check of the diagnosis (``vtrack gap-bench``).

Each case is one of: a recording of the twin itself (none: the recording ``vtrack run
--record`` makes), the twin with one library effect or a combination of two or three on
(parameters drawn in their prior ranges), or a case outside the library, written here
without the library's code (rail joints in another condition, the data at another
preload or speed than the file states, a wrong channel gain, mains hum, swapped axes,
and the rail sensor's mounting resonance). The "measured" recording goes through the
whole instrument chain with its noise, is written as an MCAP rig recording that names
no effect, read back and diagnosed with everything withheld. A library case is right
when every effect in it is selected and none extra, a local one within
``SITE_TOLERANCE`` sleepers of its site; a none or outside case when no effect is
selected (a finding is fine). Shares: ``NONE_SHARE``, ``OUTSIDE_SHARE``,
``COMBINED_SHARE``; every candidate alone as often as the others.

A library case also says whether its effects left anything to find (:func:`detectability`):
the same case is recorded again with the effects off (same roughness, same noise), and
the difference of the two held-out gaps is the planted effects' own signature in the
diagnosis's sigmas. Where no cell of it reaches the report's threshold and neither does
its length (the best a matched filter along the true response could do), the data hold
no gap the diagnosis may name: the case is "below detection", and the right answer is
no effect, or the true one - never another. A combination is recorded once more per
effect with only that one off: its signature beside the others (a heavier guiding block
can leave a lost pad nothing to show); the combination is detectable when each of its
effects is, and below detection the right answer holds every detectable effect and no
effect that is not in the data. The scores are given over all library cases and over
the detectable ones, with the count below detection per effect.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from twin.config import RigConfig
from solver_bridge.effects import BASELINE_TWIN, LIBRARY, OUTSIDE, candidates, effect, ring_distance

NONE = "none"
OUTSIDE_KIND = "outside"
LIBRARY_KIND = "library"

# what a bench of n cases holds: none cases (recordings of the twin itself), outside
# cases (at least a quarter, every kind below in turn), library cases (the rest; at
# least a third of them combinations of two or three effects)
NONE_SHARE = 0.15
OUTSIDE_SHARE = 0.25
COMBINED_SHARE = 0.35


# a local effect counts as found within this many sleepers of its site (a rail dip's
# response starts at the next sleeper, a lost pad's neighbours share its rise)
SITE_TOLERANCE = 1


def is_right(truth: dict[str, dict[str, float]], fitted: dict[str, dict[str, float]], n_sleepers: int) -> bool:
    """Every effect of the case selected and none extra (an empty truth: none at all), a
    local one within ``SITE_TOLERANCE`` sleepers of its own site."""
    if sorted(fitted) != sorted(truth):
        return False
    for n, th in fitted.items():
        if LIBRARY[n].local:
            site = LIBRARY[n].parameters[0].name
            if ring_distance(th[site], truth[n][site], n_sleepers) > SITE_TOLERANCE:
                return False
    return True


def _joint_condition(cfg: RigConfig, th: dict[str, float]) -> RigConfig:
    """Rail joints in another condition than the twin's: every joint's shear and bending
    stiffness scaled (worn fishplates soften them, new tight ones stiffen them)."""
    import dataclasses

    j = cfg.track.joints
    f = th["stiffness_factor"]
    joints = dataclasses.replace(j, shear_vertical_n_per_m=j.shear_vertical_n_per_m * f,
                                 shear_lateral_n_per_m=j.shear_lateral_n_per_m * f,
                                 bending_vertical_nm_per_rad=j.bending_vertical_nm_per_rad * f,
                                 bending_lateral_nm_per_rad=j.bending_lateral_nm_per_rad * f)
    return dataclasses.replace(cfg, track=dataclasses.replace(cfg.track, joints=joints))


def _condition(cfg: RigConfig, **scale: float) -> RigConfig:
    import dataclasses

    c = cfg.condition
    return dataclasses.replace(cfg, condition=dataclasses.replace(c, **{k: getattr(c, k) * v for k, v in scale.items()}))


def _dynamometer(blocks: list[Any], th: dict[str, float]) -> Any:
    """The block of the dynamometer of wheel ``th["wheel"]`` (columns X, Y, Z)."""
    return next(b for b in blocks if b.instrument == f"wheel{int(th['wheel'])}/dynamometer")


def _post_gain(blocks: list[Any], th: dict[str, float], rng: np.random.Generator) -> None:
    """One channel's calibration off (a wrong sensitivity typed into the DAQ)."""
    b = _dynamometer(blocks, th)
    b.values = b.values.copy()
    b.values[:, 2] *= th["gain"]  # Z: the static load shows it


def _post_mains(blocks: list[Any], th: dict[str, float], rng: np.random.Generator) -> None:
    """Mains hum on the accelerometers (a ground loop): 50 Hz and its odd harmonics."""
    for b in blocks:
        if b.instrument.endswith("/axlebox") or b.instrument.startswith("track/"):
            t = b.t_s[:, None]
            hum = sum(th["amplitude_m_s2"] / h * np.sin(2 * np.pi * 50.0 * h * t + rng.uniform(0, 2 * np.pi, (1, b.values.shape[1])))
                      for h in (1, 3, 5))
            b.values = b.values + hum


def _post_swap(blocks: list[Any], th: dict[str, float], rng: np.random.Generator) -> None:
    """Two dynamometer axes swapped in the wiring (Y and Z of one wheel)."""
    b = _dynamometer(blocks, th)
    v = b.values.copy()
    v[:, [1, 2]] = v[:, [2, 1]]
    b.values = v


# Outside cases, each written here from the rig's own configuration or as a change of the
# recorded file - none through the library's code: kind -> (parameter ranges, the config
# the data is made with, a change of the recorded blocks)
OUTSIDE_CASES: dict[str, tuple[dict[str, tuple[float, float]], Any, Any]] = {
    "joint_condition": ({"stiffness_factor": (0.05, 0.3)}, _joint_condition, None),
    "preload_mismatch": ({"preload_factor": (0.88, 0.95)}, lambda c, th: _condition(c, preload_n=th["preload_factor"]), None),
    "speed_mismatch": ({"speed_factor": (0.93, 0.97)}, lambda c, th: _condition(c, speed_m_per_s=th["speed_factor"]), None),
    "gain_fault": ({"gain": (1.05, 1.2), "wheel": (1, 2)}, None, _post_gain),
    "mains_hum": ({"amplitude_m_s2": (0.05, 0.3)}, None, _post_mains),
    "swapped_axes": ({"wheel": (1, 2)}, None, _post_swap),
    "rail_sensor_mount_resonance": ({"frequency_hz": (4000.0, 8000.0)}, None, None),  # the library's OUTSIDE effect
}
_DISCRETE = {"wheel"}


def _draw(rng: np.random.Generator, ranges: dict[str, tuple[float, float]]) -> dict[str, float]:
    return {k: float(rng.integers(int(lo), int(hi) + 1)) if k in _DISCRETE else float(rng.uniform(lo, hi))
            for k, (lo, hi) in ranges.items()}


def _effect_params(rng: np.random.Generator, name: str, cfg: RigConfig) -> dict[str, float]:
    e = effect(name)
    out = {}
    for p in e.parameters:
        out[p.name] = float(rng.choice(e.site_choices(cfg.track.layout))) if p.discrete else float(rng.uniform(p.lo, p.hi))
    return out


def draw_cases(n: int, seed: int, cfg: RigConfig, baseline: str = BASELINE_TWIN) -> list[dict[str, Any]]:
    """The bench's cases: ``truth`` is the sorted list of library effects in the data
    (empty for none and outside cases), ``kind`` none / outside / library."""
    rng = np.random.default_rng(seed)
    lib = candidates(baseline)
    n_none = max(1, int(round(NONE_SHARE * n))) if n else 0  # a one-case bench is a recording of the twin
    n_out = int(np.ceil(OUTSIDE_SHARE * n)) if n >= 4 else 0
    n_lib = max(n - n_none - n_out, 0)
    n_comb = int(np.ceil(COMBINED_SHARE * n_lib)) if n_lib >= 3 else 0
    kinds = [NONE] * n_none + [OUTSIDE_KIND] * n_out + ["single"] * (n_lib - n_comb) + ["combined"] * n_comb
    kinds = kinds[:n]
    rng.shuffle(kinds)
    singles = [lib[i % len(lib)] for i in range(kinds.count("single"))]
    rng.shuffle(singles)
    outs = [list(OUTSIDE_CASES)[i % len(OUTSIDE_CASES)] for i in range(kinds.count(OUTSIDE_KIND))]
    rng.shuffle(outs)
    cases = []
    for i, kind in enumerate(kinds):
        case: dict[str, Any] = {"case": i, "roughness_seed": int(100 + rng.integers(0, 10**6)),
                                "noise_seed": int(5000 + i), "effects": {}, "outside": None}
        if kind == NONE:
            case.update(kind=NONE, truth=[])
        elif kind == OUTSIDE_KIND:
            o = outs.pop()
            case.update(kind=OUTSIDE_KIND, truth=[], outside={"kind": o, "params": _draw(rng, OUTSIDE_CASES[o][0])})
        else:
            names = [singles.pop()] if kind == "single" else \
                [str(x) for x in rng.choice(lib, size=int(rng.integers(2, 4)), replace=False)]
            case.update(kind=LIBRARY_KIND, truth=sorted(names),
                        effects={nm: _effect_params(rng, nm, cfg) for nm in names})
        cases.append(case)
    return cases


def make_measured(cfg: RigConfig, case: dict[str, Any], duration_s: float, path: Path,
                  baseline: str = BASELINE_TWIN) -> None:
    """The case's "measured" recording, written as a rig recording marked measured: no
    effect or outside kind is in the file, and its condition is the one ``cfg`` states.
    None cases are the recording ``vtrack run --record`` makes of the twin (the same
    blocks, :func:`twin.simulated_recording.record_simulation`); library cases the twin
    with their effects on; outside cases the rig's configuration changed or the recorded
    file changed (``OUTSIDE_CASES``). ``case`` may also name one effect the old way,
    ``effect`` and ``params``."""
    import dataclasses

    from recordings.block_schema import encode
    from recordings.mcap_file import RecordingWriter, channel_metadata, run_metadata
    from solver_bridge.effects import apply_effects
    from solver_bridge.effect_run import run_physics
    from twin.gap.twin_run import instrument_blocks

    effects = dict(case.get("effects") or ({case["effect"]: case["params"]} if case.get("effect") else {}))
    out = case.get("outside") or None
    data_cfg, post = cfg, None
    if out is not None:
        _ranges, make_cfg, post = OUTSIDE_CASES[out["kind"]]
        if make_cfg is not None:
            data_cfg = make_cfg(cfg, out["params"])
        if out["kind"] in OUTSIDE:
            effects[out["kind"]] = out["params"]
    data_cfg = dataclasses.replace(data_cfg, roughness=dataclasses.replace(data_cfg.roughness, seed=case["roughness_seed"]),
                                   daq=dataclasses.replace(data_cfg.daq, noise_seed=case["noise_seed"]))
    meta = {"vtrack.run": run_metadata(f"blind{case['case']}", cfg.rig_name, "measured", 0,
                                       duration_s=str(duration_s), condition=json.dumps(dataclasses.asdict(cfg.condition)))}
    if case.get("kind") == NONE and not effects:
        from recordings.mcap_file import Recording
        from twin.simulated_recording import record_simulation

        raw = path.with_name(path.name + ".run.mcap")
        record_simulation(data_cfg, duration_s, raw, f"blind{case['case']}")
        with Recording(raw) as r:
            blocks = list(r.blocks())
        raw.unlink()
    else:
        ch = apply_effects(data_cfg.rolling_inputs(), effects)
        blocks = instrument_blocks(data_cfg, ch, run_physics(ch, duration_s), case["noise_seed"], baseline)
    if post is not None:
        post(blocks, out["params"], np.random.default_rng(case["noise_seed"]))
    with RecordingWriter(path, meta) as w:
        for b in blocks:
            b.source = "measured"
            w.write(b.instrument, encode(b), int(round(b.t0_s * 1e9)), channel_metadata(b))


class CheckpointError(ValueError):
    """A bench's checkpoint file is not one this bench can go on from."""


def _bench_key(cfg: RigConfig, n_cases: int, seed: int, duration_s: float, baseline: str) -> dict[str, Any]:
    import dataclasses
    import hashlib

    conf = hashlib.sha256(json.dumps(dataclasses.asdict(cfg), sort_keys=True, default=str).encode()).hexdigest()[:16]
    return {"cases": n_cases, "seed": seed, "duration_s": duration_s, "baseline": baseline, "config_sha256": conf,
            "code_sha256": _code_hash()}


def _code_hash() -> str:
    """A digest of the twin's sources (physics, instruments, recordings, diagnosis): a
    bench goes on only with the code its first cases were diagnosed with."""
    import hashlib

    import recordings
    import sensors
    import solver_bridge
    import twin

    h = hashlib.sha256()
    for pkg in (solver_bridge, sensors, recordings, twin):
        root = Path(pkg.__file__).parent
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root.parent)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _resumed_rows(path: Path, key: dict[str, Any], cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of an unfinished bench written to ``path`` (its checkpoint), checked to be
    this bench's: the same cases, seed, duration, baseline and configuration."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a gap-bench checkpoint ({exc})") from None
    if not isinstance(old, dict) or old.get("bench") != key:
        raise CheckpointError(f"{path}: a checkpoint of another bench ({(old or {}).get('bench') if isinstance(old, dict) else '?'}"
                              f" , this one is {key}); give another --out")
    rows = old.get("rows", [])
    for r in rows:
        c = cases[r["case"]] if 0 <= r.get("case", -1) < len(cases) else None
        if c is None or any(r.get(k) != v for k, v in c.items()):
            raise CheckpointError(f"{path}: case {r.get('case')} is not this bench's case; give another --out")
    return rows


def run_blind_check(cfg: RigConfig, n_cases: int, seed: int, duration_s: float = 4.0, workers: int = 2,
                    progress: Callable[[str], None] | None = None, baseline: str = BASELINE_TWIN,
                    checkpoint: Path | None = None, resume: bool = False) -> dict[str, Any]:
    """Run the bench. With ``checkpoint`` every finished case is written there at once
    (an interrupted bench loses one case at most); with ``resume`` the cases already
    in it are kept and the bench goes on from the first one missing."""
    from twin.gap.diagnosis import GapSession, diagnose
    from twin.gap.record import load_record

    say = progress or (lambda _m: None)
    cases = draw_cases(n_cases, seed, cfg, baseline)
    key = _bench_key(cfg, n_cases, seed, duration_s, baseline)
    rows: list[dict[str, Any]] = []
    if resume and checkpoint is not None and checkpoint.exists():
        rows = _resumed_rows(checkpoint, key, cases)
        say(f"resumed: {len(rows)} of {len(cases)} cases from {checkpoint}")
    elif checkpoint is not None and checkpoint.exists():
        try:
            old = json.loads(checkpoint.read_text())
        except (OSError, ValueError):
            old = None
        if isinstance(old, dict) and old.get("finished") is False:
            raise CheckpointError(f"{checkpoint}: holds an unfinished bench ({len(old.get('rows', []))} cases done): "
                                  "--resume to go on from it, or give another --out")
    done = {r["case"] for r in rows}
    wall_before = sum(float(r.get("wall_s", 0.0)) for r in rows)
    sess = GapSession(cfg, workers, baseline=baseline)
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="vtrack-blind-") as tmp:
            for case in cases:
                if case["case"] in done:
                    continue
                t = time.perf_counter()
                path = Path(tmp) / f"case{case['case']}.mcap"
                head = f"case {case['case'] + 1}/{len(cases)}"
                say(f"{head}: recording the measured data ({duration_s:g} s)")
                make_measured(cfg, case, duration_s, path, baseline)
                rec = load_record(path)
                d = diagnose(rec, cfg, session=sess, progress=lambda m, h=head: say(f"{h}: {m}"))
                sel = sorted(c.name for c in d.selected)
                truth = case["truth"]
                row = {**case, "selected": sel, "predicted": ", ".join(sel) or NONE,
                       "verdicts": {c.name: c.verdict for c in d.selected + d.rejected}, "statement": d.statement,
                       "fitted": {c.name: c.params for c in d.selected}, "findings": [f.kind for f in d.findings],
                       "held_out_shrinkage": d.shrinkage_held, "wall_s": time.perf_counter() - t,
                       "unexplained": d.unexplained[:6]}
                if case["kind"] == LIBRARY_KIND:
                    # the same recording with each effect off (and, for a combination, all of
                    # them): what each effect itself left beside the others
                    def without(off: tuple[str, ...], case=case, head=head, tmp=tmp):  # noqa: ANN001, ANN202
                        qpath = Path(tmp) / f"case{case['case']}_without.mcap"
                        say(f"{head}: recording it again without {', '.join(off)} (detectability)")
                        make_measured(cfg, {**case, "effects": {k: v for k, v in case["effects"].items()
                                                                if k not in off}}, duration_s, qpath, baseline)
                        d0 = diagnose(load_record(qpath), cfg, effect_names=[], session=sess)
                        qpath.unlink()
                        return d0

                    row.update(case_detectability(d, without, truth))
                # right: every effect in the data found and none extra (none / outside: none at all),
                # a local one at its own sleeper (within SITE_TOLERANCE)
                row["correct"] = is_right(case["effects"], row["fitted"], cfg.track.layout.n_sleepers)
                if row["correct"] and truth:
                    errs = {}
                    for c in d.selected:
                        for p in LIBRARY[c.name].parameters:
                            a, b = case["effects"][c.name][p.name], c.params[p.name]
                            if p.name == "phase_rad":
                                errs[f"{c.name}.{p.name}"] = abs((a - b + math.pi / 2) % math.pi - math.pi / 2) / math.pi
                            elif p.discrete:
                                errs[f"{c.name}.{p.name}"] = ring_distance(a, b, cfg.track.layout.n_sleepers)
                            else:
                                errs[f"{c.name}.{p.name}"] = abs(a - b) / (p.hi - p.lo)
                    row["param_error"] = errs
                rows.append(row)
                if checkpoint is not None:
                    _write_checkpoint(checkpoint, key, rows)
                label = ", ".join(truth) or (case["outside"]["kind"] + " (outside)" if case["outside"] else NONE)
                say(f"case {case['case'] + 1}/{len(cases)} {label} -> {row['predicted']} "
                    f"{'ok' if row['correct'] else 'WRONG'} - {d.statement} ({row['wall_s']:.0f} s)")
    finally:
        sess.close()
    rows.sort(key=lambda r: r["case"])
    return {**summarise(rows, seed, duration_s, wall_before + time.perf_counter() - t0, baseline), "bench": key}


def case_detectability(d: Any, without: Callable[[tuple[str, ...]], Any], truth: list[str]) -> dict[str, Any]:  # noqa: ANN401
    """The row's detectability fields: the signature of all the case's effects (its
    diagnosis ``d`` against ``without(truth)``, the same recording with them off) and,
    for a combination, of each effect beside the others (against ``without((name,))``).
    A combination is detectable when each of its effects is."""
    offs = [tuple(truth)] + ([(n,) for n in truth] if len(truth) > 1 else [])
    sig = {", ".join(off): detectability(d, without(off), all(LIBRARY[n].local for n in off)) for off in offs}
    cell, length = sig[", ".join(truth)]
    each = {n: bool(max(sig[n]) >= d.z_report) for n in truth}
    return {"signature_max_z": cell, "signature_length_z": length,
            "signature_each": {k: {"max_z": v[0], "length_z": v[1]} for k, v in sig.items()},
            "detectable_effects": [n for n in truth if each[n]], "detectable": all(each.values())}


def detectability(case_diag: Any, without_diag: Any, local: bool) -> tuple[float, float]:  # noqa: ANN401
    """(largest cell, length) of the planted effects' signature in the held-out half, in
    sigmas: the held-out gap of the case's diagnosis minus that of the same recording with
    the effects off (both :class:`twin.gap.diagnosis.Diagnosis`, over the cells both held
    out). The length is the matched filter's along the signature itself, over the band
    cells for local effects (where the diagnosis lets a spread gap of a local effect
    count) and over every cell otherwise."""
    ok = np.asarray(case_diag.held_ok, bool) & np.asarray(without_diag.held_ok, bool)
    zs = np.where(ok, np.asarray(case_diag.z_before_held) - np.asarray(without_diag.z_before_held), 0.0)
    spread = case_diag.layout.groups() == 0 if local else np.ones(zs.size, bool)
    return float(np.max(np.abs(zs))) if zs.size else 0.0, float(np.sqrt(np.sum(zs[spread] ** 2)))


def _write_checkpoint(path: Path, key: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    """The rows so far, written whole to a temporary file and renamed over ``path``: a
    kill mid-write leaves the last checkpoint, not half a file."""
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps({"bench": key, "finished": False, "rows": rows}, indent=1, default=str))
    tmp.replace(path)


def summarise(rows: list[dict[str, Any]], seed: int, duration_s: float, wall_s: float,
              baseline: str = BASELINE_TWIN) -> dict[str, Any]:
    """The bench's scores: all-effects-right over library cases (single and combined),
    per effect on its own, false attribution on none and outside cases (any effect
    selected), held-out shrinkage and parameter error when right."""
    labels = candidates(baseline) + [NONE]
    truths = candidates(baseline) + ["combined", NONE, OUTSIDE_KIND]
    conf = {t: {p: 0 for p in labels + ["several"]} for t in truths}
    for r in rows:
        t = r["truth"][0] if len(r["truth"]) == 1 else ("combined" if r["truth"] else r["kind"])
        p = r["selected"][0] if len(r["selected"]) == 1 else ("several" if r["selected"] else NONE)
        conf[t][p] += 1
    lib = [r for r in rows if r["kind"] == LIBRARY_KIND]
    single = {n: [r for r in lib if r["truth"] == [n]] for n in candidates(baseline)}
    neg = [r for r in rows if r["kind"] != LIBRARY_KIND]
    right = [r for r in lib if r["correct"]]
    # rows of a bench without the check (older files) count as detectable
    det = [r for r in lib if r.get("detectable", True)]
    below = [r for r in lib if not r.get("detectable", True)]
    shr = [r["held_out_shrinkage"] for r in right if r["held_out_shrinkage"] is not None]
    perr = [v for r in right for k, v in r.get("param_error", {}).items() if not k.endswith(".sleeper")]
    frac = lambda xs: sum(1 for r in xs if r["correct"]) / len(xs) if xs else None  # noqa: E731
    return {
        "cases": len(rows), "seed": seed, "duration_s": duration_s, "wall_s": wall_s, "baseline": baseline,
        "all_effects_right": frac(lib),
        "all_effects_right_combined": frac([r for r in lib if len(r["truth"]) > 1]),
        "per_effect_alone": {n: frac(v) for n, v in single.items()},
        "all_effects_right_detectable": frac(det),
        "per_effect_alone_detectable": {n: frac([r for r in v if r.get("detectable", True)]) for n, v in single.items()},
        "below_detection": {n: sum(1 for r in v if not r.get("detectable", True)) for n, v in single.items()},
        "below_detection_combined": sum(1 for r in below if len(r["truth"]) > 1),
        # below detection, an effect named that is not in the data (the true one is fine)
        "false_attribution_below_detection": (sum(1 for r in below if set(r["selected"]) - set(r["truth"])) / len(below))
        if below else None,
        # below detection: every effect that left a signature found, none that is not there
        "detectable_part_right_below_detection": (sum(1 for r in below if set(r.get("detectable_effects", []))
                                                      <= set(r["selected"]) <= set(r["truth"])) / len(below))
        if below else None,
        "false_attribution_rate": (sum(1 for r in neg if r["selected"]) / len(neg)) if neg else None,
        "false_attribution_by_kind": {k: sum(1 for r in neg if r["selected"] and
                                             (r["outside"] or {}).get("kind", NONE) == k)
                                      for k in [NONE, *OUTSIDE_CASES]},
        "median_heldout_shrinkage_when_right": float(np.median(shr)) if shr else None,
        "median_param_error_of_range": float(np.median(perr)) if perr else None,
        "local_site_error_sleepers": {n: [r["param_error"][f"{n}.sleeper"] for r in right
                                          if f"{n}.sleeper" in r.get("param_error", {})]
                                      for n in candidates(baseline) if LIBRARY[n].local},
        "confusion": conf, "rows": rows,
    }


def confusion_table(summary: dict[str, Any]) -> str:
    """The confusion matrix as a Markdown table (truth rows: each effect alone, the
    combinations, none, outside; predicted columns: one effect, several, none)."""
    labels = candidates(summary.get("baseline", BASELINE_TWIN)) + ["several", NONE]
    short = {n: n.split("_")[0][:6] + (str(LIBRARY[n].brief_item) if n in LIBRARY else "") for n in labels}
    head = "| truth \\ predicted | " + " | ".join(short[n] for n in labels) + " |"
    lines = [head, "|" + "---|" * (len(labels) + 1)]
    for t, row in summary["confusion"].items():
        if sum(row.values()) == 0:
            continue
        lines.append(f"| {t} | " + " | ".join(str(row[p]) if row[p] else "." for p in labels) + " |")
    return "\n".join(lines)
