"""CAN-style emulation of the rig's instruments for DAQ testing.

Each instrument becomes a smart CAN sensor: one message per instrument, a frame
counter byte, a status byte (bit 0: sensor fault, bit 1: value clipped), then its three
axes as 16-bit signed integers scaled to the sensor's measuring range (range / 32767
per bit, from the sensor list); classic CAN carries one sample per 8-byte frame, CAN FD
ten per 64-byte frame. The DBC (:func:`emulation_dbc`) is generated from the sensor set
and the layout, so a DAQ under test decodes with exactly what vtrack sends.

The sensors sample at ``rate_hz``, an integer fraction of the DAQ rate of the source
recording: the readings go through an order-8 Chebyshev anti-alias filter and are
decimated (``scipy.signal.decimate``), as a smart sensor's own converter would do.
Before anything is sent the bus load is checked (:mod:`sensors.can_bus_load`); a plan
that does not fit is refused with the figure and what would fit, never thinned out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from recordings.mcap_file import Recording
from sensors.can_bus_load import frame_layout, plan, refusal
from sensors.sensor_set import SensorSet, default_sensor_set

BASE_ID = 0x200
AXES = ("X", "Y", "Z")


@dataclass(frozen=True)
class CanSensor:
    message: str  # e.g. W1_DYN
    frame_id: int
    instrument: str
    scale: tuple[float, float, float]  # engineering units per bit, per axis
    unit: str


def can_sensors(sset: SensorSet | None = None) -> list[CanSensor]:
    """One CAN sensor per three-axis instrument of the sensor set (positions are not
    sensors and are not emulated)."""
    from sensors.instruments import instrument_of

    sset = sset or default_sensor_set()
    groups: dict[str, dict[str, Any]] = {}
    for s in sset.sensors:
        g = groups.setdefault(instrument_of(s), {})
        g[s.axis.upper()] = s
    out = []
    for i, (inst, g) in enumerate(sorted(groups.items())):
        if sorted(g) != list(AXES):
            continue
        first = g["X"]
        msg = first.name.rsplit("_", 1)[0]
        scale = tuple(float(g[a].calibration.range_v / g[a].calibration.sensitivity_v_per_unit / 32767) for a in AXES)
        out.append(CanSensor(msg, BASE_ID + i, inst, scale, first.unit))  # type: ignore[arg-type]
    return out


def emulation_dbc(sensors: list[CanSensor], fd: bool) -> str:
    spf, nbytes = frame_layout(3, fd)
    lines = ['VERSION ""', "", "NS_ :", "", "BS_:", "", "BU_: VTRACK_SENSORS", ""]
    for s in sensors:
        lines.append(f"BO_ {s.frame_id} {s.message}: {nbytes} VTRACK_SENSORS")
        lines.append(' SG_ COUNTER : 0|8@1+ (1,0) [0|255] "" Vector__XXX')
        lines.append(' SG_ STATUS : 8|8@1+ (1,0) [0|255] "" Vector__XXX')
        bit = 16
        for k in range(spf):
            for a, sc in zip(AXES, s.scale):
                lines.append(f" SG_ {a}{k} : {bit}|16@1- ({sc:.10g},0) [{-32768 * sc:.10g}|{32767 * sc:.10g}] "
                             f'"{s.unit}" Vector__XXX')
                bit += 16
        lines.append("")
    for s in sensors:
        lines.append(f'CM_ BO_ {s.frame_id} "{s.instrument}: {spf} sample(s) per frame, counter, status '
                     '(bit 0 fault, bit 1 clipped)";')
    if fd:
        lines.append('BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG","reserved",'
                     '"reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved",'
                     '"StandardCAN_FD","ExtendedCAN_FD";')
        lines.append('BA_DEF_DEF_ "VFrameFormat" "StandardCAN";')
        for s in sensors:
            lines.append(f'BA_ "VFrameFormat" BO_ {s.frame_id} 14;')
    return "\n".join(lines) + "\n"


def sensor_samples(rec: Recording, sensors: list[CanSensor], rate_hz: float) -> tuple[float, dict[str, NDArray]]:
    """Each sensor's samples at ``rate_hz`` (n x 3, engineering units) from a recording."""
    out = {}
    src_rate = None
    for s in sensors:
        if s.instrument not in rec.instruments:
            raise ValueError(f"{rec.path}: no instrument {s.instrument!r} to emulate")
        _t, v, _c = rec.read(s.instrument)
        src_rate = rec.instruments[s.instrument].rate_hz
        q = src_rate / rate_hz
        if abs(q - round(q)) > 1e-9 or round(q) < 1:
            raise ValueError(f"--rate {rate_hz:g} Hz must divide the recording's {src_rate:g} Hz")
        q = int(round(q))
        out[s.message] = signal.decimate(v, q, ftype="iir", axis=0, zero_phase=False) if q > 1 else v.copy()
    return float(src_rate or rate_hz), out


