"""Rig configuration: TOML file -> validated, typed, SI-unit configuration.

The default is the calibrated rig, carried by the package itself (``calibrated.toml``
beside this module: the published rig with the parameters fitted by the joint calibration
to the measured hammer peaks in three directions and the rolling P2 band, the wheel modes
on the hub); ``--config published`` is the study's rig (Zhang et al. 2024, BRIEF section 3,
and documented estimates, nothing fitted). A config file lists only what differs from the
calibrated rig, or from the published one when it starts with ``base = "published"``. Unknown fields, wrong types and out-of-range values
raise :class:`ConfigError` naming the file and the dotted field, which the CLI turns
into a one-line message and exit code 2.

Example ``rig.toml``::

    [track.fastening.clipped]
    k_z_n_per_m = 3.2e8

    [track.layout]
    clipped_sleepers = [3, 6, 10, 13]

    [condition]
    preload_n = 4500.0

    [effects.sleeper_bolts]      # an unmodelled effect switched on (solver_bridge.effects)
    stiffening = 2.0
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import tomli_w

from sensors.daq import DAQSettings
from sensors.dynamometer import DynamometerParameters, axle_model
from sensors.instruments import Instruments
from sensors.sensor_set import SensorSet, default_sensor_set
from solver_bridge.rolling import RollingInputs
from solver_bridge.rolling_parameters import ContactParameters, OperatingCondition, Roughness, Simulation, WheelAssembly
from solver_bridge.schema import ParameterError, from_mapping, to_mapping, validate
from solver_bridge.track_parameters import TrackParameters

__all__ = [
    "ConfigError", "OperatingCondition", "WheelAssembly", "ContactParameters", "Roughness", "Simulation",
    "DAQSettings", "DynamometerParameters", "RigConfig", "load_config", "config_from_toml", "dump_config", "PRESETS",
]


class ConfigError(ValueError):
    """A configuration file is unreadable or holds a bad field (message names both)."""


@dataclass(frozen=True)
class RigConfig:
    """The whole rig: name, track model, wheel assemblies and operating condition."""

    rig_name: str = "vtrack1"
    track: TrackParameters = field(default_factory=TrackParameters)
    wheel: WheelAssembly = field(default_factory=WheelAssembly)
    condition: OperatingCondition = field(default_factory=OperatingCondition)
    contact: ContactParameters = field(default_factory=ContactParameters)
    roughness: Roughness = field(default_factory=Roughness)
    simulation: Simulation = field(default_factory=Simulation)
    daq: DAQSettings = field(default_factory=DAQSettings)
    dynamometer: DynamometerParameters = field(default_factory=DynamometerParameters)
    # unmodelled effects switched on: name -> parameters (solver_bridge.effects.LIBRARY): the
    # physics ones change the solver's run, the sensor-side ones the signals before the DAQ;
    # effects this twin already models are refused (``wheel`` is the one source of the
    # assembly's masses)
    effects: dict[str, dict[str, float]] = field(default_factory=dict)

    def rolling_inputs(self) -> RollingInputs:
        """What the rolling simulation needs from this configuration."""
        return RollingInputs(self.track, self.wheel, self.condition, self.contact, self.roughness, self.simulation)

    def instruments(self, sensor_set: SensorSet | None = None, compensation: bool | None = None) -> Instruments:
        """The rig's instruments for this configuration's simulation output: the given
        sensor list (its own ``[daq]`` table wins) or the default one on ``[daq]``,
        the rail sensor at ``track.layout.sensor_sleeper``; the dynamometers' mass below
        the sensor and their axle from ``wheel`` (the compensation filter's own estimates,
        where ``[dynamometer]`` gives them, stay the rig team's)."""
        sset = sensor_set or dataclasses.replace(default_sensor_set(), daq=self.daq)
        dyn = self.dynamometer if compensation is None else dataclasses.replace(self.dynamometer, compensation=compensation)
        axle = axle_model(self.wheel)
        return Instruments(self.simulation.output_rate_hz, sset, dyn, self.track.layout.sensor_sleeper, axle)


# Configurations shipped with the package, usable as ``--config NAME``.
# ``calibrated`` (the default): the published rig with the parameters fitted by the
# joint calibration (see the header of the file for the command and residuals);
# ``published``: the study's Table 1 values and the documented estimates, nothing fitted.
DEFAULT_PRESET = "calibrated"
# ``flexible-web``: the rail as head and foot beams on a flexible web, refitted jointly
# (a candidate: closer on the lateral peaks, about 4x the FRF time; see BENCHMARKS.md).
PRESETS: dict[str, str] = {"calibrated": "calibrated.toml", "published": "", "flexible-web": "flexible_web.toml"}
BASES = ("calibrated", "published", "flexible-web")


def _preset_text(name: str) -> str:
    if not PRESETS[name]:
        return ""
    return resources.files("twin.config").joinpath(PRESETS[name]).read_text()


def _merged(base: dict, over: dict) -> dict:
    """``over`` laid on ``base`` table by table (values of ``over`` win)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(path: str | Path | None = None) -> RigConfig:
    """Load and validate a rig configuration; ``None`` gives the default (calibrated) rig.

    ``path`` may also name a preset shipped with the package (see ``PRESETS``).
    """
    if path is None:
        path = DEFAULT_PRESET
    p = Path(path)
    if not p.exists() and str(path) in PRESETS:
        return config_from_toml(f'base = "{path}"\n', f"preset {path}")
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text (TOML) file") from None
    return config_from_toml(text, str(p))


def config_from_toml(text: str, source: str = "<config>") -> RigConfig:
    """Parse and validate a configuration given as TOML text (errors name ``source``):
    the file's tables laid over its ``base`` (the default preset, ``calibrated``, unless it
    says ``base = "published"``)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML ({exc})") from None
    base = data.pop("base", DEFAULT_PRESET)
    if base not in BASES:
        raise ConfigError(f"{source}: base: {base!r} is not one of {', '.join(BASES)}")
    base_data = tomllib.loads(_preset_text(base)) if PRESETS[base] else {}
    data = _merged(base_data, data)
    effects = data.pop("effects", {})
    try:
        cfg = from_mapping(RigConfig, data)
        validate(cfg)
    except ParameterError as exc:
        raise ConfigError(f"{source}: {exc.field}: {exc.reason}") from None
    eff = check_effects(effects, source)
    if "missing_clip" in eff:  # the rig's own clips: a sleeper without one cannot lose it
        s = int(round(eff["missing_clip"]["sleeper"]))
        clipped = cfg.track.layout.clipped_sleepers
        if s not in clipped:
            raise ConfigError(f"{source}: effects.missing_clip.sleeper: sleeper {s} has no clip to lose (clipped: "
                              f"{', '.join(map(str, clipped))})")
    return dataclasses.replace(cfg, effects=eff)


