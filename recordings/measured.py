"""Measured signals between a DAQ export and the rig recording format.

:class:`Signals` is what every importer produces (and every exporter takes): named
channels sampled at one rate, each with the unit the file gave. :func:`write_recording`
maps them with a :class:`~recordings.channel_map.ChannelMap` onto the rig's
instruments and writes the MCAP file, ``source: measured``; it writes to a temporary
name and renames at the end, so a failed import leaves nothing that looks complete.
:func:`signals_of_recording` is the way back (for exports and round trips).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from recordings.block_schema import Block, encode
from recordings.channel_map import ChannelMap, MapError, rig_name_of
from recordings.mcap_file import Recording, RecordingWriter, channel_metadata, run_metadata

BLOCK_S = 0.1


class ImportError_(ValueError):
    """A source file that cannot be imported (message: file and position)."""


@dataclass
class Signals:
    rate_hz: float
    channels: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    units: dict[str, str | None] = field(default_factory=dict)
    t0_s: float = 0.0
    start_time_ns: int = 0

    @property
    def n(self) -> int:
        return len(next(iter(self.channels.values()))) if self.channels else 0


def write_recording(sig: Signals, cmap: ChannelMap, out: Path, source_file: str, rig: str = "vtrack1",
                    run: str = "measured", condition: dict[str, float] | None = None) -> dict[str, int]:
    """Map and write; returns samples per instrument."""
    groups: dict[str, dict[int, tuple[str, NDArray[np.float64], str]]] = {}
    for name, x in sig.channels.items():
        rule = cmap.rule_for(name, sig.units.get(name), f"{source_file}: channel {name!r}")
        if rule is None:
            continue
        if not np.all(np.isfinite(x)):
            i = int(np.flatnonzero(~np.isfinite(x))[0])
            raise ImportError_(f"{source_file}: channel {name!r}, sample {i}: NaN or infinite value")
        g = groups.setdefault(rule.target.instrument, {})
        if rule.target.column in g:
            raise MapError(f"{source_file}: channels {g[rule.target.column][0]!r} and {name!r} both map to {rule.target.name}")
        g[rule.target.column] = (rule.target.name, rule.to_si(np.asarray(x, float)), rule.target.si_unit)
    if not groups:
        raise MapError(f"{source_file}: no channel maps to a rig instrument (names like W1_DYN_Z, or give --map)")
    cond = dict(condition or {})
    cond.update(cmap.condition)
    meta = {"vtrack.run": run_metadata(run, rig, "measured", sig.start_time_ns, source_file=source_file,
                                       condition=json.dumps(cond), effects=json.dumps([]))}
    tmp = out.with_name(out.name + ".part")
    counts: dict[str, int] = {}
    step = max(1, int(round(BLOCK_S * sig.rate_hz)))
    try:
        with RecordingWriter(tmp, meta) as w:
            n = sig.n
            first0 = int(round(sig.t0_s * sig.rate_hz))
            for seq, a in enumerate(range(0, n, step)):
                for inst, cols in sorted(groups.items()):
                    order = sorted(cols)
                    vals = np.column_stack([cols[c][1][a:a + step] for c in order])
                    b = Block(inst, run, seq, first0 + a, (first0 + a) / sig.rate_hz, sig.rate_hz,
                              tuple(cols[c][0] for c in order), tuple(cols[c][2] for c in order), vals,
                              np.zeros(vals.shape, bool), source="measured")
                    w.write(inst, encode(b), sig.start_time_ns + int(round(b.t0_s * 1e9)), channel_metadata(b))
                    counts[inst] = counts.get(inst, 0) + vals.shape[0]
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return counts


def signals_of_recording(path: str | Path) -> Signals:
    """All instruments of a recording at one rate, as rig-named channels (SI units)."""
    with Recording(path) as rec:
        rates = {i.rate_hz for i in rec.instruments.values()}
        if len(rates) != 1:
            raise ValueError(f"{path}: instruments at several rates {sorted(rates)}: export them one rate at a time")
        rate = rates.pop()
        sig = Signals(rate, start_time_ns=rec.start_ns)
        t0 = None
        for inst, info in sorted(rec.instruments.items()):
            t, v, _c = rec.read(inst)
            t0 = t[0] if t0 is None else t0
            for j, ch in enumerate(info.channels):
                name = ch if ch and "_" in ch and not inst.endswith("/position") else rig_name_of(inst, j, len(info.channels))
                sig.channels[name] = v[:, j]
                sig.units[name] = info.units[j] if j < len(info.units) else None
        sig.t0_s = float(t0 or 0.0)
        lengths = {len(x) for x in sig.channels.values()}
        if len(lengths) != 1:
            raise ValueError(f"{path}: instruments of different lengths {sorted(lengths)}")
        return sig
