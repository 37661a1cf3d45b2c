"""Bus-load arithmetic for CAN classic and CAN FD, worst case (maximum bit stuffing).

Classic frame, 11-bit identifier, n data bytes: 47 + 8 n bits, of which the 34 + 8 n
from start-of-frame to the end of the CRC are stuffed, at worst one stuff bit per four
(ISO 11898-1): 8 data bytes -> 135 bits.

FD frame, 11-bit identifier, bit-rate switch: at the nominal rate the arbitration field
(SOF .. BRS, 17 bits, 4 stuff bits at worst) and the tail (ACK, delimiter, EOF,
intermission: 12 bits); at the data rate ESI, DLC and the data (5 + 8 n bits, dynamic
stuffing at worst one per four), the stuff-bit count (4 bits + 1 fixed stuff bit), the
CRC (17 bits up to 16 data bytes, 21 above) with its fixed stuff bits (one per four)
and the CRC delimiter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def classic_frame_bits(n_bytes: int) -> int:
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0-8 bytes, not {n_bytes}")
    stuffed = 34 + 8 * n_bytes
    return 47 + 8 * n_bytes + (stuffed - 1) // 4


def fd_frame_time_s(n_bytes: int, nominal_bps: float, data_bps: float) -> float:
    if n_bytes not in FD_LENGTHS:
        raise ValueError(f"a CAN FD frame carries one of {FD_LENGTHS} bytes, not {n_bytes}")
    arb = 17 + 4
    tail = 12
    crc = 17 if n_bytes <= 16 else 21
    data = (5 + 8 * n_bytes) + (5 + 8 * n_bytes) // 4 + 5 + crc + math.ceil(crc / 4) + 1
    return (arb + tail) / nominal_bps + data / data_bps


@dataclass(frozen=True)
class StreamPlan:
    """One instrument's frames: samples per frame and frame length."""

    instrument: str
    sample_rate_hz: float
    samples_per_frame: int
    frame_bytes: int

    @property
    def frames_per_s(self) -> float:
        return self.sample_rate_hz / self.samples_per_frame


def frame_layout(n_axes: int, fd: bool, bits_per_value: int = 16) -> tuple[int, int]:
    """(samples per frame, frame bytes): a counter byte, a status byte, then whole
    samples of all axes; classic: one sample in 8 bytes; FD: as many as 64 bytes hold."""
    per_sample = n_axes * bits_per_value // 8
    if not fd:
        if 2 + per_sample > 8:
            raise ValueError(f"{n_axes} axes of {bits_per_value} bits do not fit a classic frame with counter and status")
        return 1, 8
    k = (64 - 2) // per_sample
    need = 2 + k * per_sample
    return k, next(n for n in FD_LENGTHS if n >= need)


def bus_load(plans: list[StreamPlan], fd: bool, nominal_bps: float, data_bps: float | None = None) -> float:
    """Fraction of the bus time the frames take (1.0 = saturated)."""
    if fd:
        return sum(p.frames_per_s * fd_frame_time_s(p.frame_bytes, nominal_bps, data_bps or nominal_bps) for p in plans)
    return sum(p.frames_per_s * classic_frame_bits(p.frame_bytes) / nominal_bps for p in plans)


def plan(instruments: list[tuple[str, int]], sample_rate_hz: float, fd: bool, nominal_bps: float,
         data_bps: float | None = None, max_load: float = 0.8) -> dict:
    """The load of the requested streams and, if above ``max_load``, what would fit:
    the least decimation, the FD alternative, or the instruments that fit as they are."""
    plans = []
    for name, n_axes in instruments:
        k, nb = frame_layout(n_axes, fd)
        plans.append(StreamPlan(name, sample_rate_hz, k, nb))
    load = bus_load(plans, fd, nominal_bps, data_bps)
    out = {"fd": fd, "nominal_bps": nominal_bps, "data_bps": data_bps if fd else None, "sample_rate_hz": sample_rate_hz,
           "load": load, "max_load": max_load, "fits": load <= max_load,
           "streams": [{"instrument": p.instrument, "samples_per_frame": p.samples_per_frame,
                        "frame_bytes": p.frame_bytes, "frames_per_s": p.frames_per_s} for p in plans]}
    if load > max_load:
        dec = math.ceil(load / max_load)
        out["decimation_to_fit"] = dec
        out["rate_to_fit_hz"] = sample_rate_hz / dec
        fitting, acc = [], 0.0
        for p in plans:
            one = bus_load([p], fd, nominal_bps, data_bps)
            if acc + one <= max_load:
                fitting.append(p.instrument)
                acc += one
        out["instruments_that_fit"] = fitting
        if not fd:
            alt = plan(instruments, sample_rate_hz, True, nominal_bps, max(2e6, nominal_bps), max_load)
            out["fd_load_at_2mbps"] = alt["load"]
    return out


def refusal(p: dict) -> str:
    """One line for a plan that does not fit."""
    kind = (f"CAN FD {p['nominal_bps'] / 1e6:g}/{p['data_bps'] / 1e6:g} Mbit/s" if p["fd"]
            else f"classic CAN {p['nominal_bps'] / 1e6:g} Mbit/s")
    s = (f"{len(p['streams'])} instruments at {p['sample_rate_hz']:g} Hz load {kind} to {100 * p['load']:.0f} % "
         f"(limit {100 * p['max_load']:.0f} %): decimate by {p['decimation_to_fit']} "
         f"(to {p['rate_to_fit_hz']:g} Hz)")
    if p.get("instruments_that_fit"):
        s += f", or send only {', '.join(p['instruments_that_fit'])}"
    if "fd_load_at_2mbps" in p:
        s += f", or use CAN FD (2 Mbit/s data: {100 * p['fd_load_at_2mbps']:.0f} %)"
    return s
