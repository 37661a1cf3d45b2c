"""The acceptance rule of the gap diagnosis (issue 19, scope 3): an effect counts only
where it explains - a real share of the held-out gap removed where its physics acts, no
structured residual left there, a parameter at its prior's edge said - and the
diagnosis says "unexplained" otherwise. Synthetic held-out gaps, so each branch is hit
by construction."""

from __future__ import annotations

import numpy as np
import pytest

from twin.gap.diagnosis import ACCEPT_RULE, Candidate, judge, statement

N = 200


def _cand(name, params):
    return Candidate(name, 0, dict(params), {}, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0)


def _case(gap_cells, gap_z, delta_cells, delta_z, after_z=None):
    zB = np.zeros(N)
    zB[gap_cells] = gap_z
    d = np.zeros(N)
    d[delta_cells] = delta_z  # in units of sigma (sB = 1)
    z_after = zB - d if after_z is None else after_z
    return zB, d, z_after


def test_an_effect_that_removes_the_gap_where_it_acts_explains():
    zB, d, za = _case(slice(0, 20), 6.0, slice(0, 30), 6.0)
    za[20:30] = 0.0  # outside the gap the response is within the noise in the held-out half
    c = _cand("guiding_block_mass", {"extra_mass_kg": 8.0})
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool))
    assert c.verdict == "explains" and c.share_in_footprint == pytest.approx(1.0) and c.residual_in_footprint == 0.0
    assert c.footprint_cells == 30 and not c.at_edge
    assert statement([c], [], ["wheel1/dynamometer/Z 100-160 Hz"]) == "explained by guiding_block_mass"


def test_a_structured_residual_makes_it_partial_and_the_rest_unexplained():
    # the effect removes part of the gap in its cells and leaves most of them significant
    zB, d, za = _case(slice(0, 20), 8.0, slice(0, 20), 3.0)
    c = _cand("roughness_level", {"extra_db": 5.0})
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool))
    assert c.verdict == "partly explains"
    assert 0.2 <= c.share_in_footprint < 0.7 and c.residual_in_footprint == 1.0
    s = statement([c], ["wheel1/dynamometer/Z 1000-5000 Hz: measured above the twin"], ["x"])
    assert s.startswith("partly explained by roughness_level; the rest unexplained: wheel1/dynamometer/Z")


def test_an_effect_acting_where_there_is_no_gap_is_rejected():
    zB, d, za = _case(slice(0, 20), 6.0, slice(100, 140), 4.0, after_z=None)
    za = zB.copy()
    c = _cand("sleeper_bolts", {"stiffening": 2.0})
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool))
    assert c.verdict.startswith("rejected: it acts nowhere the held-out gap is significant")
    # and one that barely moves the gap where it acts
    zB, d, za = _case(slice(0, 20), 6.0, slice(0, 20), 1.0, after_z=np.r_[np.full(20, 5.8), np.zeros(N - 20)])
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool))
    assert c.verdict.startswith("rejected: it removes") and c.share_in_footprint < 0.2
    assert statement([c], ["a"], ["a", "b"]).startswith("unexplained: a; b")


def test_an_effect_at_its_priors_edge_is_said_and_its_residual_not_credited_to_another():
    # the first effect is fitted at the top of its range (the truth lies beyond) and leaves
    # a residual in its own cells; a second effect acting in the same cells gets no credit
    zB = np.zeros(N)
    zB[:20] = 9.0
    d1 = np.zeros(N)
    d1[:20] = 5.0
    d2 = np.zeros(N)
    d2[:20] = 4.0
    za = zB - d1 - d2
    c1 = _cand("guiding_block_mass", {"extra_mass_kg": 15.0})
    c2 = _cand("roughness_level", {"extra_db": 6.0})
    judge([c1, c2], [d1, d2], zB, za, np.ones(N), np.ones(N, bool))
    assert c1.at_edge == ["extra_mass_kg at the upper edge of its prior [3, 15] kg"]
    assert c1.verdict == "explains"
    assert c2.verdict == "rejected: it acts only where an effect at its prior's edge left a residual"
    assert statement([c1], [], ["x"]) == "explained by guiding_block_mass"


def test_no_gap_is_no_gap_and_the_rule_is_stated():
    assert statement([], [], []) == "no significant gap"
    assert "footprint" in ACCEPT_RULE and "50 %" in ACCEPT_RULE and "edge" in ACCEPT_RULE