def spans_from_toml(text: str) -> list[float]:
    """The sleeper spans (m, ring order) of the rig a configuration TOML describes (what
    :mod:`recordings.compare` needs of a recording's configuration, passed in from here)."""
    return list(config_from_toml(text).track.layout.spans_m())


def check_effects(effects: object, source: str = "<config>") -> dict[str, dict[str, float]]:
    """``[effects.NAME]`` tables: library effects with their parameters in range."""
    from solver_bridge.effects import LIBRARY

    if not isinstance(effects, dict):
        raise ConfigError(f"{source}: effects: expected tables [effects.NAME]")
    out: dict[str, dict[str, float]] = {}
    for name, theta in effects.items():
        if name not in LIBRARY:
            raise ConfigError(f"{source}: effects.{name}: unknown effect (library: {', '.join(LIBRARY)})")
        if LIBRARY[name].modelled_by_twin:  # physics the twin has as a body or a signal path of its own
            raise ConfigError(f"{source}: effects.{name}: {LIBRARY[name].modelled_by_twin}; the effect exists for "
                              "`vtrack gap --baseline published-model`")
        if not isinstance(theta, dict):
            raise ConfigError(f"{source}: effects.{name}: expected a table of parameters")
        try:
            out[name] = LIBRARY[name].check(theta)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{source}: effects.{name}: {exc}") from None
    return out


def dump_config(cfg: RigConfig) -> str:
    """The full configuration as TOML (every field, SI units in the field names)."""
    return tomli_w.dumps(to_mapping(cfg))


def rig_metadata(cfg: RigConfig) -> dict[str, str]:
    """A recording's ``vtrack.rig`` record: the full configuration, and the ring's
    sleeper spans (JSON list, m, ring order) so that a reader needs no configuration
    code to know the lap length and where the sensor sleeper is."""
    import json

    return {"config_toml": dump_config(cfg), "ring_spans_m": json.dumps([float(x) for x in cfg.track.layout.spans_m()])}
