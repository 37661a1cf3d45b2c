"""Solver state blocks -> the rig's messages: one :class:`~recordings.block_schema.Block`
per instrument per block, with per-instrument sequence numbers, plus each wheel's
position stream at the DAQ rate. Shared by ``vtrack run`` (bus and recording) and the
in-process :func:`twin.simulated_recording.record_simulation`, so both produce the same
messages."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from recordings.block_schema import Block
from sensors.instruments import Instruments
from solver_bridge.rolling import nearest_sleeper


class RigStream:
    def __init__(self, instruments: Instruments, run: str, spans_m: NDArray[np.float64]) -> None:
        self.ins = instruments
        self.run = run
        self.circ = float(np.sum(spans_m))
        self.sleeper_arc = np.concatenate([[0.0], np.cumsum(spans_m)[:-1]])
        self.sequences: dict[str, int] = {}
        self.first_in = 0  # solver samples consumed so far

    def blocks(self, arrays: dict[str, NDArray[np.float64]]) -> list[Block]:
        """The messages for the next consecutive solver block."""
        n_in = len(arrays["t"])
        out = [Block(b.instrument, self.run, 0, b.first_sample, b.t0_s, b.rate_hz, b.channels, b.units, b.values,
                     b.clipped) for b in self.ins.process(arrays)]
        first_out = out[0].first_sample
        dec, rate = self.ins.bank.decimation, self.ins.rate
        start = (-self.first_in) % dec  # the DAQ keeps solver samples first_in % dec == 0 (phase 0)
        for k in (1, 2):
            p = arrays[f"w{k}_position"][start::dec]
            arc = np.mod(p, self.circ)
            vals = np.column_stack([arc, nearest_sleeper(arc, self.sleeper_arc, self.circ), np.floor(p / self.circ)])
            out.append(Block(f"wheel{k}/position", self.run, 0, first_out, first_out / rate, rate, ("arc", "sleeper", "lap"),
                             ("m", "1", "1"), vals.astype(float), np.zeros(vals.shape, bool)))
        for b in out:
            b.sequence = self.sequences.get(b.instrument, 0)
            self.sequences[b.instrument] = b.sequence + 1
        self.first_in += n_in
        return out