def test_the_bench_holds_combinations_outside_kinds_and_twin_recordings():
    import collections

    from twin.config import load_config
    from twin.gap.blind import OUTSIDE_CASES, draw_cases
    from solver_bridge.effects import candidates

    cases = draw_cases(60, 11, load_config(None))
    kinds = collections.Counter(c["kind"] for c in cases)
    lib = [c for c in cases if c["kind"] == "library"]
    assert kinds["outside"] >= 15 and kinds["none"] >= 6 and len(lib) == 60 - kinds["outside"] - kinds["none"]
    assert sum(1 for c in lib if len(c["truth"]) > 1) >= len(lib) / 3  # two or three effects at once
    assert all(2 <= len(c["truth"]) <= 3 for c in lib if len(c["truth"]) > 1)
    assert len({c["outside"]["kind"] for c in cases if c["outside"]}) >= 5  # at least five outside kinds
    alone = collections.Counter(c["truth"][0] for c in lib if len(c["truth"]) == 1)
    assert set(alone) == set(candidates()) and max(alone.values()) - min(alone.values()) <= 1
    assert all(set(c["effects"]) == set(c["truth"]) for c in cases)
    assert all(c["outside"]["kind"] in OUTSIDE_CASES for c in cases if c["outside"])
    assert len({c["roughness_seed"] for c in cases}) == 60
    assert draw_cases(1, 3, load_config(None))[0]["kind"] == "none"


def test_an_outside_case_is_written_without_the_library_and_names_nothing(tmp_path):
    import json

    from recordings.mcap_file import Recording
    from twin.config import load_config
    from twin.gap.blind import make_measured
    from twin.gap.checks import data_findings
    from twin.gap.record import load_record

    cfg = load_config(None)
    p = tmp_path / "swap.mcap"
    make_measured(cfg, {"case": 0, "kind": "outside", "roughness_seed": 7, "noise_seed": 70, "effects": {},
                        "outside": {"kind": "swapped_axes", "params": {"wheel": 2.0}}}, 1.0, p)
    with Recording(p) as r:
        run = r.metadata["vtrack.run"]
    assert run["source"] == "measured" and "effects" not in run and "swapped" not in json.dumps(run)
    rec = load_record(p)
    assert [f.kind for f in data_findings(rec, cfg)] == ["axis"]  # the checks see it, as on a miswired rig


def test_a_sector_the_half_barely_touched_is_no_mean_force():
    # a sector crossed for 62 samples in one half (2.4 ms at 25.6 kHz: the dynamics, not a
    # mean) made every recording of the twin itself "unexplained" at that sector
    from twin.gap.features import N_SECTORS, SegmentFeatures

    nseg = 4
    ring_n = np.full((nseg, 1, N_SECTORS), 1400.0)
    ring_n[:, 0, 14] = 0.0
    ring_n[3, 0, 14] = 62.0
    ring_sum = ring_n * 4500.0
    ring_sum[3, 0, 14] = 62.0 * 4600.0
    f = SegmentFeatures(["wheel1/dynamometer/Z"], ["wheel1/dynamometer/Z"], np.zeros((nseg, 1, 21)), ring_sum, ring_n,
                        np.ones((nseg, 2, 200)), np.ones((nseg, 2, 200)))
    ring = f.combine()["ring"][0]
    assert np.isnan(ring[14]) and np.allclose(np.delete(ring, 14), 4500.0)


def test_the_report_names_a_cell_at_a_family_wise_five_percent():
    from scipy.stats import norm

    from twin.gap.diagnosis import Z_SIGNIFICANT, report_threshold

    rng = np.random.default_rng(5)
    for n in (1000, 3000):
        z = report_threshold(n)
        assert 2 * n * norm.sf(z) == pytest.approx(0.05)  # two-sided, Bonferroni over the cells
        # a recording of the twin itself: pure noise cells - at |z| > 3 a thousand give a few,
        # at the report's threshold one in twenty recordings gives any
        hits = [(np.abs(rng.standard_normal(n)) > z).any() for _ in range(400)]
        assert 0.02 < np.mean(hits) < 0.09
    assert report_threshold(10) == Z_SIGNIFICANT  # never below the statistics' own threshold


