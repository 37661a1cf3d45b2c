"""The rolling run of a twin with effects switched on: the re-analysed track (stiffer
pads, a clip or a sleeper's support lost, frequency-dependent parts, another footprint),
the changed wheel, roughness or rail geometry, the AoA round the ring - the physics the
solver backend, ``vtrack simulate`` and the gap diagnosis all run, before any sensor.

The reduced track of a configuration is loaded once per process and kept: a sweep of
effects re-analyses it (about 2 s) instead of re-building it (about 100 s).
"""

from __future__ import annotations

import dataclasses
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
    from solver_bridge.track_model import assemble

    sim = inputs.simulation
    key = str(basis_path(inputs.track, sim.modal_fmax_hz, sim.rail_share_min, sim.keep_all_below_hz))
    if key not in _BASE:
        model = assemble(inputs.track)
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
    out = reanalyse(tr, dk, dc) if (ch.track_increments or ch.unclipped) else tr
    if ch.zeta_scale is not None:
        out = dataclasses.replace(out, zeta=out.zeta * ch.zeta_scale(out.omega), damping_matrix=None)
    return out


@dataclass
class PhysicalRun:
    """The solver's arrays of a whole run (simulation rate), before any sensor."""

    arrays: dict[str, NDArray[np.float64]]
    fs_hz: float


def prepared_run(ch: TwinChange, duration_s: float, energy: bool = False) -> RollingRun:
    """A :class:`~solver_bridge.rolling.RollingRun` with the change's physics effects."""
    if not ch.physics_changed:
        return RollingRun(ch.inputs, duration_s=duration_s, energy=energy)
    _model, tr = base_track(ch.inputs)
    track = changed_track(ch)
    return RollingRun(ch.inputs, duration_s=duration_s, energy=energy, track=track if track is not None else tr,
                      aoa_variation=ch.aoa_variation, rail_profile_change=ch.rail_profile_change)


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
