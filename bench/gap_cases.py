"""Diagnose chosen cases of a `vtrack gap-bench` seed, with the whole library: a tuning
look at the cases a bench got wrong, without running the other cases.

    .venv/bin/python bench/gap_cases.py --seed 23 --cases 39,58

``--cases``: 0-based case indices of ``draw_cases(60, seed)`` (the bench prints them
1-based). Prints one JSON line per case: the planted effects, the fitted ones, the
rejected, whether it is right as the bench scores it, the statement and the wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/sensors.py would shadow the package


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--cases", required=True, help="0-based indices, comma-separated")
    ap.add_argument("--n-cases", type=int, default=60, help="the bench's --cases the indices refer to")
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    from twin.config import load_config
    from twin.gap.blind import draw_cases, is_right, make_measured
    from twin.gap.diagnosis import GapSession, diagnose
    from twin.gap.record import load_record

    cfg = load_config(None)
    cases = draw_cases(args.n_cases, args.seed, cfg)
    idx = [int(x) for x in args.cases.split(",") if x]
    bad = [i for i in idx if not 0 <= i < len(cases)]
    if bad:
        sys.exit(f"--cases: {bad[0]} is not a case of a {len(cases)}-case bench")
    sess = GapSession(cfg, 2)
    try:
        with tempfile.TemporaryDirectory(prefix="vtrack-cases-") as tmp:
            for i in idx:
                c, t = cases[i], time.perf_counter()
                path = Path(tmp) / f"case{i}.mcap"
                print(f"case {i}: recording and diagnosing", file=sys.stderr, flush=True)
                make_measured(cfg, c, args.duration, path)
                d = diagnose(load_record(path), cfg, session=sess)
                fitted = {x.name: x.params for x in d.selected}
                print(json.dumps({"case": i, "truth": c["effects"], "outside": c["outside"], "fitted": fitted,
                                  "rejected": [x.name for x in d.rejected],
                                  "right": is_right(c["effects"], fitted, cfg.track.layout.n_sleepers),
                                  "statement": d.statement, "wall_s": round(time.perf_counter() - t)}), flush=True)
    finally:
        sess.close()


if __name__ == "__main__":
    main()