def test_a_few_seeds_variance_floor_is_unbiased():
    # three seeds: a sample variance with 2 degrees of freedom, whose median is 0.69 sigma^2
    from twin.gap.diagnosis import Layout, _pooled_var

    lay = Layout(["wheel1/dynamometer/Z"], ["wheel1/dynamometer/Z"], 5000)  # many cells: a sharp median
    rng = np.random.default_rng(1)
    x = rng.standard_normal((3, sum(lay.sizes.values())))
    var = np.var(x, axis=0, ddof=1)
    pooled = lay.unflat(_pooled_var(lay, var, 2))["sleeper"]
    floor = np.min(pooled)
    assert floor == pytest.approx(1.0, abs=0.05)  # the median scaled by 2 / chi2.median(2): sigma^2
    assert np.median(lay.unflat(var)["sleeper"]) == pytest.approx(np.log(2), abs=0.03)


def test_a_gap_spread_thinly_along_the_response_counts_where_its_halves_are_independent():
    # a damping: 60 band cells each 1.5 sigma off (none near the report's 4), the effect
    # moves exactly those: 1.5 * sqrt(60) = 11.6 sigma along its response
    zB, d, za = _case(slice(0, 60), 1.5, slice(0, 60), 1.5)
    rng = np.random.default_rng(3)
    noise = np.clip(rng.standard_normal(N), -2.5, 2.5) * 0.8  # no cell reaches 4: a spread gap only
    zB, za = zB + noise, za + noise
    bands = np.zeros(N, bool)
    bands[:120] = True
    c = _cand("wheel_damping", {"damping_ratio": 0.03})
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0, band_cells=bands)
    assert c.verdict == "explains" and c.spread_z == pytest.approx(np.sum(zB[:60]) / np.sqrt(60))
    assert c.spread_z > 8 and abs(c.spread_z_after) < 4 and c.share_in_footprint > 0.9
    # the same cells as sleeper passes: evidence for an effect the same all round the ring,
    # none for a local one (sited where the fit half's rail was rough, the held-out half
    # rolls over the same spot)
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0, band_cells=~bands)
    assert c.verdict == "rejected: it acts nowhere the held-out gap is significant" and c.spread_z == 0.0
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0, band_cells=~bands, sleeper_cells=bands)
    assert c.verdict == "explains" and c.spread_z > 8
    loc = _cand("lost_pad_support", {"sleeper": 12.0})
    judge([loc], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0, band_cells=~bands, sleeper_cells=bands)
    assert loc.verdict == "rejected: it acts nowhere the held-out gap is significant" and loc.spread_z == 0.0
    # without band cells named, the rule is the cell rule alone
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0)
    assert c.verdict.startswith("rejected")


def test_noise_along_a_fitted_response_is_no_spread_gap():
    # the twin's own recording: the held-out gap is noise; a response fitted to the other
    # half's noise points nowhere in particular in this one
    rng = np.random.default_rng(8)
    bands = np.ones(N, bool)
    hits = 0
    for _ in range(200):
        zB = rng.standard_normal(N)
        d = rng.standard_normal(N) * 1.5
        c = _cand("fastening_footprint", {"length_factor": 3.0})
        judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), z_gap=4.0, band_cells=bands)
        hits += (c.spread_z or 0.0) >= 4.0  # None: a cell of its own reached 4 (the cell rule)
    assert hits == 0  # P(N(0, 1) >= 4) = 3e-5 a draw


def test_a_spread_gap_the_effect_leaves_along_its_response_is_not_explained():
    zB, d, _ = _case(slice(0, 60), 1.5, slice(0, 60), 1.5)
    za = zB * 0.9  # hardly moved along the response
    c = _cand("wheel_damping", {"damping_ratio": 0.03})
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0, band_cells=np.ones(N, bool))
    assert c.verdict.startswith("rejected: it removes") and "along its response" in c.verdict


def test_a_local_defect_does_not_explain_a_gap_the_ring_has_at_every_joint():
    # four joints, two sleeper cells each, all 6 sigma off; a missing clip at the first
    # joint removes its two cells and leaves the other six
    sleeper = np.zeros(N, bool)
    sleeper[100:] = True
    joints = np.array([120, 121, 145, 146, 170, 171, 195, 196])
    zB = np.zeros(N)
    zB[joints] = 6.0
    d = np.zeros(N)
    d[[120, 121]] = 6.0
    za = zB - d
    c = _cand("missing_clip", {"sleeper": 21.0})
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper)
    assert c.verdict == "rejected: the same kind of gap stays at 6 sleeper cells elsewhere on the ring - not one local defect"
    # a clip lost at one sleeper alone: explained
    zB[joints[2:]] = 0.0
    za = zB - d
    judge([c], [d], zB, za, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper)
    assert c.verdict == "explains"
    # a non-local effect is not held to it
    zB[joints[2:]] = 6.0
    c2 = _cand("guiding_block_mass", {"extra_mass_kg": 8.0})
    judge([c2], [d], zB, zB - d, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper)
    assert c2.verdict == "explains"


