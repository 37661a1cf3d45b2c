"""What an effect sweep reuses between its runs: the assembled model, the projections of
whole parts, a local change's own rows - the same numbers as building each afresh."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solver_bridge.track_model import assemble, assembled, node_dofs


@pytest.fixture(scope="module")
def base():
    from solver_bridge.effect_run import base_track
    from twin.config import load_config

    return base_track(load_config(None).rolling_inputs())


def _equal(a: sp.spmatrix, b: sp.spmatrix) -> bool:
    d = (a - b).tocoo()
    return a.shape == b.shape and not np.any(d.data)


def test_an_assembled_track_is_shared_and_equals_a_fresh_assembly(base):
    model, _tr = base
    p = model.params
    assert assembled(p) is assembled(p)
    fresh = assemble(p)
    for part, k in assembled(p).K.items():
        assert _equal(k, fresh.K[part]), part
    other = p.with_clips(p.layout.clipped_sleepers[1:])
    assert assembled(other) is not assembled(p)
    assert not _equal(assembled(other).K["fastening_clipped"], fresh.K["fastening_clipped"])


def test_a_local_change_projects_as_the_whole_product(base):
    """One sleeper's pad (a lost support) takes the short path over its own rows; the
    result is the dense product over every resilient DOF to round-off."""
    from solver_bridge.reanalysis import modal_part

    model, tr = base
    mask = np.zeros(model.ndof)
    mask[np.concatenate([node_dofs(int(n)) for n in model.mesh.sleeper_nodes[40]])] = 1.0
    P = sp.diags(mask)
    local = P @ model.K["pad"] @ P
    R, S = tr.resilient_dofs, tr.resilient_shapes
    full = S.T @ (sp.csr_matrix(local)[R][:, R] @ S)
    got = modal_part(tr, local)
    assert np.abs(full).max() > 0
    np.testing.assert_allclose(got, full, rtol=0, atol=1e-12 * np.abs(full).max())
    with pytest.raises(ValueError, match="outside the pads"):
        modal_part(tr, model.K["rail"])


def test_a_parts_projection_is_kept_per_track(base):
    from solver_bridge.reanalysis import modal_part, parts_modal, reanalyse

    model, tr = base
    parts = ("fastening_clipped", "fastening_unclipped")
    first = parts_modal(tr, model, "K", parts)
    assert parts_modal(tr, model, "K", parts) is first
    np.testing.assert_array_equal(first, modal_part(tr, model.K[parts[0]] + model.K[parts[1]]))
    np.testing.assert_array_equal(parts_modal(tr, model, "C", ("pad",)), modal_part(tr, model.C["pad"]))
    other = reanalyse(tr, 0.5 * parts_modal(tr, model, "K", ("pad",)))
    assert not np.allclose(parts_modal(other, model, "K", parts), first)


def test_a_track_only_run_keeps_no_resilient_rows(base):
    from solver_bridge.reanalysis import modal_part, parts_modal, reanalyse

    model, tr = base
    dk = 0.5 * parts_modal(tr, model, "K", ("pad",))
    kept, run_only = reanalyse(tr, dk), reanalyse(tr, dk, resilient=False)
    np.testing.assert_array_equal(kept.rail_shapes, run_only.rail_shapes)
    np.testing.assert_array_equal(kept.omega, run_only.omega)
    assert run_only.resilient_shapes is None and run_only.resilient_dofs is None
    with pytest.raises(ValueError, match="no resilient-DOF rows"):
        modal_part(run_only, model.K["pad"])
