"""`vtrack gap-bench` keeps what it did: every finished case is in its --out file at once,
--resume goes on from there, and a checkpoint of another bench is refused, not mixed in."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from twin.config import load_config
from twin.gap.blind import CheckpointError, _bench_key, draw_cases, run_blind_check

N, SEED, DUR = 6, 4, 2.0


def _done_row(case):
    """A finished case as the bench writes it (this one diagnosed as nothing)."""
    return {**case, "selected": [], "predicted": "none", "verdicts": {}, "statement": "no significant gap",
            "fitted": {}, "findings": [], "held_out_shrinkage": None, "wall_s": 12.5, "unexplained": [],
            "correct": not case["truth"]}


def _checkpoint(path, cfg, rows, finished=False, **key):
    k = _bench_key(cfg, N, SEED, DUR, "twin") | key
    path.write_text(json.dumps({"bench": k, "finished": finished, "rows": rows}, default=str))


def test_resume_keeps_the_finished_cases_and_runs_none_twice(tmp_path):
    cfg = load_config(None)
    cases = draw_cases(N, SEED, cfg)
    f = tmp_path / "bench.json"
    _checkpoint(f, cfg, [_done_row(c) for c in cases])
    said = []
    s = run_blind_check(cfg, N, SEED, DUR, workers=1, progress=said.append, checkpoint=f, resume=True)
    assert said[0] == f"resumed: {N} of {N} cases from {f}"
    assert not any(m.startswith("case ") for m in said)  # nothing diagnosed again
    assert [r["case"] for r in s["rows"]] == list(range(N))
    assert s["cases"] == N and s["wall_s"] >= 12.5 * N  # the earlier sessions' time counts
    neg = [r for r in s["rows"] if r["kind"] != "library"]
    assert s["false_attribution_rate"] == 0.0 and len(neg) >= 2
    assert s["all_effects_right"] == 0.0  # every library case was diagnosed "none" in this file


def test_a_checkpoint_of_another_bench_is_refused(tmp_path):
    cfg = load_config(None)
    cases = draw_cases(N, SEED, cfg)
    f = tmp_path / "bench.json"
    _checkpoint(f, cfg, [_done_row(cases[0])], seed=SEED + 1)
    with pytest.raises(CheckpointError, match="another bench"):
        run_blind_check(cfg, N, SEED, DUR, workers=1, checkpoint=f, resume=True)
    _checkpoint(f, cfg, [_done_row(cases[0])], code_sha256="0" * 16)  # diagnosed by other code
    with pytest.raises(CheckpointError, match="another bench"):
        run_blind_check(cfg, N, SEED, DUR, workers=1, checkpoint=f, resume=True)
    # the same bench's key but a case that is not its case (its roughness seed edited)
    _checkpoint(f, cfg, [_done_row(cases[0]) | {"roughness_seed": 1}])
    with pytest.raises(CheckpointError, match="case 0 is not this bench's case"):
        run_blind_check(cfg, N, SEED, DUR, workers=1, checkpoint=f, resume=True)
    f.write_text('{"bench": {"cases": 6')  # cut off
    with pytest.raises(CheckpointError, match="not a gap-bench checkpoint"):
        run_blind_check(cfg, N, SEED, DUR, workers=1, checkpoint=f, resume=True)


def test_the_cli_will_not_overwrite_an_unfinished_bench(tmp_path):
    cfg = load_config(None)
    f = tmp_path / "bench.json"
    _checkpoint(f, cfg, [_done_row(c) for c in draw_cases(N, SEED, cfg)[:2]])
    before = f.read_bytes()
    cmd = [sys.executable, "-m", "twin.cli", "gap-bench", "--cases", str(N), "--seed", str(SEED),
           "--duration", str(DUR), "--workers", "1", "--out", str(f)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and "unfinished bench (2 cases done)" in err[0] and "--resume" in err[0]
    assert f.read_bytes() == before  # nothing recorded is lost
    p = subprocess.run(cmd[:-2] + ["--resume"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--resume goes on from the --out file" in p.stderr