class _Runs:
    """What _submit_local asks of the run pool: the twin runs it submits, not run."""

    def __init__(self):
        self.submitted = []

    def submit(self, effects, duration_s, seed):
        self.submitted.append(effects)
        return len(self.submitted) - 1


@pytest.mark.parametrize("name", ["lost_pad_support", "missing_clip"])
def test_a_local_defect_is_always_tried_at_the_rail_sensors_sleeper(name):
    # the fit half's sleeper-by-sleeper force points at two other sleepers (a rough
    # stretch of rail): the sensor's own sleeper is still tried - its pass-by windows see
    # a defect there that a 10 s record's sleeper passes may not (measured: a lost pad at
    # sleeper 75 sited at 53 without it, "partly explained" by another effect; with it,
    # found at 75 and explains)
    from solver_bridge.effects import LIBRARY
    from twin.config import load_config
    from twin.gap.diagnosis import N_SLEEPER_BANDS, Layout, _submit_local

    cfg = load_config(None)
    lay = cfg.track.layout
    layout = Layout(["wheel1/dynamometer/Z", "track/s075/rail/Z"], ["wheel1/dynamometer/Z"], lay.n_sleepers)
    z = np.zeros(sum(layout.sizes.values()))
    sl = layout.unflat(z)["sleeper"].reshape(N_SLEEPER_BANDS, -1)  # a view on z
    sl[:, 29] = sl[:, 46] = 6.0  # sleepers 30 and 47: both clipped, both allowed sites
    runs = _Runs()
    cand, _ = _submit_local(LIBRARY[name], layout, z, cfg, runs, 2.0)
    # a lost pad is run at each site's neighbours too (its lateral line peaks at or next to it)
    expect = [30, 47] if name == "missing_clip" else [30, 29, 31, 47, 46, 48]
    assert cand[:-1] == expect and cand[-1:] == [lay.sensor_sleeper]
    assert [e[name]["sleeper"] for e in runs.submitted] == [float(x) for x in expect + [75]]
    # where the strongest local gap is the sensor's sleeper, it is not tried twice
    sl[:, 74] = 9.0
    cand, _ = _submit_local(LIBRARY[name], layout, z, cfg, _Runs(), 2.0)
    assert sorted(cand) == sorted(set(cand)) and lay.sensor_sleeper in cand and len(cand) == len(expect)


def test_local_effects_are_sited_on_the_gap_an_everywhere_effect_leaves():
    # more roughness lifts every sleeper's pass features, most where the rail happens to
    # be roughest (around sleepers 30 and 52); a pad lost at sleeper 43 adds its own local
    # rise. Sited on the whole gap, the lost pad is tried at the rough places (measured, 10 s:
    # roughness +3.2 dB and a pad lost at 43 came out as roughness alone); sited on what the
    # fitted roughness leaves, at 43.
    from solver_bridge.effects import LIBRARY
    from twin.config import load_config
    from twin.gap.diagnosis import N_SLEEPER_BANDS, Layout, Response, _submit_local, local_gap

    cfg = load_config(None)
    n_sl = cfg.track.layout.n_sleepers
    layout = Layout(["wheel1/dynamometer/Z", "track/s075/rail/Z"], ["wheel1/dynamometer/Z"], n_sl)
    n = sum(layout.sizes.values())
    grp = layout.groups()
    s = np.arange(1, n_sl + 1)
    profile = np.zeros(n)
    profile[grp == 0] = 1.0
    sl = layout.unflat(profile)["sleeper"].reshape(N_SLEEPER_BANDS, -1)  # a view on profile
    sl[:] = 1.0 + 6.0 * np.exp(-(((s - 52) / 3.0) ** 2)) + 6.0 * np.exp(-(((s - 30) / 3.0) ** 2))
    e = LIBRARY["roughness_level"]
    xs = np.linspace(e.parameters[0].lo, e.parameters[0].hi, 41)
    resp = Response(e, [{"extra_db": float(x)} for x in xs], np.stack([x / 10 * profile for x in xs]))
    bump = np.zeros(n)
    bl = layout.unflat(bump)["sleeper"].reshape(N_SLEEPER_BANDS, -1)
    bl[:, 42], bl[:, [41, 43]] = 3.0, 1.5
    rng = np.random.default_rng(5)
    gA = 0.6 * profile + bump + 0.3 * rng.standard_normal(n)
    gB = 0.6 * profile + bump + 0.3 * rng.standard_normal(n)
    one, ok = np.ones(n), np.ones(n, bool)
    raw, _ = _submit_local(LIBRARY["lost_pad_support"], layout, gA / one, cfg, _Runs(), 2.0)
    assert raw[0] in (30, 52) and 43 not in raw  # the failure this guards against
    names, z = local_gap({"roughness_level": resp}, gA, one, ok, gB, one, ok, n)
    assert names == ["roughness_level"]
    cand, _ = _submit_local(LIBRARY["lost_pad_support"], layout, z, cfg, _Runs(), 2.0)
    assert cand[0] == 43
    # nothing fitted everywhere: the gap itself, unchanged
    names, z = local_gap({}, gA, one, ok, gB, one, ok, n)
    assert names == [] and np.array_equal(z, gA)