def frames(sensors: list[CanSensor], samples: dict[str, NDArray], rate_hz: float, fd: bool, db: Any):  # noqa: ANN401
    """(time_s, frame_id, payload) in time order."""
    spf, nbytes = frame_layout(3, fd)
    msgs = {s.message: db.get_message_by_name(s.message) for s in sensors}
    n = min(len(v) for v in samples.values())
    n -= n % spf
    for f in range(n // spf):
        t = f * spf / rate_hz
        for s in sensors:
            v = samples[s.message]
            data: dict[str, float] = {"COUNTER": f % 256}
            status = 0
            for k in range(spf):
                for j, a in enumerate(AXES):
                    lim = 32767 * s.scale[j]
                    x = float(v[f * spf + k, j])
                    if abs(x) > lim:
                        status |= 2
                        x = lim if x > 0 else -lim
                    data[f"{a}{k}"] = x
            data["STATUS"] = status
            yield t, s.frame_id, msgs[s.message].encode(data, scaling=True, strict=False)


@dataclass
class Faults:
    """Faults for DAQ testing, each switchable, all drawn from one seed.

    - ``drop``: probability that a frame is not sent (the receiver sees the counter jump)
    - ``bad_counter``: probability that a frame's counter byte has a flipped bit (a bit
      error the CRC of a real bus would catch: the DAQ must reject the frame or see an
      out-of-sequence counter)
    - ``stuck``: (message, start s, duration s): the sensor repeats its last sample
    - ``bus_off``: (start s, duration s): an error frame, then silence from every sensor
    - ``drift_ppm``: message -> clock error; that sensor's frames come (1 + ppm 1e-6)
      times slower (later) than nominal
    """

    drop: float = 0.0
    bad_counter: float = 0.0
    stuck: list[tuple[str, float, float]] = field(default_factory=list)
    bus_off: list[tuple[float, float]] = field(default_factory=list)
    drift_ppm: dict[str, float] = field(default_factory=dict)
    seed: int = 0

    @classmethod
    def parse(cls, specs: list[str], seed: int = 0) -> Faults:
        f = cls(seed=seed)
        for spec in specs:
            kind, _, arg = spec.partition("=")
            parts = arg.split(":")
            try:
                if kind in ("drop", "bad_counter"):
                    setattr(f, kind, float(arg))
                    if not 0.0 <= getattr(f, kind) <= 1.0:
                        raise ValueError
                elif kind == "stuck":
                    f.stuck.append((parts[0], float(parts[1]), float(parts[2])))
                elif kind == "bus_off":
                    f.bus_off.append((float(parts[0]), float(parts[1])))
                elif kind == "drift":
                    f.drift_ppm[parts[0]] = float(parts[1])
                else:
                    raise KeyError(kind)
            except KeyError:
                raise ValueError(f"--fault {spec}: unknown fault (drop, bad_counter, stuck, bus_off, drift)") from None
            except (ValueError, IndexError):
                raise ValueError(f"--fault {spec}: expected drop=P, bad_counter=P, stuck=MSG:START:DUR, "
                                 "bus_off=START:DUR or drift=MSG:PPM") from None
        return f


def _with_faults(stream, sensors: list[CanSensor], samples: dict[str, NDArray], rate_hz: float, fd: bool,
                 faults: Faults, db: Any):  # noqa: ANN001, ANN202
    """The frame stream with the faults applied: (time, id, payload, is_error_frame)."""
    rng = np.random.default_rng(faults.seed)
    spf, _nb = frame_layout(3, fd)
    for msg, t0, dur in faults.stuck:  # the sensor repeats its last value: done on the samples
        v = samples[msg]
        a, b = int(round(t0 * rate_hz)), int(round((t0 + dur) * rate_hz))
        if 0 < a < len(v):
            v[a:b] = v[a - 1]
    by_id = {s.frame_id: s.message for s in sensors}
    errored = set()
    for t, fid, payload in stream(sensors, samples, rate_hz, fd, db):
        name = by_id[fid]
        t = t * (1.0 + 1e-6 * faults.drift_ppm.get(name, 0.0))
        off = next(((a, d) for a, d in faults.bus_off if a <= t < a + d), None)
        if off is not None:
            if off not in errored:
                errored.add(off)
                yield t, 0, b"", True
            continue
        if faults.drop and rng.random() < faults.drop:
            continue
        if faults.bad_counter and rng.random() < faults.bad_counter:
            payload = bytes([payload[0] ^ (1 << int(rng.integers(0, 8)))]) + payload[1:]
        yield t, fid, payload, False


def run_emulation(source: Path, interface: str, channel: str, fd: bool, rate_hz: float, bitrate: float,
                  data_bitrate: float, log: Path | None, realtime: bool = True, sset: SensorSet | None = None,
                  max_load: float = 0.8, faults: Faults | None = None) -> dict[str, Any]:
    import can
    import cantools

    sensors = can_sensors(sset)
    p = plan([(s.instrument, 3) for s in sensors], rate_hz, fd, bitrate, data_bitrate if fd else None, max_load)
    if not p["fits"]:
        raise ValueError(refusal(p))
    db = cantools.database.load_string(emulation_dbc(sensors, fd), database_format="dbc")
    with Recording(source) as rec:
        _src, samples = sensor_samples(rec, sensors, rate_hz)
    kw: dict[str, Any] = {"interface": interface, "channel": channel}
    if interface == "udp_multicast":
        kw.update(fd=fd, hop_limit=1)
    elif interface == "virtual":
        kw.update(receive_own_messages=False)
    bus = can.Bus(**kw)
    writer = None
    if log is not None:
        writer = can.BLFWriter(str(log)) if log.suffix.lower() == ".blf" else can.ASCWriter(str(log))
    n = 0
    n_err = 0
    t0 = time.monotonic()
    late = 0.0
    stream = _with_faults(frames, sensors, samples, rate_hz, fd, faults or Faults(), db)
    # drifting clocks reorder frames in time: send in time order
    if faults is not None and faults.drift_ppm:
        stream = iter(sorted(stream, key=lambda x: x[0]))
    try:
        for t, fid, payload, is_error in stream:
            if realtime:
                due = t0 + t
                now = time.monotonic()
                if due > now:
                    time.sleep(due - now)
                late = max(late, time.monotonic() - due)
            if is_error:
                m = can.Message(timestamp=t, is_error_frame=True, is_extended_id=False, is_fd=fd)
                n_err += 1
            else:
                m = can.Message(timestamp=t, arbitration_id=fid, is_extended_id=False, data=payload, is_fd=fd,
                                bitrate_switch=fd, dlc=len(payload))
            bus.send(m)
            if writer is not None:
                writer.on_message_received(m)
            n += 1
    finally:
        if writer is not None:
            writer.stop()
        bus.shutdown()
    return {"frames": n - n_err, "error_frames": n_err, "load": p["load"], "plan": p, "max_late_s": late,
            "wall_s": time.monotonic() - t0}
