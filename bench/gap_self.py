"""Self-consistency of the gap diagnosis (issue 19): recordings of the twin itself,
diagnosed against their own configuration, must come out with no effect selected.

Run: ``.venv/bin/python bench/gap_self.py [--recordings 20] [--duration 10] [--seed 0]``.
Per recording, as a user would: a config that differs from the default only in its
roughness seed and DAQ noise seed (drawn from ``--seed``), ``vtrack run --config F
--duration D --record R.mcap`` (the solver process and the bus, the recording the run
streams), then ``vtrack gap R.mcap --config F --json`` with the whole library against
the configured twin (the default baseline). Counts the recordings with no effect
selected, lists what was selected or rejected otherwise, and writes the "Gap
self-consistency (issue 19)" section of BENCHMARKS.md. Progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
VTRACK = [sys.executable, "-m", "twin.cli"]


def _vtrack(*args: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    r = subprocess.run([*VTRACK, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    if r.returncode != 0:
        raise SystemExit(f"vtrack {' '.join(args)} failed ({r.returncode}): {r.stderr.strip()[-800:]}")
    return r


def _commit() -> str:
    """The code a row ran on: the short commit, "+" when the tree differs from it."""
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True,
                           text=True)
    return (head.stdout.strip() or "?") + ("+" if dirty.stdout.strip() else "")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--recordings", type=int, default=20)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0, help="draws the recordings' roughness and noise seeds")
    ap.add_argument("--no-write", action="store_true", help="print only, leave BENCHMARKS.md alone")
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="JSON-lines file of finished recordings: each row is appended as it ends, and a rerun with "
                         "the same --seed and --duration skips the rows already there (a bench over several sittings)")
    args = ap.parse_args()
    from bench.benchmarks_md import report

    rng = np.random.default_rng(args.seed)
    rows = []
    done: dict[int, dict] = {}
    if args.checkpoint is not None and args.checkpoint.exists():
        for line in args.checkpoint.read_text().splitlines():
            r = json.loads(line)
            if r.get("seed") == args.seed and r.get("duration_s") == args.duration:
                done[r["recording"]] = r
        print(f"checkpoint {args.checkpoint}: {len(done)} recordings done", file=sys.stderr, flush=True)
    t_all = time.perf_counter()
    code = _commit()
    with tempfile.TemporaryDirectory(prefix="vtrack-self-") as tmp:
        d = Path(tmp)
        for i in range(args.recordings):
            rs, ns = int(rng.integers(10, 10**6)), int(rng.integers(10, 10**6))
            if i in done:
                rows.append(done[i])
                continue
            cfg = d / f"rig{i}.toml"
            cfg.write_text(f"[roughness]\nseed = {rs}\n\n[daq]\nnoise_seed = {ns}\n")
            t = time.perf_counter()
            _vtrack("run", "--config", str(cfg), "--duration", f"{args.duration:g}", "--record", f"r{i}.mcap",
                    "--listen", f"tcp/127.0.0.1:{17500 + i}", cwd=d, timeout=600)
            t_run = time.perf_counter() - t
            r = _vtrack("gap", f"r{i}.mcap", "--config", str(cfg), "--out", f"gap{i}", "--json", cwd=d, timeout=1800)
            g = json.loads(r.stdout)
            row = {"recording": i, "roughness_seed": rs, "noise_seed": ns, "selected": [c["name"] for c in g["selected"]],
                   "rejected": [c["name"] for c in g["rejected"]], "statement": g["statement"],
                   "run_s": t_run, "gap_s": g["timing_s"]["total_s"], "twin_runs": g["twin_runs"], "commit": code}
            rows.append(row)
            if args.checkpoint is not None:
                with args.checkpoint.open("a") as fh:
                    fh.write(json.dumps({**row, "seed": args.seed, "duration_s": args.duration}) + "\n")
            print(f"recording {i + 1}/{args.recordings} (roughness seed {rs}, noise seed {ns}): "
                  f"{', '.join(row['selected']) or 'no effect'} - {row['statement']} "
                  f"(run {t_run:.0f} s, gap {row['gap_s']:.0f} s)", file=sys.stderr, flush=True)
    clean = sum(1 for r in rows if not r["selected"])
    wall = sum(r["run_s"] + r["gap_s"] for r in rows) if done else time.perf_counter() - t_all
    cmd = "`.venv/bin/python bench/gap_self.py " + f"--recordings {args.recordings} --duration {args.duration:g} " \
          f"--seed {args.seed}`"
    lines = [
        "## Gap self-consistency (issue 19)", "",
        f"{cmd} on {platform.machine()}, {os.cpu_count()} cores ({time.strftime('%Y-%m-%d')}, {wall:.0f} s"
        + (", over sittings with `--checkpoint`: the rows' own run and gap times" if done else "") + ").", "",
        f"{args.recordings} recordings of `vtrack run --record` ({args.duration:g} s each, the default rig, each its "
        "own roughness and DAQ noise seed), each diagnosed by `vtrack gap --json` against its own configuration "
        "with the whole library (the configured twin as the baseline): "
        f"**no effect selected in {clean} of {len(rows)}** (target at least 19 of 20); "
        f"{sum(1 for r in rows if r['statement'] == 'no significant gap')} of them with no significant gap at all. "
        f"`vtrack gap` wall time on a {args.duration:g} s recording, whole library, 2 local workers: median "
        f"**{np.median([r['gap_s'] for r in rows]):.0f} s**, longest {max(r['gap_s'] for r in rows):.0f} s "
        f"(target at most 5 minutes), {int(np.median([r['twin_runs'] for r in rows]))} twin runs.", "",
        "| recording | roughness seed | noise seed | selected | rejected | diagnosis | gap wall | code |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['recording']} | {r['roughness_seed']} | {r['noise_seed']} | {', '.join(r['selected']) or '-'} "
                     f"| {', '.join(r['rejected']) or '-'} | {r['statement']} | {r['gap_s']:.0f} s "
                     f"| {r.get('commit', '?')} |")
    report(lines, not args.no_write)


if __name__ == "__main__":
    main()