def test_two_local_gaps_each_get_a_site_not_the_neighbours_of_the_stronger():
    # a clip missing at 81 and a pad lost at 60 (10 s): the clip's gap spans 80-82, and
    # the pad's two sites went to 81's neighbours - its own gap at 59-60 left unexplained
    from solver_bridge.effects import LIBRARY
    from twin.config import load_config
    from twin.gap.diagnosis import N_SLEEPER_BANDS, Layout, _submit_local

    cfg = load_config(None)
    lay = cfg.track.layout
    layout = Layout(["wheel1/dynamometer/Z", "track/s075/rail/Z"], ["wheel1/dynamometer/Z"], lay.n_sleepers)
    z = np.zeros(sum(layout.sizes.values()))
    sl = layout.unflat(z)["sleeper"].reshape(N_SLEEPER_BANDS, -1)
    sl[:, 79], sl[:, 80], sl[:, 81] = 4.0, 6.0, 4.0  # sleepers 80-82
    sl[-1, 59] = 5.0  # sleeper 60, one band
    cand, _ = _submit_local(LIBRARY["lost_pad_support"], layout, z, cfg, _Runs(), 2.0)
    assert cand[:6] == [81, 80, 82, 60, 59, 61]  # each site with its neighbours


def test_a_local_defect_away_from_the_rail_sensor_must_explain_a_gap_at_its_own_sleeper():
    # every rail joint softened (an outside case, 10 s): a clip "missing" at 71 was
    # credited with part of the rail sensor's X bands, which a clip fewer anywhere nudges
    sleeper = np.zeros(N, bool)
    sleeper[100:] = True
    zB = np.zeros(N)
    zB[[10, 11, 12]] = 6.0  # band cells (the rail sensor's)
    d = np.zeros(N)
    d[[10, 11, 12]] = 3.0
    c = _cand("missing_clip", {"sleeper": 71.0})
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper,
          sensor_sleeper=75, n_sleepers=100)
    assert c.verdict.startswith("rejected: it explains no gap at its own sleeper")
    # at the rail sensor's own sleeper those bands are where it shows
    c = _cand("missing_clip", {"sleeper": 75.0})
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper,
          sensor_sleeper=75, n_sleepers=100)
    assert not c.verdict.startswith("rejected")
    # away from it, with a gap at its own sleeper explained: it counts
    zB[170], d[170] = 6.0, 6.0  # sleeper 71
    c = _cand("missing_clip", {"sleeper": 71.0})
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper,
          sensor_sleeper=75, n_sleepers=100)
    assert not c.verdict.startswith("rejected"), c.verdict


