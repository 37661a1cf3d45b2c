"""Parameters of the V-Track ring track model, in SI units.

Defaults are the published rig (Zhang et al., VSD 2024, Table 1 and Section 2) where it
publishes a figure; where it does not (sleeper geometry, rail-joint stiffness, the
treatment of unclipped rail seats) the default is an engineering estimate, marked as
such in the field's ``doc``, and is what ``vtrack calibrate`` is for.

Axes: x longitudinal (along the rail, direction of increasing arc length), y lateral
(towards the ring centre, the gauge side), z vertical (up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from solver_bridge.schema import ParameterError, param

__all__ = [
    "Material",
    "SpringDamper",
    "RailSection",
    "Sleeper",
    "Fastening",
    "Pad",
    "RailJoints",
    "Layout",
    "Mesh",
    "TrackParameters",
    "default_clipped_sleepers",
]


@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic steel (wheel, rail and sleeper)."""

    youngs_modulus_pa: float = param(210e9, unit="Pa", lo=1e9, hi=1e12, lo_open=True)
    poisson_ratio: float = param(0.3, lo=0.0, hi=0.499)
    density_kg_m3: float = param(7850.0, unit="kg/m3", lo=0.0, hi=3e4, lo_open=True)
    loss_factor: float = param(
        0.005,
        lo=0.0,
        hi=0.2,
        doc="Hysteretic (structural) loss factor of the steel parts: rail and sleepers. "
        "Chosen over Rayleigh damping because steel's loss is nearly frequency independent.",
    )

    @property
    def shear_modulus_pa(self) -> float:
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class SpringDamper:
    """A 3D spring-damper: stiffness in N/m and viscous damping in N s/m per axis."""

    k_x_n_per_m: float = param(1e6, unit="N/m", lo=0.0, hi=1e11, lo_open=True)
    k_y_n_per_m: float = param(1e6, unit="N/m", lo=0.0, hi=1e11, lo_open=True)
    k_z_n_per_m: float = param(1e6, unit="N/m", lo=0.0, hi=1e11, lo_open=True)
    c_x_ns_per_m: float = param(0.0, unit="N s/m", lo=0.0, hi=1e7)
    c_y_ns_per_m: float = param(0.0, unit="N s/m", lo=0.0, hi=1e7)
    c_z_ns_per_m: float = param(0.0, unit="N s/m", lo=0.0, hi=1e7)

    @property
    def k(self) -> tuple[float, float, float]:
        return (self.k_x_n_per_m, self.k_y_n_per_m, self.k_z_n_per_m)

    @property
    def c(self) -> tuple[float, float, float]:
        return (self.c_x_ns_per_m, self.c_y_ns_per_m, self.c_z_ns_per_m)


def _s7_default(name: str) -> float:
    # Deferred import: the S7 properties are computed numerically once and cached.
    from solver_bridge.rail_section import s7_properties

    return float(getattr(s7_properties(), name))


