"""The rig's sensor list: a TOML file a rig engineer would recognise.

One ``[[sensor]]`` table per channel, as on a channel list::

    [daq]
    sample_rate_hz = 25600.0

    [[sensor]]
    name = "W1_DYN_Z"          # channel name on the DAQ
    type = "dynamometer"       # dynamometer | accelerometer | rail_accelerometer
    location = "wheel1"        # wheel1 | wheel2 | axlebox1 | axlebox2 | sleeper75 (any sleeperNN)
    axis = "z"                 # x | y | z
    unit = "N"                 # engineering unit of the reading
    sensitivity_v_per_unit = 1e-3
    range_v = 10.0
    offset_v = 0.0
    noise_v_rms = 2e-5

Defaults (:func:`default_sensor_set`): the three dynamometer axes per wheel, the three
axle-box accelerometers per wheel and the 3D rail accelerometer at sleeper 75, with
rig-like sensitivities and ranges. Errors name the file, the sensor and the field.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from sensors.daq import ChannelCalibration, DAQSettings
from solver_bridge.schema import ParameterError, from_mapping, validate

SENSOR_TYPES = {"dynamometer": "N", "accelerometer": "m/s^2", "rail_accelerometer": "m/s^2"}
_LOCATION = re.compile(r"^(wheel[12]|axlebox[12]|sleeper\d{1,3})$")


class SensorFileError(ValueError):
    """A sensor list is unusable (the message names the file, sensor and field)."""


@dataclass(frozen=True)
class Sensor:
    name: str
    type: str
    location: str
    axis: str
    unit: str
    calibration: ChannelCalibration

    @property
    def wheel(self) -> int | None:
        m = re.match(r"^(?:wheel|axlebox)([12])$", self.location)
        return int(m.group(1)) if m else None

    @property
    def sleeper(self) -> int | None:
        m = re.match(r"^sleeper(\d+)$", self.location)
        return int(m.group(1)) if m else None

    @property
    def axis_index(self) -> int:
        return "xyz".index(self.axis)


@dataclass(frozen=True)
class SensorSet:
    daq: DAQSettings = field(default_factory=DAQSettings)
    sensors: tuple[Sensor, ...] = ()


def _sensor(name: str, typ: str, loc: str, axis: str, sens: float, rng: float, noise: float) -> Sensor:
    return Sensor(name, typ, loc, axis, SENSOR_TYPES[typ], ChannelCalibration(sens, 0.0, rng, noise))


def default_sensor_set() -> SensorSet:
    """Rig-like defaults: strain-gauge dynamometer 1 mV/N over +-10 V (+-10 kN), IEPE
    axle-box accelerometers 1 mV/(m/s^2) over +-5 V (+-500 g), the rail's triaxial
    accelerometer 0.5 mV/(m/s^2) over +-5 V; noise floors of a few tens of uV."""
    out = []
    for k in (1, 2):
        for ax in "xyz":
            out.append(_sensor(f"W{k}_DYN_{ax.upper()}", "dynamometer", f"wheel{k}", ax, 1e-3, 10.0, 2e-5))
        for ax in "xyz":
            out.append(_sensor(f"W{k}_ABA_{ax.upper()}", "accelerometer", f"axlebox{k}", ax, 1e-3, 5.0, 3e-5))
    for ax in "xyz":
        out.append(_sensor(f"S075_RAIL_{ax.upper()}", "rail_accelerometer", "sleeper75", ax, 5e-4, 5.0, 3e-5))
    return SensorSet(DAQSettings(), tuple(out))


def load_sensor_set(path: str | Path, n_sleepers: int = 100) -> SensorSet:
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except OSError as exc:
        raise SensorFileError(f"{p}: cannot read sensor list ({exc.strerror})") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SensorFileError(f"{p}: not a TOML sensor list ({exc})") from None
    unknown = set(doc) - {"daq", "sensor"}
    if unknown:
        raise SensorFileError(f"{p}: {sorted(unknown)[0]}: unknown table (known: daq, sensor)")
    try:
        daq = from_mapping(DAQSettings, doc.get("daq", {}), "daq.")
        validate(daq, "daq.")
    except ParameterError as exc:
        raise SensorFileError(f"{p}: {exc.field}: {exc.reason}") from None
    items = doc.get("sensor", [])
    if not isinstance(items, list) or not items:
        raise SensorFileError(f"{p}: no [[sensor]] entries")
    sensors = []
    names = set()
    for i, it in enumerate(items):
        where = f"sensor[{i}]"
        if not isinstance(it, dict):
            raise SensorFileError(f"{p}: {where}: expected a table")
        name = str(it.get("name", ""))
        if name:
            where = f"sensor {name!r}"
        if not name:
            raise SensorFileError(f"{p}: {where}.name: missing")
        if name in names:
            raise SensorFileError(f"{p}: {where}.name: duplicate channel name")
        names.add(name)
        typ = it.get("type")
        if typ not in SENSOR_TYPES:
            raise SensorFileError(f"{p}: {where}.type: unknown sensor type {typ!r} (known: {', '.join(SENSOR_TYPES)})")
        loc = str(it.get("location", ""))
        if not _LOCATION.match(loc):
            raise SensorFileError(f"{p}: {where}.location: {loc!r} is not wheel1/2, axlebox1/2 or sleeperNN")
        axis = it.get("axis")
        if axis not in ("x", "y", "z"):
            raise SensorFileError(f"{p}: {where}.axis: must be x, y or z, got {axis!r}")
        want = {"dynamometer": "wheel", "accelerometer": "axlebox", "rail_accelerometer": "sleeper"}[typ]
        if not loc.startswith(want):
            raise SensorFileError(f"{p}: {where}.location: a {typ} sits on a {want}, not {loc!r}")
        if typ == "rail_accelerometer" and not 1 <= int(loc[7:]) <= n_sleepers:
            raise SensorFileError(f"{p}: {where}.location: sleeper must be in 1..{n_sleepers}")
        unit = str(it.get("unit", SENSOR_TYPES[typ]))
        if unit != SENSOR_TYPES[typ]:
            raise SensorFileError(f"{p}: {where}.unit: a {typ} reads {SENSOR_TYPES[typ]}, got {unit!r}")
        cal_keys = {k: v for k, v in it.items() if k not in ("name", "type", "location", "axis", "unit")}
        try:
            cal = from_mapping(ChannelCalibration, cal_keys, f"{where}.")
            validate(cal, f"{where}.")
        except ParameterError as exc:
            raise SensorFileError(f"{p}: {exc.field}: {exc.reason}") from None
        sensors.append(Sensor(name, typ, loc, axis, unit, cal))
    return SensorSet(daq, tuple(sensors))