def test_a_local_defect_at_the_rail_sensor_does_not_explain_its_bands_with_gaps_left_all_round():
    # every rail joint softened (an outside case, 10 s): a rail dip at the sensor's own
    # sleeper 75 "explained" the sensor's bands while the joints' sleeper-by-sleeper gaps
    # (sleepers 13, 38, 63, 88 here) stayed all round the ring
    sleeper = np.zeros(N, bool)
    sleeper[100:] = True  # one sleeper band: cell 100 + k is sleeper k + 1
    zB = np.zeros(N)
    zB[[10, 11, 12]] = 6.0
    zB[[112, 137, 162, 187]] = 6.0
    d = np.zeros(N)
    d[[10, 11, 12]] = 6.0
    c = _cand("rail_dip", {"sleeper": 75.0, "depth_um": 20.0})
    kw = dict(z_gap=4.0, sleeper_cells=sleeper, sensor_sleeper=75, n_sleepers=100)
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), **kw)
    assert c.verdict == "rejected: the same kind of gap stays at 4 sleeper cells elsewhere on the ring - not one local defect"
    # one such gap left elsewhere is no pattern round the ring
    zB[[137, 162, 187]] = 0.0
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), **kw)
    assert c.verdict == "explains"
    # what it leaves within its own reach (sleepers 72-78) is its own gap, not elsewhere's
    zB[[171, 172, 176]] = 6.0
    d[[171, 172, 176]] = 1.0  # still 5 sigma off with it applied
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), **kw)
    assert not c.verdict.startswith("rejected: the same kind"), c.verdict


def test_a_local_defect_that_nudges_every_joint_is_judged_on_its_own_reach():
    # every rail joint softened (10 s): a clip "missing" at 71 took the joint gap at 72-73
    # and, nudging the ring's modes, moved the cells at the other joints (22-23, 47-48,
    # 97-98) a little too; counted as its own, those kept it "partly explained"
    sleeper = np.zeros(N, bool)
    sleeper[100:] = True  # cell 100 + k is sleeper k + 1
    near, far = [171, 172], [121, 122, 146, 147, 196, 197]
    zB = np.zeros(N)
    zB[near + far] = 6.0
    d = np.zeros(N)
    d[near], d[far] = 6.0, 1.0
    c = _cand("missing_clip", {"sleeper": 71.0})
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper,
          sensor_sleeper=75, n_sleepers=100)
    assert c.verdict == "rejected: the same kind of gap stays at 6 sleeper cells elsewhere on the ring - not one local defect"
    # one joint's gap alone (a clip lost there): explained
    zB[far], d[far] = 0.0, 0.0
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), z_gap=4.0, sleeper_cells=sleeper,
          sensor_sleeper=75, n_sleepers=100)
    assert c.verdict == "explains"


def test_a_local_defect_away_from_the_rail_sensor_is_not_placed_by_a_thin_spread_gap():
    # the same, the sensor's bands each below the threshold but the gap along the clip's
    # response well above it: "explained along its response" at 71 placed it by bands a
    # clip fewer anywhere would nudge
    sleeper, bands = np.zeros(N, bool), np.zeros(N, bool)
    sleeper[100:], bands[:100] = True, True
    zB, d = np.zeros(N), np.zeros(N)
    zB[:16] = d[:16] = 2.0  # 8 sigma along it
    kw = dict(z_gap=4.0, sleeper_cells=sleeper, band_cells=bands, sensor_sleeper=75, n_sleepers=100)
    c = _cand("missing_clip", {"sleeper": 71.0})
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), **kw)
    assert c.spread_z > 4.0 and c.verdict.startswith("rejected: it explains no gap at its own sleeper"), c.verdict
    c = _cand("missing_clip", {"sleeper": 75.0})
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), **kw)
    assert c.verdict == "explains"
    # at 71 with its own sleepers' cells (69-73) each under the threshold but 6.7 sigma
    # along its response there: it shows at its own sleeper
    zB[[168, 169, 170, 171, 172]] = d[[168, 169, 170, 171, 172]] = 3.0
    c = _cand("missing_clip", {"sleeper": 71.0})
    judge([c], [d], zB, zB - d, np.ones(N), np.ones(N, bool), **kw)
    assert c.site_z == pytest.approx(3.0 * 5**0.5) and not c.verdict.startswith("rejected"), c.verdict


