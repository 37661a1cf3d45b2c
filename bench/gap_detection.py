"""How large an effect the gap diagnosis finds in one recording (issue 19): each library
effect alone, at fractions of its prior range from its weakest end (the end nearest
where it is off) to its strongest, in
recordings of ``--duration`` s made as ``vtrack gap-bench`` makes its library cases.

Run: ``.venv/bin/python bench/gap_detection.py [--effects all] [--fractions 0,0.5,1]
[--repeats 1] [--duration 10] [--seed 3]``. One diagnosis session (the effects' responses
are run once), the whole library as candidates. A point is "found" when the effect is
selected with verdict explains or partly explains and nothing else is selected. Writes
the "Gap detection limits (issue 19)" section of BENCHMARKS.md: per effect the fraction
and parameter of each point, what was selected, and its held-out score; progress on
stderr. Seeds are drawn from ``--seed`` (not the reported bench's).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


# effects whose parameters place them rather than size them (a mode's frequency): drawn
# uniformly, as the bench draws them, at every "fraction"
PLACED_ONLY = {"wheelset_flexibility"}


def _strength(e):  # noqa: ANN001, ANN202
    """The parameter that sizes the effect (None: it has none - a lost clip is a clip)."""
    if e.name in PLACED_ONLY:
        return None
    return next((p for p in e.parameters if not p.discrete and p.name != "phase_rad"), None)


def _point(e, frac: float, rng: np.random.Generator, layout) -> dict[str, float]:  # noqa: ANN001
    """The effect with its size ``frac`` of the way from its weakest to its strongest in
    the prior range (the end nearest "off" is the weakest); its other parameters (a site,
    a phase, a frequency) drawn uniformly."""
    q = _strength(e)
    out = {}
    for p in e.parameters:
        if p.discrete:
            out[p.name] = float(rng.choice(e.site_choices(layout)))
        elif p is not q:
            out[p.name] = float(rng.uniform(p.lo, p.hi))
        else:
            off = p.off if p.off is not None else (0.0 if p.lo > 0 else p.lo)
            if e.name == "wheel_damping":
                off = 0.0  # its off is the configured wheel's own damping, below the range
            weak, strong = (p.lo, p.hi) if abs(p.lo - off) <= abs(p.hi - off) else (p.hi, p.lo)
            out[p.name] = float(weak + frac * (strong - weak))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--effects", default="all", help="comma-separated library names, or all (every candidate)")
    ap.add_argument("--fractions", default="0,0.5,1")
    ap.add_argument("--repeats", type=int, default=1, help="recordings per point (other seeds)")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    from bench.benchmarks_md import write_section
    from solver_bridge.effects import BASELINE_TWIN, LIBRARY, candidates
    from twin.config import load_config
    from twin.gap.blind import make_measured
    from twin.gap.diagnosis import GapSession, diagnose
    from twin.gap.record import load_record

    cfg = load_config(None)
    names = candidates(BASELINE_TWIN) if args.effects == "all" else args.effects.split(",")
    fracs = [float(x) for x in args.fractions.split(",")]
    rng = np.random.default_rng(args.seed)
    sess = GapSession(cfg, args.workers)
    rows = []
    t_all = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="vtrack-detect-") as tmp:
            k = 0
            for n in names:
                e = LIBRARY[n]
                for f in fracs:
                    for _r in range(args.repeats):
                        th = _point(e, f, rng, cfg.track.layout)
                        case = {"case": k, "roughness_seed": int(rng.integers(100, 10**6)),
                                "noise_seed": int(rng.integers(100, 10**6)), "effects": {n: th}, "outside": None,
                                "kind": "library"}
                        p = Path(tmp) / f"d{k}.mcap"
                        t = time.perf_counter()
                        make_measured(cfg, case, args.duration, p)
                        d = diagnose(load_record(p), cfg, session=sess)
                        sel = [c.name for c in d.selected]
                        mine = next((c for c in d.selected + d.rejected + d.ranking if c.name == n), None)
                        found = sel == [n]
                        rows.append({"effect": n, "fraction": f, "params": th, "selected": sel, "found": found,
                                     "score": None if mine is None else mine.score,
                                     "verdict": "" if mine is None else mine.verdict,
                                     "spread_z": None if mine is None else mine.spread_z, "statement": d.statement})
                        print(f"{n} at {f:g} of its range {json.dumps(th)}: {'found' if found else 'MISSED'} "
                              f"(selected {', '.join(sel) or 'none'}; score {rows[-1]['score'] or 0:.1f}) - "
                              f"{d.statement[:120]} ({time.perf_counter() - t:.0f} s)", file=sys.stderr, flush=True)
                        k += 1
    finally:
        sess.close()
    wall = time.perf_counter() - t_all
    lines = ["## Gap detection limits (issue 19)", "",
             f"`.venv/bin/python bench/gap_detection.py --effects {args.effects} --fractions {args.fractions} "
             f"--repeats {args.repeats} --duration {args.duration:g} --seed {args.seed}` on {platform.machine()}, "
             f"{os.cpu_count()} cores ({time.strftime('%Y-%m-%d')}; {wall:.0f} s). Each library effect alone in a "
             f"{args.duration:g} s recording (the bench's library case: its own roughness and noise seeds), at fractions "
             "of its prior range from its weakest end (0) to its strongest (1); the whole library as candidates. Found: that effect selected "
             "(explains or partly) and nothing else.", "",
             "| effect | " + " | ".join(f"{f:g}" for f in fracs) + " |", "|---|" + "---|" * len(fracs)]
    for n in names:
        cells = []
        for f in fracs:
            rs = [r for r in rows if r["effect"] == n and r["fraction"] == f]
            cells.append(" ".join(("found" if r["found"] else "missed") + f" ({r['score'] or 0:.0f})" for r in rs))
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += ["", "Score: the effect's held-out chi-square drop after its penalty (selection needs 10).", ""]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        write_section("## Gap detection limits (issue 19)", text)


if __name__ == "__main__":
    main()
