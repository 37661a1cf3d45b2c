"""One run's instrument signals as the gap diagnosis uses them, from a rig recording
(MCAP, measured or simulated) or straight from the twin's instrument blocks.

Channels are named ``<instrument>/<axis>`` (``wheel1/dynamometer/Z``, ``track/s075/rail/Y``),
all at one DAQ rate; each wheel's arc on the ring and nearest sleeper come with them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

INSTRUMENTS = ("wheel1/dynamometer", "wheel2/dynamometer", "wheel1/axlebox", "wheel2/axlebox")
AXES = ("X", "Y", "Z")


class RecordError(ValueError):
    """A recording the diagnosis cannot use (the message names the file and what is wrong)."""


@dataclass
class Record:
    fs_hz: float
    channels: dict[str, NDArray[np.float64]]  # name -> (n,)
    arc_m: dict[int, NDArray[np.float64]]  # wheel -> arc on the ring (n,)
    sleeper: dict[int, NDArray[np.int64]]  # wheel -> nearest sleeper, 1-based (n,)
    condition: dict[str, Any] = field(default_factory=dict)
    source: str = "simulated"
    path: str = ""  # the file it came from, for messages

    @property
    def n(self) -> int:
        return next(iter(self.channels.values())).shape[0]

    @property
    def duration_s(self) -> float:
        return self.n / self.fs_hz

    def head(self, duration_s: float) -> "Record":
        """The first ``duration_s`` of the record (a streaming chain's shorter run with
        the same seeds gives these samples, bit for bit)."""
        n = int(round(duration_s * self.fs_hz))
        return Record(self.fs_hz, {k: v[:n] for k, v in self.channels.items()}, {k: v[:n] for k, v in self.arc_m.items()},
                      {k: v[:n] for k, v in self.sleeper.items()}, dict(self.condition), self.source, self.path)


def _axis_names(instrument: str, channels: tuple[str, ...]) -> list[str]:
    out = []
    for i, c in enumerate(channels):
        a = c.rsplit("_", 1)[-1].upper()
        out.append(a if a in AXES else AXES[i] if i < 3 else c)
    return out


def rail_instrument(names: list[str] | set[str]) -> str | None:
    rails = sorted(n for n in names if n.startswith("track/") and n.endswith("/rail"))
    return rails[0] if rails else None


def record_from_blocks(blocks: list[Any], condition: dict[str, Any] | None = None, source: str = "simulated") -> Record:
    """From :class:`recordings.block_schema.Block` s (a twin run's messages, any order)."""
    by: dict[str, list[Any]] = {}
    for b in blocks:
        by.setdefault(b.instrument, []).append(b)
    chans: dict[str, NDArray] = {}
    arc: dict[int, NDArray] = {}
    sl: dict[int, NDArray] = {}
    fs = None
    for inst, bl in by.items():
        bl.sort(key=lambda b: b.first_sample)
        v = np.concatenate([b.values for b in bl])
        fs = bl[0].rate_hz
        if inst.endswith("/position"):
            k = int(inst.split("/")[0].removeprefix("wheel"))
            arc[k] = v[:, 0]
            sl[k] = v[:, 1].astype(np.int64)  # 1-based
            continue
        if inst.endswith("_compensated"):
            continue
        for i, a in enumerate(_axis_names(inst, bl[0].channels)):
            chans[f"{inst}/{a}"] = v[:, i]
    return Record(float(fs or 0.0), chans, arc, sl, dict(condition or {}), source)


def load_record(path: str | Path) -> Record:
    """A rig recording (MCAP) for the diagnosis; one-line :class:`RecordError` on a
    file that is not one, or lacks what the diagnosis needs."""
    from recordings.mcap_file import Recording, RecordingError

    path = Path(path)
    if not path.exists():
        raise RecordError(f"{path}: no such recording")
    try:
        with Recording(path) as rec:
            meta = rec.metadata.get("vtrack.run", {})
            names = set(rec.instruments)
            need = [*INSTRUMENTS, "wheel1/position", "wheel2/position"]
            rail = rail_instrument(names)
            missing = [n for n in need if n not in names] + ([] if rail else ["track/sNNN/rail"])
            if missing:
                raise RecordError(f"{path}: channels missing for the diagnosis: {', '.join(missing)}")
            rates = {n: rec.instruments[n].rate_hz for n in [*need, rail]}
            if len(set(rates.values())) != 1:
                raise RecordError(f"{path}: instruments at different sample rates "
                                  f"({', '.join(f'{n} {r:g} Hz' for n, r in rates.items())}); the diagnosis needs "
                                  "one DAQ rate (resample on import)")
            blocks = [b for n in [*need, rail] for b in rec.blocks(n)]
    except RecordingError as exc:
        raise RecordError(str(exc)) from None
    cond_txt = meta.get("condition")
    if not cond_txt:
        raise RecordError(f"{path}: no operating condition in the recording (vtrack.run condition); import it "
                          "again with --condition preload_n=... --condition speed_m_per_s=... (see `vtrack gap`'s "
                          "keys in the README) or a [condition] table in the --map file")
    try:
        cond = json.loads(cond_txt)
    except json.JSONDecodeError:
        raise RecordError(f"{path}: operating condition is not JSON: {cond_txt[:60]!r}") from None
    r = record_from_blocks(blocks, cond, meta.get("source", "measured"))
    r.path = str(path)
    lens = {k: v.shape[0] for k, v in r.channels.items()}
    if len(set(lens.values())) != 1:
        raise RecordError(f"{path}: channels of different lengths ({min(lens.values())}..{max(lens.values())} samples)")
    for k, v in r.channels.items():
        if not np.all(np.isfinite(v)):
            raise RecordError(f"{path}: {k} holds NaN or infinite samples (first at sample "
                              f"{int(np.flatnonzero(~np.isfinite(v))[0])})")
    return r
