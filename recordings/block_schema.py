"""One message = one block of one instrument: the protobuf schema and its codec.

The schema is built here from a descriptor (no ``protoc`` needed) and written into
every MCAP file as a ``FileDescriptorSet``, so any protobuf-aware tool (Foxglove,
``mcap cat --json``) decodes the messages without vtrack. The same bytes travel on the
bus and go into the file. The layout is documented in ``recordings/FORMAT.md``.

Sample values are little-endian float64, sample-major (n_samples x n_channels), in a
``bytes`` field: filling a ``repeated double`` from numpy runs at tens of MB/s, a
``bytes`` field at memcpy speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from numpy.typing import NDArray

SCHEMA_NAME = "vtrack.InstrumentBlock"
SCHEMA_ENCODING = "protobuf"
MESSAGE_ENCODING = "protobuf"

_FIELDS = [
    # name, number, type, label
    ("instrument", 1, "TYPE_STRING", "LABEL_OPTIONAL"),
    ("run", 2, "TYPE_STRING", "LABEL_OPTIONAL"),
    ("sequence", 3, "TYPE_UINT64", "LABEL_OPTIONAL"),
    ("first_sample", 4, "TYPE_UINT64", "LABEL_OPTIONAL"),
    ("t0_s", 5, "TYPE_DOUBLE", "LABEL_OPTIONAL"),
    ("rate_hz", 6, "TYPE_DOUBLE", "LABEL_OPTIONAL"),
    ("channels", 7, "TYPE_STRING", "LABEL_REPEATED"),
    ("units", 8, "TYPE_STRING", "LABEL_REPEATED"),
    ("n_samples", 9, "TYPE_UINT32", "LABEL_OPTIONAL"),
    ("values", 10, "TYPE_BYTES", "LABEL_OPTIONAL"),
    ("clipped", 11, "TYPE_BYTES", "LABEL_OPTIONAL"),
    ("source", 12, "TYPE_STRING", "LABEL_OPTIONAL"),
]


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(name="vtrack/instrument_block.proto", package="vtrack", syntax="proto3")
    msg = fd.message_type.add(name="InstrumentBlock")
    for name, number, typ, label in _FIELDS:
        msg.field.add(name=name, number=number, type=getattr(descriptor_pb2.FieldDescriptorProto, typ),
                      label=getattr(descriptor_pb2.FieldDescriptorProto, label), json_name=name)
    return fd


_FD = _file_descriptor()
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(_FD)
InstrumentBlockMessage = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(SCHEMA_NAME))


def schema_bytes() -> bytes:
    """The ``FileDescriptorSet`` that MCAP stores as the channel schema's data."""
    return descriptor_pb2.FileDescriptorSet(file=[_FD]).SerializeToString()


@dataclass
class Block:
    """A decoded message: one instrument's samples for one block, SI units."""

    instrument: str
    run: str
    sequence: int
    first_sample: int
    t0_s: float
    rate_hz: float
    channels: tuple[str, ...]
    units: tuple[str, ...]
    values: NDArray[np.float64]  # (n_samples, n_channels)
    clipped: NDArray[np.bool_]  # (n_samples, n_channels)
    source: str = "simulated"

    @property
    def t_s(self) -> NDArray[np.float64]:
        """Sample times, s since the start of the run."""
        return (self.first_sample + np.arange(self.values.shape[0])) / self.rate_hz


class BlockDecodeError(ValueError):
    """Bytes that are not a well-formed instrument block."""


def encode(b: Block) -> bytes:
    v = np.ascontiguousarray(b.values, dtype="<f8")
    if v.ndim != 2 or v.shape[1] != len(b.channels) or len(b.units) != len(b.channels):
        raise ValueError(f"{b.instrument}: values {v.shape} do not match {len(b.channels)} channels / {len(b.units)} units")
    clip = np.asarray(b.clipped, dtype=bool)
    m = InstrumentBlockMessage(
        instrument=b.instrument, run=b.run, sequence=int(b.sequence), first_sample=int(b.first_sample),
        t0_s=float(b.t0_s), rate_hz=float(b.rate_hz), channels=list(b.channels), units=list(b.units),
        n_samples=v.shape[0], values=v.tobytes(), clipped=clip.astype(np.uint8).tobytes() if clip.any() else b"",
        source=b.source,
    )
    return m.SerializeToString()


def decode(data: bytes) -> Block:
    m = InstrumentBlockMessage()
    try:
        m.ParseFromString(data)
    except Exception as exc:  # protobuf raises its own DecodeError
        raise BlockDecodeError(f"not an instrument block ({exc})") from None
    nc = len(m.channels)
    n = int(m.n_samples)
    if nc == 0 or len(m.values) != 8 * n * nc:
        raise BlockDecodeError(f"{m.instrument or '?'}: {len(m.values)} value bytes for {n} samples x {nc} channels")
    values = np.frombuffer(m.values, dtype="<f8").reshape(n, nc)
    if m.clipped:
        if len(m.clipped) != n * nc:
            raise BlockDecodeError(f"{m.instrument}: {len(m.clipped)} clip flags for {n} x {nc} values")
        clipped = np.frombuffer(m.clipped, dtype=np.uint8).reshape(n, nc).astype(bool)
    else:
        clipped = np.zeros((n, nc), dtype=bool)
    return Block(m.instrument, m.run, int(m.sequence), int(m.first_sample), float(m.t0_s), float(m.rate_hz),
                 tuple(m.channels), tuple(m.units), values, clipped, m.source or "simulated")
