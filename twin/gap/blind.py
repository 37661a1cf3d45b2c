"""The blind check of the diagnosis (``vtrack gap-bench``).

Each case draws an effect - one of the library's, none, or one deliberately outside the
library - a parameter in its prior range and a roughness seed, makes a "measured"
recording with the effect on (the whole instrument chain with its noise, written as an
MCAP rig recording and read back), and diagnoses it with the effect's identity and
parameter withheld. The cases are stratified: every library effect as often as the
others, then none and outside cases, shuffled by the seed.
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
from twin.gap.effects import BASELINE_TWIN, LIBRARY, OUTSIDE, candidates, effect

NONE = "none"


def draw_cases(n: int, seed: int, cfg: RigConfig, baseline: str = BASELINE_TWIN) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    kinds = candidates(baseline) + [NONE, "outside"]
    # the baseline's candidates + none + outside, repeated
    order = [kinds[i % len(kinds)] for i in range(n)]
    rng.shuffle(order)
    cases = []
    for i, kind in enumerate(order):
        case: dict[str, Any] = {"case": i, "roughness_seed": int(100 + rng.integers(0, 10**6)),
                                "noise_seed": int(5000 + i)}
        if kind == NONE:
            case.update(truth=NONE, effect=None, params={})
        else:
            name = kind if kind != "outside" else str(rng.choice(list(OUTSIDE)))
            e = effect(name)
            params = {}
            for p in e.parameters:
                if p.discrete:
                    params[p.name] = float(rng.choice(cfg.track.layout.clipped_sleepers))
                else:
                    params[p.name] = float(rng.uniform(p.lo, p.hi))
            case.update(truth=name if name in LIBRARY else "outside", effect=name, params=params)
        cases.append(case)
    return cases


def make_measured(cfg: RigConfig, case: dict[str, Any], duration_s: float, path: Path,
                  baseline: str = BASELINE_TWIN) -> None:
    """The case's "measured" recording: the twin with the effect on, written as a rig
    recording marked measured (the effect is not in the file)."""
    from recordings.block_schema import encode
    from recordings.mcap_file import RecordingWriter, channel_metadata, run_metadata
    from twin.gap.effects import apply_effects
    import dataclasses

    from twin.gap.twin_run import instrument_blocks, run_physics

    inputs = cfg.rolling_inputs()
    inputs = dataclasses.replace(inputs, roughness=dataclasses.replace(inputs.roughness, seed=case["roughness_seed"]))
    eff = {case["effect"]: case["params"]} if case["effect"] else {}
    ch = apply_effects(inputs, eff)
    phys = run_physics(cfg, ch, duration_s)
    blocks = instrument_blocks(cfg, ch, phys, case["noise_seed"], baseline)
    meta = {"vtrack.run": run_metadata(f"blind{case['case']}", cfg.rig_name, "measured", 0,
                                       duration_s=str(duration_s),
                                       condition=json.dumps(dataclasses.asdict(inputs.condition)))}
    with RecordingWriter(path, meta) as w:
        for b in blocks:
            b.source = "measured"
            w.write(b.instrument, encode(b), int(round(b.t0_s * 1e9)), channel_metadata(b))


def run_blind_check(cfg: RigConfig, n_cases: int, seed: int, duration_s: float = 4.0, workers: int = 2,
                    progress: Callable[[str], None] | None = None, baseline: str = BASELINE_TWIN) -> dict[str, Any]:
    from twin.gap.diagnosis import GapSession, diagnose
    from twin.gap.record import load_record

    say = progress or (lambda _m: None)
    cases = draw_cases(n_cases, seed, cfg, baseline)
    sess = GapSession(cfg, workers, baseline=baseline)
    rows = []
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="vtrack-blind-") as tmp:
            for case in cases:
                t = time.perf_counter()
                path = Path(tmp) / f"case{case['case']}.mcap"
                make_measured(cfg, case, duration_s, path, baseline)
                rec = load_record(path)
                d = diagnose(rec, cfg, session=sess)
                top = d.selected[0] if d.selected else None
                pred = top.name if top else NONE
                row = {**case, "predicted": pred, "selected": [c.name for c in d.selected],
                       "fitted": top.params if top else {}, "uncertainty": top.uncertainty if top else {},
                       "score": top.score if top else (d.ranking[0].score if d.ranking else None),
                       "runner_up": d.ranking[1].name if len(d.ranking) > 1 else None,
                       "held_out_shrinkage": d.shrinkage_held, "wall_s": time.perf_counter() - t,
                       "unexplained": d.unexplained[:6]}
                truth = case["truth"]
                row["correct"] = pred == (truth if truth in LIBRARY else NONE)
                if truth in LIBRARY and pred == truth:
                    e = LIBRARY[truth]
                    errs = {}
                    for p in e.parameters:
                        a, b = case["params"][p.name], top.params[p.name]  # type: ignore[union-attr]
                        if p.name == "phase_rad":
                            dd = abs((a - b + math.pi / 2) % math.pi - math.pi / 2)
                            errs[p.name] = dd / math.pi
                        elif p.discrete:
                            errs[p.name] = abs(a - b)
                        else:
                            errs[p.name] = abs(a - b) / (p.hi - p.lo)
                    row["param_error"] = errs
                rows.append(row)
                say(f"case {case['case']:2d} {truth:30s} -> {pred:30s} {'ok ' if row['correct'] else 'BAD'} "
                    f"shrink {row['held_out_shrinkage'] if row['held_out_shrinkage'] is not None else float('nan'):.2f} "
                    f"({row['wall_s']:.0f} s)")
    finally:
        sess.close()
    return summarise(rows, seed, duration_s, time.perf_counter() - t0, baseline)


def summarise(rows: list[dict[str, Any]], seed: int, duration_s: float, wall_s: float,
              baseline: str = BASELINE_TWIN) -> dict[str, Any]:
    labels = candidates(baseline) + [NONE]
    truths = candidates(baseline) + [NONE, "outside"]
    conf = {t: {p: 0 for p in labels} for t in truths}
    for r in rows:
        conf[r["truth"]][r["predicted"]] += 1
    lib = [r for r in rows if r["truth"] in LIBRARY]
    neg = [r for r in rows if r["truth"] not in LIBRARY]
    right = [r for r in lib if r["correct"]]
    shr = [r["held_out_shrinkage"] for r in right if r["held_out_shrinkage"] is not None]
    perr = [v for r in right for k, v in r.get("param_error", {}).items() if k != "sleeper"]
    return {
        "cases": len(rows), "seed": seed, "duration_s": duration_s, "wall_s": wall_s, "baseline": baseline,
        "top1_accuracy": len(right) / len(lib) if lib else None,
        "false_attribution_rate": sum(1 for r in neg if r["predicted"] != NONE) / len(neg) if neg else None,
        "median_heldout_shrinkage_when_right": float(np.median(shr)) if shr else None,
        "median_param_error_of_range": float(np.median(perr)) if perr else None,
        "missing_clip_sleeper_error": [r["param_error"]["sleeper"] for r in right if "sleeper" in r.get("param_error", {})],
        "confusion": conf, "rows": rows,
    }


def confusion_table(summary: dict[str, Any]) -> str:
    """The confusion matrix as a Markdown table (truth rows, predicted columns)."""
    labels = candidates(summary.get("baseline", BASELINE_TWIN)) + [NONE]
    short = {n: n.split("_")[0][:6] + (str(LIBRARY[n].brief_item) if n in LIBRARY else "") for n in labels}
    head = "| truth \\ predicted | " + " | ".join(short[n] for n in labels) + " |"
    lines = [head, "|" + "---|" * (len(labels) + 1)]
    for t, row in summary["confusion"].items():
        if sum(row.values()) == 0:
            continue
        lines.append(f"| {t} | " + " | ".join(str(row[p]) if row[p] else "." for p in labels) + " |")
    return "\n".join(lines)