@dataclass(frozen=True)
class RailSection:
    """Beam properties of the rail cross-section (defaults: S7, derived in ``rail_section``).

    ``shear_centre_offset_m`` is the height of the shear centre above the centroid
    (negative: below it, as for any flat-bottom rail); it couples lateral bending and
    torsion. The shear coefficients are the Timoshenko ``kappa`` (shear area / area).
    """

    area_m2: float = param(default_factory=lambda: _s7_default("area_m2"), unit="m2", lo=0.0, hi=0.1, lo_open=True)
    i_vertical_m4: float = param(
        default_factory=lambda: _s7_default("i_vertical_m4"), unit="m4", lo=0.0, hi=1e-3, lo_open=True,
        doc="second moment about the lateral axis (vertical bending)",
    )
    i_lateral_m4: float = param(
        default_factory=lambda: _s7_default("i_lateral_m4"), unit="m4", lo=0.0, hi=1e-3, lo_open=True,
        doc="second moment about the vertical axis (lateral bending)",
    )
    torsion_constant_m4: float = param(
        default_factory=lambda: _s7_default("torsion_constant_m4"), unit="m4", lo=0.0, hi=1e-3, lo_open=True
    )
    height_m: float = param(default_factory=lambda: _s7_default("height_m"), unit="m", lo=0.0, hi=0.5, lo_open=True)
    centroid_height_m: float = param(
        default_factory=lambda: _s7_default("centroid_height_m"), unit="m", lo=0.0, hi=0.5, lo_open=True,
        doc="centroid above the foot bottom",
    )
    shear_centre_height_m: float = param(
        default_factory=lambda: _s7_default("shear_centre_height_m"), unit="m", lo=0.0, hi=0.5,
        doc="shear centre above the foot bottom",
    )
    foot_width_m: float = param(default_factory=lambda: _s7_default("foot_width_m"), unit="m", lo=0.0, hi=0.5, lo_open=True)
    head_width_m: float = param(default_factory=lambda: _s7_default("head_width_m"), unit="m", lo=0.0, hi=0.5, lo_open=True)
    shear_coeff_vertical: float = param(
        default_factory=lambda: _s7_default("shear_coeff_vertical"), lo=0.05, hi=1.0,
        doc="Timoshenko shear coefficient for vertical shear (calibratable: the section "
        "deforms at a span of twice the rail height, which a beam cannot represent)",
    )
    shear_coeff_lateral: float = param(default_factory=lambda: _s7_default("shear_coeff_lateral"), lo=0.05, hi=1.0)
    flexible_web: bool = param(
        False,
        doc="the rail as two beams, head and foot (the S7 section cut at mid-web), tied rigidly in the vertical "
        "plane at the cut and joined laterally and in twist by the web plate's bending (D = E t^3 / 12 (1 - nu^2)): "
        "the head rolls and sways on the web over a clamped foot, and warping follows from the two parts' "
        "lateral bending, which a rigid section cannot show. Vertical and axial behaviour stay the single "
        "beam's (the parts partition the section). On: area, second moments, torsion and warping come from "
        "the S7 outline's two parts (rail_section.s7_split) and the single-beam section fields are not used, "
        "except the two shear coefficients, applied to both parts",
    )

    @property
    def shear_centre_offset_m(self) -> float:
        return self.shear_centre_height_m - self.centroid_height_m

    def _check(self, prefix: str) -> None:
        if self.centroid_height_m >= self.height_m:
            raise ParameterError(prefix + "centroid_height_m", "must lie below the rail head top (height_m)")


@dataclass(frozen=True)
class Sleeper:
    """Steel sleeper: a solid rectangular bar lying radially under the rail.

    The study does not publish sleeper dimensions. The defaults are an estimate that
    gives about 1.7 kg per sleeper (the mass the 410 Hz full-track resonance on the
    17 MN/m pads implies) and a free-free first bending near 1.1 kHz (T3z).
    """

    length_m: float = param(0.32, unit="m", lo=0.05, hi=2.0, doc="along the sleeper (radial)")
    width_m: float = param(0.028, unit="m", lo=0.005, hi=0.5, doc="along the rail")
    height_m: float = param(0.024, unit="m", lo=0.005, hi=0.5)
    rail_seat_offset_m: float = param(
        0.0, unit="m", lo=-1.0, hi=1.0, doc="rail seat position from the sleeper middle, towards the ring centre"
    )
    wall_thickness_m: float = param(
        0.0, unit="m", lo=0.0, hi=0.25,
        doc="0: a solid bar; > 0: a closed rectangular steel tube of this wall (width x height outside). A "
            "solid bar ties the sleeper's mass, its vertical and its in-plane bending to two dimensions; the "
            "tube sets them apart (its wall the mass, its height the vertical bending, its width the bending "
            "in the plane of the track)",
    )

    def _check(self, prefix: str) -> None:
        if abs(self.rail_seat_offset_m) >= 0.5 * self.length_m:
            raise ParameterError(prefix + "rail_seat_offset_m", "rail seat must lie on the sleeper")
        if self.wall_thickness_m >= 0.5 * min(self.width_m, self.height_m):
            raise ParameterError(prefix + "wall_thickness_m", "a tube's wall must be under half its width and height")


