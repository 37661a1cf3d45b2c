"""Local defects at and away from the rail sensor's sleeper (issue 19): each case one 10 s
recording made as ``vtrack gap-bench`` makes a library case, diagnosed with the whole
library in one session; prints what was selected, the defect's own best candidate and the
statement.

Run: ``.venv/bin/python bench/gap_local_sites.py [--cases 0,1,2] [--duration 10]``. Cases:
0 a missing clip at sleeper 75 (the rail sensor's), 1 a lost pad support at sleeper 75,
2 a missing clip at sleeper 30. Seeds fixed per case (roughness 4242 + k, noise 777 + k).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASES = [("missing_clip", {"sleeper": 75.0}), ("lost_pad_support", {"sleeper": 75.0}), ("missing_clip", {"sleeper": 30.0})]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default="0,1,2")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    from twin.config import load_config
    from twin.gap.blind import make_measured
    from twin.gap.diagnosis import GapSession, diagnose
    from twin.gap.record import load_record

    cfg = load_config(None)
    sess = GapSession(cfg, args.workers)
    try:
        with tempfile.TemporaryDirectory(prefix="vtrack-local-") as tmp:
            for k in (int(i) for i in args.cases.split(",")):
                name, th = CASES[k]
                case = {"case": k, "roughness_seed": 4242 + k, "noise_seed": 777 + k, "effects": {name: th},
                        "outside": None, "kind": "library"}
                p = Path(tmp) / f"local{k}.mcap"
                t = time.perf_counter()
                print(f"case {k}: {name} {th}: recording and diagnosing ...", file=sys.stderr, flush=True)
                make_measured(cfg, case, args.duration, p)
                d = diagnose(load_record(p), cfg, session=sess)
                mine = next((c for c in d.selected + d.rejected + d.ranking if c.name == name), None)
                sel = ", ".join(f"{c.name} {c.params} (score {c.score:.1f}, {c.verdict})" for c in d.selected) or "none"
                own = "not ranked" if mine is None else f"{mine.params}, score {mine.score:.1f}"
                print(f"case {k}: {name} {th}: selected {sel}; its own best candidate {own}; "
                      f"\"{d.statement[:160]}\" ({time.perf_counter() - t:.0f} s)", flush=True)
    finally:
        sess.close()


if __name__ == "__main__":
    main()