def test_the_out_of_round_ring_response_is_quadratic_in_power_not_linear_in_db():
    """ring_out_of_round's response from its five runs at the top amplitude: a level
    whose power is quadratic in the local AoA variation (even in it where the creep
    force's own AoA is small) and a mean force linear in it are reproduced at every
    point of the (amplitude, phase) grid; scaling the dB change of the cos/sin runs
    linearly, as before, gets the sign wrong at the opposite phase."""
    import math

    from solver_bridge.effects import LIBRARY
    from twin.gap.diagnosis import RING_PHASES, Layout, _ring_response

    e = LIBRARY["ring_out_of_round"]
    hi = e.parameters[0].hi
    layout = Layout(["wheel1/dynamometer/Y"], ["wheel1/dynamometer/Y"], 100)
    grp = layout.groups()
    n = grp.size
    rng = np.random.default_rng(3)
    theta = rng.uniform(0, 2 * math.pi, n)  # each cell's place on the ring
    b, c = rng.uniform(-0.2, 0.2, n), rng.uniform(0.05, 0.6, n)  # per mrad, per mrad^2
    base = np.where(grp == 1, rng.uniform(-300, 300, n), rng.uniform(20, 60, n))

    def truth(a, ph):
        d = a * np.cos(2 * (theta - ph))  # mrad
        return np.where(grp == 1, base + 15.0 * d, base + 10 * np.log10(np.maximum(1 + b * d + c * d * d, 1e-9)))

    r = _ring_response(e, layout, base, [truth(hi, ph) for ph in RING_PHASES])
    for k in rng.choice(len(r.grid), 25, replace=False):
        p = r.grid[k]
        np.testing.assert_allclose(r.delta[k], truth(p["amplitude_mrad"], p["phase_rad"]) - base, atol=1e-9)
    # the old linear scaling, at the grid's top amplitude and the opposite phase
    lin = -(truth(hi, 0.0) - base)
    want = truth(hi, math.pi / 2) - base
    level = grp != 1
    assert np.mean(np.sign(lin[level]) != np.sign(want[level])) > 0.5


def test_a_second_effect_whose_response_overlaps_the_first_is_scored_with_the_first_refitted(monkeypatch):
    """Two effects whose responses overlap (cos 0.8): fitted first to the whole gap, the
    stronger one takes up the weaker's share along it, at a parameter off its own, and
    the weaker then scores under the threshold on what is left (a heavier guiding block or
    a wider fastening footprint lost beside a stronger effect in the bench's
    combinations). Scored with the first fitted again beside it, both are found, near
    their values."""
    import twin.gap.diagnosis as D
    from solver_bridge.effects import LIBRARY

    n = 600
    rng = np.random.default_rng(3)
    pA = np.abs(rng.standard_normal(n))
    pA /= np.linalg.norm(pA)
    q = rng.standard_normal(n)
    q -= (q @ pA) * pA
    q /= np.linalg.norm(q)
    pB = 0.8 * pA + 0.6 * q

    def response(name: str, vec: np.ndarray, scale: float):  # noqa: ANN202
        e = LIBRARY[name]
        p = e.parameters[0]
        xs = np.linspace(p.lo, p.hi, D.GRID)
        return D.Response(e, [{p.name: float(x)} for x in xs], np.stack([(x - p.lo) / (p.hi - p.lo) * scale * vec for x in xs]))

    resp = {"guiding_block_mass": response("guiding_block_mass", pA, 40.0),
            "frequency_dependent_damping": response("frequency_dependent_damping", pB, 12.0)}
    pa, pb = LIBRARY["guiding_block_mass"].parameters[0], LIBRARY["frequency_dependent_damping"].parameters[0]
    truth_a, truth_b = pa.lo + 0.5 * (pa.hi - pa.lo), pb.lo + 0.9 * (pb.hi - pb.lo)
    signal_ = 0.5 * 40.0 * pA + 0.9 * 12.0 * pB
    one, ok = np.ones(n), np.ones(n, bool)

    def found(sweeps: int) -> list[list[D.Candidate]]:
        monkeypatch.setattr(D, "BACKFIT_SWEEPS", sweeps)
        out = []
        for seed in range(20):
            r = np.random.default_rng(100 + seed)
            gA, gB = signal_ + r.standard_normal(n), signal_ + r.standard_normal(n)
            out.append(D._select(resp, gA, one, ok, gB, one, ok, n)[0])
        return out

    sweeps = D.BACKFIT_SWEEPS
    greedy = found(0)
    assert sum(len(s) == 2 for s in greedy) <= 10  # the failure this guards against
    joint = found(sweeps)
    assert all(sorted(c.name for c in s) == sorted(resp) for s in joint)
    a = np.array([next(c for c in s if c.name == "guiding_block_mass").params[pa.name] for s in joint])
    b = np.array([next(c for c in s if c.name == "frequency_dependent_damping").params[pb.name] for s in joint])
    assert abs(np.mean(a) - truth_a) < 0.05 * (pa.hi - pa.lo)
    assert abs(np.mean(b) - truth_b) < 0.15 * (pb.hi - pb.lo)