@dataclass(frozen=True)
class Fastening:
    """Rail-to-sleeper fastening per rail seat, clipped and unclipped.

    A clipped seat is the published 3D spring-damper (Table 1). An unclipped seat is a
    rail resting on its pad with no toe load: a unilateral contact. This linear model
    uses the *bonded-contact linearisation*: the seat keeps contact (it is preloaded by
    the rail's weight and by the neighbouring clips), with its own, lower, stiffness and
    damping -- an unloaded pad is softer, and tangential stiffness comes only from
    stick friction. The unclipped values are estimates, to be calibrated.

    The seat acts over a footprint (``pad_length_m`` along the rail, the rail foot
    across it): the resulting roll, pitch and yaw stiffnesses are those of a uniform
    layer (k * a^2 / 12), not a point spring's zero; at a clipped seat the clamps on the
    foot edges raise the roll stiffness (``clamp_roll_factor``).
    """

    clipped: SpringDamper = field(
        default_factory=lambda: SpringDamper(45e6, 36e6, 290e6, 3.4e3, 6.9e3, 5.5e3)
    )
    unclipped: SpringDamper = field(
        default_factory=lambda: SpringDamper(4.5e6, 3.6e6, 100e6, 1.0e3, 2.0e3, 2.0e3)
    )
    pad_length_m: float = param(0.03, unit="m", lo=0.0, hi=0.5, doc="railpad length along the rail")
    clamp_roll_factor: float = param(
        1.0, lo=1.0, hi=3.0,
        doc="roll stiffness of a clipped seat over that of a uniform pad under the rail foot (k w^2 / 12): the "
            "clips press the foot at its edges, where the same vertical stiffness resists roll three times as "
            "much (k w^2 / 4); 1 = a pad alone, 3 = all of it at the foot edges (BRIEF 5 item 10: a pad with "
            "clamps, not a point). It acts on the rail's torsion on the fastenings: measured on the calibrated "
            "rig, 3 instead of 1 moves the lateral 1.87 kHz peak to 1.97 kHz and T4y's 1501 Hz to 1510 Hz; the "
            "lateral 511 Hz peak barely moves (514 Hz), so it is not what T2y/T3y lack",
    )


@dataclass(frozen=True)
class Pad:
    """Rubber pad between sleeper and plywood subgrade ("ballast"), per sleeper.

    Published as one 3D spring-damper (Table 1); here spread uniformly along the
    sleeper's length, so it also resists sleeper roll and pitch.
    """

    spring: SpringDamper = field(default_factory=lambda: SpringDamper(1.5e6, 15e6, 17e6, 175.0, 300.0, 500.0))


@dataclass(frozen=True)
class RailJoints:
    """The rail joints between the ring's sections, each a 6-DOF spring-damper.

    Positions are arc lengths measured from the instrumented sleeper in the direction
    of increasing sleeper number, so moving the sensor relative to the joints is one
    number. Stiffness defaults are an estimate for a fishplated S7 joint (a fraction
    of the continuous rail's), to be calibrated.
    """

    arc_positions_from_sensor_m: tuple[float, ...] = param(
        (-1.5625, 1.5625, 4.6875, 7.8125), unit="m", lo=-20.0, hi=20.0,
        doc="default: the sensor mid-way between two joints, joints mid-span between sleepers",
    )
    axial_n_per_m: float = param(5e7, unit="N/m", lo=0.0, hi=1e12, lo_open=True)
    shear_vertical_n_per_m: float = param(5e7, unit="N/m", lo=0.0, hi=1e12, lo_open=True)
    shear_lateral_n_per_m: float = param(5e7, unit="N/m", lo=0.0, hi=1e12, lo_open=True)
    torsion_nm_per_rad: float = param(2e3, unit="N m/rad", lo=0.0, hi=1e9, lo_open=True)
    bending_vertical_nm_per_rad: float = param(5e4, unit="N m/rad", lo=0.0, hi=1e9, lo_open=True)
    bending_lateral_nm_per_rad: float = param(1e4, unit="N m/rad", lo=0.0, hi=1e9, lo_open=True)
    damping_ratio_to_stiffness_s: float = param(
        1e-5, unit="s", lo=0.0, hi=1e-2, doc="joint damping = this * joint stiffness (friction in the fishplates)"
    )


