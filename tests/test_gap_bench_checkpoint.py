"""`vtrack gap-bench` keeps what it did: every finished case is in its --out file at once,
--resume goes on from there, and a checkpoint of another bench is refused, not mixed in."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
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


def _diag(layout, z, ok=None, z_report=4.0):
    from types import SimpleNamespace

    return SimpleNamespace(layout=layout, z_before_held=np.asarray(z, float),
                           held_ok=np.ones(len(z), bool) if ok is None else ok, z_report=z_report)


def test_detectability_is_the_planted_signature_in_sigmas():
    from twin.gap.blind import detectability
    from twin.gap.diagnosis import Layout

    lay = Layout(["wheel1/dynamometer/Z", "track/s075/rail/Z"], ["wheel1/dynamometer/Z"], 100)
    grp = lay.groups()
    n = grp.size
    rng = np.random.default_rng(3)
    base = rng.standard_normal(n)  # the gap the case would show with its effects off
    one = np.zeros(n)
    one[np.flatnonzero(grp == 0)[5]] = 5.0  # one band cell 5 sigma off
    cell, length = detectability(_diag(lay, base + one), _diag(lay, base), local=False)
    assert cell == pytest.approx(5.0) and length == pytest.approx(5.0)
    # a spread signature: 25 band cells 1 sigma each - no cell, but 5 sigma along itself
    spread = np.zeros(n)
    spread[np.flatnonzero(grp == 0)[:25]] = 1.0
    cell, length = detectability(_diag(lay, base + spread), _diag(lay, base), local=True)
    assert cell == pytest.approx(1.0) and length == pytest.approx(5.0)
    # the same spread over the sleeper cells: it counts for an effect the same all round
    # the ring, not for a local one (the diagnosis's spread rule)
    sl = np.zeros(n)
    sl[np.flatnonzero(grp == 2)[:25]] = 1.0
    assert detectability(_diag(lay, base + sl), _diag(lay, base), local=False)[1] == pytest.approx(5.0)
    assert detectability(_diag(lay, base + sl), _diag(lay, base), local=True)[1] == pytest.approx(0.0)
    # a cell the recording without the effects did not hold out is no evidence
    ok = np.ones(n, bool)
    ok[np.flatnonzero(grp == 0)[5]] = False
    assert detectability(_diag(lay, base + one), _diag(lay, base, ok), local=False) == (0.0, 0.0)


def test_below_detection_cases_are_scored_apart():
    from twin.gap.blind import summarise

    cfg = load_config(None)
    cases = draw_cases(N, SEED, cfg)
    lib = [c for c in cases if c["kind"] == "library" and len(c["truth"]) == 1]
    assert lib
    rows = []
    for c in cases:
        r = _done_row(c)
        if c in lib:  # every single-effect case below detection; the first names another effect
            other = "roughness_level" if c["truth"] != ["roughness_level"] else "wheel_damping"
            r.update(detectable=False, signature_max_z=0.5, signature_length_z=1.0,
                     selected=[other] if c is lib[0] else [], correct=False)
        rows.append(r)
    s = summarise(rows, SEED, DUR, 1.0)
    e = lib[0]["truth"][0]
    assert s["per_effect_alone"][e] == 0.0  # over all its cases: never found
    assert s["per_effect_alone_detectable"][e] is None  # none of them held anything to find
    assert s["below_detection"][e] == sum(1 for c in lib if c["truth"] == [e])
    assert s["false_attribution_below_detection"] == pytest.approx(1 / len(lib))


def test_a_combination_is_detectable_only_where_each_of_its_effects_is():
    # a heavier guiding block leaves a 7 sigma signature; beside it a lost pad leaves
    # nothing (measured, 10 s: guiding block + lost pad + missing clip gave the guiding
    # block alone, counted "detectable" on the joint signature)
    from twin.gap.blind import case_detectability, summarise
    from twin.gap.diagnosis import Layout

    lay = Layout(["wheel1/dynamometer/Z", "track/s075/rail/Z"], ["wheel1/dynamometer/Z"], 100)
    grp = lay.groups()
    n = grp.size
    base = np.random.default_rng(4).standard_normal(n)
    block = np.zeros(n)
    block[np.flatnonzero(grp == 0)[:3]] = 7.0
    pad = np.zeros(n)
    pad[np.flatnonzero(grp == 2)[42]] = 0.5
    signature = {(): 0.0, ("guiding_block_mass",): pad, ("lost_pad_support",): block,
                 ("guiding_block_mass", "lost_pad_support"): 0.0}
    truth = ["guiding_block_mass", "lost_pad_support"]
    case = _diag(lay, base + block + pad, z_report=4.0)
    asked = []

    def without(off):
        asked.append(off)
        return _diag(lay, base + signature[off], z_report=4.0)

    r = case_detectability(case, without, truth)
    assert asked == [tuple(truth), ("guiding_block_mass",), ("lost_pad_support",)]
    assert r["signature_max_z"] == pytest.approx(7.0)  # the joint signature is plain
    assert r["detectable_effects"] == ["guiding_block_mass"] and r["detectable"] is False
    assert r["signature_each"]["lost_pad_support"]["max_z"] == pytest.approx(0.5)
    # a single effect is recorded once without it
    asked.clear()
    r1 = case_detectability(_diag(lay, base + block, z_report=4.0), without, ["guiding_block_mass"])
    assert asked == [("guiding_block_mass",)] and r1["detectable"] is True
    # scored below detection: the guiding block found is the detectable part, right; the
    # pad named too is fine (it is there); another effect is not
    cfg = load_config(None)
    c = next(c for c in draw_cases(N, SEED, cfg) if c["kind"] == "library")
    rows = [{**_done_row(c), **r, "truth": truth, "selected": sel, "correct": sel == truth}
            for sel in (["guiding_block_mass"], truth, [], ["guiding_block_mass", "roughness_level"])]
    s = summarise(rows, SEED, DUR, 1.0)
    assert s["detectable_part_right_below_detection"] == pytest.approx(2 / 4)
    assert s["false_attribution_below_detection"] == pytest.approx(1 / 4)


def test_a_local_effect_at_another_sleeper_is_not_found():
    # roughness +3.2 dB and a pad lost at sleeper 43, measured: the pad "found" at 52,
    # where the rail's own roughness is high - the right name at the wrong place
    from twin.gap.blind import is_right

    truth = {"roughness_level": {"extra_db": 3.18}, "lost_pad_support": {"sleeper": 43.0}}
    fit = {"roughness_level": {"extra_db": 3.0}}
    assert not is_right(truth, {**fit, "lost_pad_support": {"sleeper": 52.0}}, 100)
    assert is_right(truth, {**fit, "lost_pad_support": {"sleeper": 44.0}}, 100)  # its neighbour shares the rise
    assert not is_right(truth, fit, 100)
    assert not is_right(truth, {**fit, "lost_pad_support": {"sleeper": 43.0}, "wheel_damping": {"damping_ratio": 0.05}}, 100)
    # across the ring's seam
    assert is_right({"missing_clip": {"sleeper": 1.0}}, {"missing_clip": {"sleeper": 100.0}}, 100)
    assert is_right({}, {}, 100) and not is_right({}, {"roughness_level": {"extra_db": 3.0}}, 100)
