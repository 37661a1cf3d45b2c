"""A simulated run straight to a rig recording, in-process (no bus): the same instrument
blocks and the same file layout as ``vtrack run --record``. For sweeps, comparisons
and the gap diagnosis, where many runs are made and nobody watches them live."""

from __future__ import annotations

import json
from pathlib import Path

from recordings.block_schema import encode
from recordings.mcap_file import RecordingWriter, channel_metadata, run_metadata
from solver_bridge.rolling import BLOCK_SAMPLES
from solver_bridge.state_wire import block_arrays
from twin.config import RigConfig, rig_metadata


def record_simulation(cfg: RigConfig, duration_s: float, out: str | Path, run: str = "sim",
                      block_samples: int | None = None, effects: dict | None = None) -> dict[str, int]:
    """Simulate ``duration_s`` and write the recording; returns samples per instrument."""
    import numpy as np

    from twin.rig_stream import RigStream

    stream = RigStream(cfg.instruments(), run, np.asarray(cfg.track.layout.spans_m(), float))
    from twin.gap.twin_run import rolling_run

    rr = rolling_run(cfg, duration_s)
    meta = {
        "vtrack.run": run_metadata(run, cfg.rig_name, "simulated", 0, duration_s=str(duration_s),
                                   effects=json.dumps(effects if effects is not None else cfg.effects), condition=json.dumps(cfg.condition.__dict__)),
        "vtrack.rig": rig_metadata(cfg),
    }
    counts: dict[str, int] = {}
    out = Path(out)
    tmp = out.with_name(out.name + ".part")
    with RecordingWriter(tmp, meta) as w:
        for b in rr.blocks(duration_s, block_samples or BLOCK_SAMPLES):
            for x in stream.blocks(block_arrays(b, cfg.track.layout.sensor_sleeper)):
                w.write(x.instrument, encode(x), int(round(x.t0_s * 1e9)), channel_metadata(x))
                counts[x.instrument] = counts.get(x.instrument, 0) + x.values.shape[0]
    tmp.replace(out)
    return counts
