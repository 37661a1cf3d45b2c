"""Gap-diagnosis benchmark (issue 8): ``vtrack gap`` on a 10 s recording with the whole
library, and the blind check ``vtrack gap-bench``.

Run: ``.venv/bin/python bench/gap.py [--duration 10] [--cases 30] [--seed 1] [--bench-duration 10]``
(``--cases 0`` skips the blind check; ``--blind-from F.json`` writes the table of a
finished ``vtrack gap-bench --out F.json`` instead of running one - a 60-case bench is
hours on 2 cores and may have been resumed across sessions). Makes a "measured" recording of ``--duration`` s
with one effect on (sleeper bolts, stiffening 2; roughness seed 4242, its own DAQ noise),
times the diagnosis command end to end on this machine's cores (a fresh process:
worker start-up and the numba cache load included), then runs the blind check and
writes its confusion matrix. Writes the "Gap diagnosis (issue 8)" section of BENCHMARKS.md.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
VTRACK = [sys.executable, "-m", "twin.cli"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--cases", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--bench-duration", type=float, default=10.0)
    ap.add_argument("--dask-workers", default="1,2", help="Dask local cluster sizes to time the same diagnosis on "
                    "('' skips; needs dask[distributed], which the test extra installs)")
    ap.add_argument("--blind-from", default=None, metavar="F.json",
                    help="the --out file of a finished `vtrack gap-bench` to tabulate instead of running one")
    args = ap.parse_args()
    from bench.benchmarks_md import write_section
    from twin.config import load_config
    from twin.gap.blind import confusion_table, make_measured

    cfg = load_config(None)
    d = Path(tempfile.mkdtemp(prefix="vtrack-gap-bench-"))
    rec = d / "measured.mcap"
    make_measured(cfg, {"case": 0, "roughness_seed": 4242, "noise_seed": 4243, "effect": "sleeper_bolts",
                        "params": {"stiffening": 2.0}}, args.duration, rec)
    cmd = [*VTRACK, "gap", str(rec), "--effects", "all", "--out", str(d / "report"), "--json"]
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    g = json.loads(r.stdout)
    sel = ", ".join(f"{c['name']} {json.dumps(c['params'])}" for c in g["selected"]) or "none"
    shr = "n/a" if g["held_out_shrinkage"] is None else f"{100 * g['held_out_shrinkage']:.0f} %"
    lines = [
        "## Gap diagnosis (issue 8)",
        "",
        f"`.venv/bin/python bench/gap.py --duration {args.duration:g} "
        + (f"--blind-from {args.blind_from} " if args.blind_from else
           f"--cases {args.cases} --seed {args.seed} --bench-duration {args.bench_duration:g} ")
        + f"--dask-workers {args.dask_workers}` on {platform.machine()}, {os.cpu_count()} cores "
        f"({time.strftime('%Y-%m-%d')}).",
        "",
        f"- `vtrack gap` on a {args.duration:g} s recording, whole library (every candidate against the configured twin), 2 local worker processes: "
        f"**{wall:.0f} s** wall end to end "
        f"(target 300 s); {g['twin_runs']} twin runs; phases {json.dumps({k: round(v, 1) for k, v in g['timing_s'].items()})}.",
        f"  Planted: sleeper_bolts stiffening 2.0 -> selected: {sel}; held-out shrinkage {shr}.",
    ]
    for nw in [int(x) for x in args.dask_workers.split(",") if x.strip()]:
        # the same diagnosis over a Dask local cluster (worker processes, one thread each),
        # the cluster started before the clock: what a rig team with a scheduler running sees
        from dask.distributed import LocalCluster

        print(f"Dask local cluster, {nw} worker(s) ...", file=sys.stderr, flush=True)
        with LocalCluster(n_workers=nw, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
            t = time.perf_counter()
            r = subprocess.run([*cmd[:-1], "--scheduler", cl.scheduler_address, "--json"], capture_output=True,
                               text=True, cwd=ROOT)
            wall_d = time.perf_counter() - t
        if r.returncode != 0:
            raise SystemExit(r.stderr)
        gd = json.loads(r.stdout)
        same = [c["name"] for c in gd["selected"]] == [c["name"] for c in g["selected"]]
        lines.append(f"- The same over a Dask local cluster of {nw} worker process{'es' if nw > 1 else ''} "
                     f"(`--scheduler`): **{wall_d:.0f} s** wall, {gd['twin_runs']} twin runs, the same selection: "
                     f"{'yes' if same else 'NO'}.")
    if args.cases or args.blind_from:
        if args.blind_from:
            s = json.loads(Path(args.blind_from).read_text())
            if not s.get("finished"):
                raise SystemExit(f"{args.blind_from}: an unfinished bench (vtrack gap-bench --resume goes on with it)")
            n_cases, seed, dur, wall_b = s["cases"], s["seed"], s["duration_s"], s["wall_s"]
        else:
            n_cases, seed, dur = args.cases, args.seed, args.bench_duration
            out = d / "blind.json"
            cmd = [*VTRACK, "gap-bench", "--cases", str(n_cases), "--seed", str(seed), "--duration",
                   str(dur), "--out", str(out), "--json"]
            t = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
            if r.returncode != 0:
                raise SystemExit(r.stderr)
            s = json.loads(out.read_text())
            wall_b = time.perf_counter() - t
        f = lambda x: "n/a" if x is None else f"{100 * x:.0f} %"  # noqa: E731
        lines += [
            "",
            f"Blind check `vtrack gap-bench --cases {n_cases} --seed {seed} --duration {dur:g}` "
            f"({wall_b:.0f} s of cases, baseline {s['baseline']}): all effects right (every effect in the data "
            f"found, none extra) **{f(s['all_effects_right'])}** of the library cases (target >= 90 %; combined "
            f"{f(s['all_effects_right_combined'])}), each effect alone: "
            + ", ".join(f"{n} {f(v)}" for n, v in s["per_effect_alone"].items()) + " (target >= 80 % each); "
            f"false attribution on none/outside cases **{f(s['false_attribution_rate'])}** (target <= 5 %; by kind "
            f"{s['false_attribution_by_kind']}), median held-out gap shrinkage when right "
            f"**{f(s['median_heldout_shrinkage_when_right'])}** (target >= 70 %), median parameter error "
            f"{f(s['median_param_error_of_range'])} of the prior range, site errors of the local effects (sleepers) "
            f"{s['local_site_error_sleepers']}.",
            "",
            "Below detection (the planted effects' own signature - the case minus the same recording with them off - "
            "reaches the report's threshold in no cell and not in its length): "
            + ", ".join(f"{n} {k}" for n, k in s.get("below_detection", {}).items() if k)
            + f"; combinations {s.get('below_detection_combined', 0)}. Over the detectable cases: all effects right "
            f"**{f(s.get('all_effects_right_detectable'))}**, each effect alone: "
            + ", ".join(f"{n} {f(v)}" for n, v in s.get("per_effect_alone_detectable", {}).items())
            + f"; another effect named below detection {f(s.get('false_attribution_below_detection'))}.",
            "",
            confusion_table(s),
            "",
            "| case | kind | truth | planted | selected | signature (cell / length, sigma) | diagnosis |",
            "|---|---|---|---|---|---|---|",
        ]
        for row in s["rows"]:
            planted = row["outside"] if row["outside"] else row["effects"]
            sig = "-" if "signature_max_z" not in row else \
                f"{row['signature_max_z']:.1f} / {row['signature_length_z']:.1f}{'' if row['detectable'] else ' (below)'}"
            lines.append(f"| {row['case']} | {row['kind']} | {', '.join(row['truth']) or '-'} | {json.dumps(planted)} "
                         f"| {row['predicted']} | {sig} | {row['statement']} |")
    text = "\n".join(lines) + "\n"
    write_section("## Gap diagnosis (issue 8)", text)
    print(text)


if __name__ == "__main__":
    main()
