"""The rolling run of a twin with effects switched on: the re-analysed track (stiffer
pads, a clip or a sleeper's support lost, frequency-dependent parts, another footprint),
the changed wheel, roughness or rail geometry, the AoA round the ring - the physics the
solver backend, ``vtrack simulate`` and the gap diagnosis all run, before any sensor.

The reduced track of a configuration is loaded once per process and kept: a sweep of
effects re-analyses it (about 2 s) instead of re-building it (about 100 s).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver_bridge.effects import TwinChange
from solver_bridge.rolling import RollingInputs, RollingRun

_BASE: dict[str, Any] = {}


def base_track(inputs: RollingInputs):  # noqa: ANN201
    """(model, reduced track) of the inputs' own track, cached in the process."""
    from solver_bridge.track_modal import basis_path, modal_track
    from solver_bridge.track_model import assembled

    sim = inputs.simulation
    key = str(basis_path(inputs.track, sim.modal_fmax_hz, sim.rail_share_min, sim.keep_all_below_hz))
    if key not in _BASE:
        model = assembled(inputs.track)
        _BASE.clear()  # one configuration at a time: a basis is ~100 MB
        _BASE[key] = (model, modal_track(model, sim.modal_fmax_hz, sim.rail_share_min,
                                         keep_below_hz=sim.keep_all_below_hz))
    return _BASE[key]


def changed_track(ch: TwinChange):  # noqa: ANN201
    """The reduced track with the change's track effects (None: the baseline's own)."""
    from solver_bridge.reanalysis import modal_part, reanalyse
    from solver_bridge.track_model import assemble

    model, tr = base_track(ch.inputs)
    if not (ch.track_increments or ch.unclipped or ch.zeta_scale):
        return None
    dk = np.zeros((tr.n_modes, tr.n_modes))
    dc = np.zeros_like(dk)
    for inc in ch.track_increments:
        a, b = inc(tr, model)
        dk += a
        dc += b
    if ch.unclipped:
        layout = ch.inputs.track.layout
        keep = tuple(s for s in layout.clipped_sleepers if s not in ch.unclipped)
        m2 = assemble(ch.inputs.track.with_clips(keep))
        parts = ("fastening_clipped", "fastening_unclipped")
        dk += modal_part(tr, sum(m2.K[p] for p in parts) - sum(model.K[p] for p in parts))
        dc += modal_part(tr, sum(m2.C[p] for p in parts) - sum(model.C[p] for p in parts))
    # the changed track is run, never re-analysed again: no rows at the resilient DOFs
    out = reanalyse(tr, dk, dc, resilient=False) if (ch.track_increments or ch.unclipped) else tr
    if ch.zeta_scale is not None:
        out = dataclasses.replace(out, zeta=out.zeta * ch.zeta_scale(out.omega), damping_matrix=None)
    return out


@dataclass
class PhysicalRun:
    """The solver's arrays of a whole run (simulation rate), before any sensor."""

    arrays: dict[str, NDArray[np.float64]]
    fs_hz: float


def rail_static_flexibility(tr) -> NDArray[np.float64]:  # noqa: ANN001
    """Vertical static flexibility (m/N) at every rail node (the reduced track's rows),
    from the kept modes and the residual flexibility of those above them."""
    from solver_bridge.track_modal import RESIDUAL_BAND, head_node_order

    phi = tr.rail_shapes[:, 2, :]  # (rail node, mode), vertical
    flex = np.einsum("nm,m->n", phi**2, 1.0 / tr.omega**2)
    if tr.residual is not None:
        flex[head_node_order(tr.rail_arc_m, tr.residual.shape[0])] += tr.residual[:, RESIDUAL_BAND, 2, 2]
    return flex


def rail_flexibility_at(tr, arcs_m: NDArray[np.float64]) -> NDArray[np.float64]:  # noqa: ANN001
    """The vertical static flexibility (m/N) at the rail node nearest each arc (m)."""
    flex = rail_static_flexibility(tr)
    d = np.abs(np.mod(tr.rail_arc_m[None, :] - np.asarray(arcs_m)[:, None] + 0.5 * tr.circumference_m,
                      tr.circumference_m) - 0.5 * tr.circumference_m)
    return flex[np.argmin(d, axis=1)]


def support_variation_profile(ch: TwinChange, tr) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:  # noqa: ANN001
    """Chaar & Berg's sleeper-passing support variation as the rail-top irregularity it
    is equivalent to: the wheel under the preload P deflects P w_s at a sleeper, and
    P w_s / ratio between, raised-cosine in the span; the extra deflection is a dip of
    P w_s (1/ratio - 1) (1 - cos 2 pi xi) / 2 (xi: position in the span, 0 at a sleeper)."""
    lay = ch.inputs.track.layout
    spans = np.asarray(lay.spans_m(), float)
    starts = np.concatenate([[0.0], np.cumsum(spans)[:-1]])
    circ = float(spans.sum())
    w_s = float(np.mean(rail_flexibility_at(tr, starts)))
    amp = ch.inputs.condition.preload_n * w_s * (1.0 / float(ch.support_between_ratio) - 1.0)
    prev = ch.rail_profile_change

    def profile(arc):  # noqa: ANN001, ANN202
        a = np.mod(arc, circ)
        j = np.clip(np.searchsorted(starts, a, side="right") - 1, 0, spans.size - 1)
        xi = (a - starts[j]) / spans[j]
        return -amp * 0.5 * (1.0 - np.cos(2 * np.pi * xi)) + (0.0 if prev is None else prev(arc))

    return profile


def prepared_run(ch: TwinChange, duration_s: float, energy: bool = False) -> RollingRun:
    """A :class:`~solver_bridge.rolling.RollingRun` with the change's physics effects."""
    if not ch.physics_changed:
        return RollingRun(ch.inputs, duration_s=duration_s, energy=energy)
    _model, tr = base_track(ch.inputs)
    track = changed_track(ch)
    profile = ch.rail_profile_change
    if ch.support_between_ratio is not None:
        profile = support_variation_profile(ch, track if track is not None else tr)
    return RollingRun(ch.inputs, duration_s=duration_s, energy=energy, track=track if track is not None else tr,
                      aoa_variation=ch.aoa_variation, rail_profile_change=profile)


def run_physics(ch: TwinChange, duration_s: float) -> PhysicalRun:
    """The whole run's solver arrays, cut into the blocks every rolling run uses
    (:data:`solver_bridge.rolling.BLOCK_SAMPLES`)."""
    from solver_bridge.state_wire import block_arrays

    rr = prepared_run(ch, duration_s)
    parts: dict[str, list[NDArray]] = {}
    for b in rr.blocks(duration_s):
        for k, v in block_arrays(b, ch.inputs.track.layout.sensor_sleeper).items():
            parts.setdefault(k, []).append(v)
    return PhysicalRun({k: np.concatenate(v) for k, v in parts.items()}, rr.fs)
