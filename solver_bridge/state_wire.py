"""The solver's physical state blocks on the wire: a sequence-numbered header and the
arrays of the ``vtrack simulate`` contract (``w{k}_contact_force``, ..., SI units).

Layout: uint32 little-endian header length, a JSON header ``{"seq", "run",
"first_sample", "fs", "arrays": [[name, dtype, shape], ...]}`` or a control header
(``{"seq", "run", "end": true}`` / ``{"seq", "run", "error": "..."}``), then the raw
C-order array bytes in header order.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver_bridge.rolling import N_WHEELS, Block


def block_arrays(b: Block, sensor_sleeper: int) -> dict[str, NDArray]:
    """A solver block as the named arrays of the simulate contract."""
    out: dict[str, NDArray] = {"t": b.t_s}
    for k in range(N_WHEELS):
        out[f"w{k + 1}_contact_force"] = b.contact_force_n[k]
        out[f"w{k + 1}_wheel_accel"] = b.wheel_accel_m_s2[k]
        out[f"w{k + 1}_axlebox_accel"] = b.axlebox_accel_m_s2[k]
        out[f"w{k + 1}_wheel_centre_accel"] = b.wheel_centre_accel_m_s2[k]
        out[f"w{k + 1}_position"] = b.position_m[k]
        out[f"w{k + 1}_penetration"] = b.penetration_m[k]
    out[f"rail_accel_s{sensor_sleeper:03d}"] = b.rail_accel_m_s2
    return out


def pack(header: dict[str, Any], arrays: dict[str, NDArray] | None = None) -> bytes:
    arrays = arrays or {}
    cs = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    h = dict(header, arrays=[[k, v.dtype.str, list(v.shape)] for k, v in cs.items()])
    hb = json.dumps(h).encode()
    return b"".join([struct.pack("<I", len(hb)), hb, *(v.tobytes() for v in cs.values())])


def unpack(data: bytes) -> tuple[dict[str, Any], dict[str, NDArray]]:
    if len(data) < 4:
        raise ValueError("state message shorter than its header length")
    (n,) = struct.unpack_from("<I", data, 0)
    header = json.loads(bytes(data[4:4 + n]))
    off = 4 + n
    arrays = {}
    for name, dt, shape in header.get("arrays", []):
        a = np.frombuffer(data, dtype=np.dtype(dt), count=int(np.prod(shape)), offset=off).reshape(shape)
        arrays[name] = a
        off += a.nbytes
    if off != len(data):
        raise ValueError(f"state message: {len(data) - off} bytes left after the arrays")
    return header, arrays