def default_clipped_sleepers(n_sleepers: int = 100, sensor: int = 75) -> tuple[int, ...]:
    """Clips every three or four sleepers round the ring, the instrumented sleeper clipped.

    The rig's exact pattern is not published; this one follows its rule ("every three or
    four sleepers"): gaps of 3 and 4 mixed as evenly as possible and summing to the
    ring, anchored on the sensor sleeper. Sleepers are numbered 1..N.
    """
    best: tuple[int, int] | None = None
    for n3 in range(n_sleepers // 3 + 1):
        rest = n_sleepers - 3 * n3
        if rest >= 0 and rest % 4 == 0:
            cand = (n3, rest // 4)
            if best is None or abs(cand[0] - cand[1]) < abs(best[0] - best[1]):
                best = cand
    if best is None:  # no exact 3/4 mix (tiny rings): fall back to gaps of 3
        best = (max(1, n_sleepers // 3), 0)
    n3, n4 = best
    total = n3 + n4
    gaps = [4 if (i * n4) // total != ((i + 1) * n4) // total else 3 for i in range(total)]
    offsets = [0]
    for g in gaps[:-1]:
        offsets.append(offsets[-1] + g)
    return tuple(sorted(((sensor - 1 + o) % n_sleepers) + 1 for o in offsets))


@dataclass(frozen=True)
class Layout:
    """The ring: sleeper count and spacing, instrumented sleeper, clip pattern."""

    ring_diameter_m: float = param(4.0, unit="m", lo=0.5, hi=100.0, doc="diameter of the rail centre line")
    n_sleepers: int = param(100, lo=4, hi=2000)
    sleeper_spans_m: tuple[float, ...] = param(
        (), unit="m", lo=0.0, hi=2.0, lo_open=True,
        doc="span after each sleeper (n_sleepers values summing to the circumference); empty = uniform",
    )
    sensor_sleeper: int = param(75, lo=1, hi=2000, doc="the instrumented sleeper (3D rail sensor, hammer tests)")
    clipped_sleepers: tuple[int, ...] = param(
        default_factory=default_clipped_sleepers, lo=1, hi=2000, doc="sleeper numbers (1-based) with fastening clips"
    )

    @property
    def circumference_m(self) -> float:
        return math.pi * self.ring_diameter_m

    def spans_m(self) -> tuple[float, ...]:
        if self.sleeper_spans_m:
            return self.sleeper_spans_m
        return (self.circumference_m / self.n_sleepers,) * self.n_sleepers

    def _check(self, prefix: str) -> None:
        if self.sensor_sleeper > self.n_sleepers:
            raise ParameterError(prefix + "sensor_sleeper", f"must be in 1..{self.n_sleepers}")
        bad = [s for s in self.clipped_sleepers if s > self.n_sleepers]
        if bad:
            raise ParameterError(prefix + "clipped_sleepers", f"sleeper {bad[0]} outside 1..{self.n_sleepers}")
        if len(set(self.clipped_sleepers)) != len(self.clipped_sleepers):
            raise ParameterError(prefix + "clipped_sleepers", "repeated sleeper number")
        if self.sleeper_spans_m:
            if len(self.sleeper_spans_m) != self.n_sleepers:
                raise ParameterError(prefix + "sleeper_spans_m", f"needs {self.n_sleepers} values")
            total = sum(self.sleeper_spans_m)
            if abs(total - self.circumference_m) > 1e-3 * self.circumference_m:
                raise ParameterError(
                    prefix + "sleeper_spans_m", f"sum {total:.4f} m differs from the circumference {self.circumference_m:.4f} m"
                )


@dataclass(frozen=True)
class Mesh:
    """Discretisation. Eight Timoshenko elements per span keep the 10 kHz bending
    wavelength (about 0.16 m) resolved by about ten elements."""

    rail_elements_per_span: int = param(8, lo=2, hi=64)
    sleeper_elements: int = param(8, lo=2, hi=64, doc="elements along one sleeper (even: a node under the rail)")
    max_frequency_hz: float = param(
        10000.0, unit="Hz", lo=1.0, hi=20000.0, lo_open=True, doc="upper limit of the model's validity"
    )

    def _check(self, prefix: str) -> None:
        if self.sleeper_elements % 2:
            raise ParameterError(prefix + "sleeper_elements", "must be even (a node under the rail seat)")


@dataclass(frozen=True)
class TrackParameters:
    """Everything the track FE model is built from."""

    material: Material = field(default_factory=Material)
    rail: RailSection = field(default_factory=RailSection)
    sleeper: Sleeper = field(default_factory=Sleeper)
    fastening: Fastening = field(default_factory=Fastening)
    pad: Pad = field(default_factory=Pad)
    joints: RailJoints = field(default_factory=RailJoints)
    layout: Layout = field(default_factory=Layout)
    mesh: Mesh = field(default_factory=Mesh)

    def with_clips(self, clipped: tuple[int, ...]) -> "TrackParameters":
        return replace(self, layout=replace(self.layout, clipped_sleepers=tuple(clipped)))
