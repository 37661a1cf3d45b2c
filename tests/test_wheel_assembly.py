"""Wheel assembly: the published wheel modes as the assembly's own, the flexible modes
riding on the hub (their reaction passes through the dynamometer), Newton on the wheel,
and the guiding block in the unsprung mass."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from solver_bridge.schema import ParameterError, validate
from solver_bridge.wheel_assembly import wheel_assembly_model
from twin.config import load_config


def _dyn_force(wa, f_hz: float, direction: int) -> tuple[complex, complex, np.ndarray]:
    """Unit contact force along ``direction`` at ``f_hz``: the force the wheel puts on
    the box (from the box's own equation) and F - m_wheel a_cm, and the response."""
    w = 2 * np.pi * f_hz
    D = wa.K - w * w * wa.M + 1j * w * wa.C
    F = np.zeros(3)
    F[direction] = 1.0
    q = np.linalg.solve(D, wa.W @ F)
    box = wa.axle_box_dofs[direction]
    # box: m_b a_b = -(guide / suspension) + F_dyn; the guide terms are the box's own row
    # of K and C without the axle coupling
    kg = wa.K[box, box] + wa.K[box, 3 + direction]
    cg = wa.C[box, box] + wa.C[box, 3 + direction]
    f_dyn_box = -w * w * wa.M[box, box] * q[box] + (kg + 1j * w * cg) * q[box]
    a_cm = -w * w * (wa.centre_of_mass_map().T @ q)[direction]
    return f_dyn_box, 1.0 - wa.wheel_mass_kg * a_cm, q


def test_assembly_eigenfrequencies_are_the_published_wheel_modes(reference):
    """The calibrated assembly free of the rail (box on its suspension and guides) has the
    published axle-bending and wheel modes as its own eigenfrequencies, within 3 %; the
    published rig reads them one oscillator at a time (box and hub clamped), so there
    the wheel-on-box mode sits higher (1404 Hz) and only the modes on a clamped hub stay."""
    wm = reference["wheel_modes"]
    published = [wm["axle_bending"], wm["nc0_nd1"], *wm["nc0_nd2"], wm["nc1_nd0"]]
    f, _ = wheel_assembly_model(load_config("calibrated").wheel).free_modes()
    for fp in published:
        assert np.min(np.abs(f / fp - 1)) < 0.03, (fp, f)
    # the axle bends in x and z: two modes at 1235 Hz
    assert np.sum(np.abs(f / wm["axle_bending"] - 1) < 0.03) == 2
    f_pub, _ = wheel_assembly_model(load_config("published").wheel).free_modes()
    assert np.min(np.abs(f_pub / wm["axle_bending"] - 1)) > 0.1  # against a free 12 kg box: 1404 Hz
    for fp in published[1:]:
        assert np.min(np.abs(f_pub / fp - 1)) < 0.03, (fp, f_pub)


@pytest.mark.parametrize("f_hz", [120.0, 1235.0, 2337.0, 4143.0, 8127.0])
@pytest.mark.parametrize("direction", [0, 1, 2])
def test_dynamometer_force_is_contact_force_minus_wheel_mass_times_centre_of_mass(f_hz, direction):
    """Newton on the wheel: the force it puts through the dynamometer into the box equals
    the contact force minus the wheel's mass times its centre-of-mass acceleration -
    the one mass (the wheel model's) and one acceleration the dynamometer needs."""
    wa = wheel_assembly_model(load_config("calibrated").wheel)
    f_box, f_newton, _ = _dyn_force(wa, f_hz, direction)
    assert abs(f_box - f_newton) < 1e-9 * max(1.0, abs(f_box))


def test_hub_coupled_modes_reach_the_dynamometer():
    """A mode riding on the hub loads the dynamometer near its frequency; the same mode
    made self-equilibrated (hub_coupling 0) does not: at the default wheel's hub-riding
    mode (1 nodal circle, 0 diameters, 8127 Hz) the dynamometer transfer along the
    mode's direction differs by more than 6 dB."""
    wheel = load_config("calibrated").wheel
    i = next(k for k, m in enumerate(wheel.flexible_modes) if m.hub_coupling > 0)
    mode = wheel.flexible_modes[i]
    axis = int(np.argmax(np.abs([mode.direction_x, mode.direction_y, mode.direction_z])))
    coupled = wheel_assembly_model(wheel)
    modes = tuple(dataclasses.replace(m, hub_coupling=0.0) if k == i else m for k, m in enumerate(wheel.flexible_modes))
    alone = wheel_assembly_model(dataclasses.replace(wheel, flexible_modes=modes))
    f = mode.frequency_hz
    grid = np.linspace(0.9 * f, 1.1 * f, 81)
    peak_c = max(abs(_dyn_force(coupled, x, axis)[0]) for x in grid)
    peak_a = max(abs(_dyn_force(alone, x, axis)[0]) for x in grid)
    assert 20 * np.log10(peak_c / peak_a) > 6.0


def test_only_modes_without_nodal_diameters_ride_on_the_hub():
    # a mode cos(n theta) round the rim has no net momentum for n >= 1 (the 1-diameter mode
    # rocks the hub: a moment, not read by a force dynamometer): in the default wheel only
    # the 1-nodal-circle, 0-diameter mode (8127 Hz) carries a force through the axle
    wheel = load_config("calibrated").wheel
    assert [m.frequency_hz for m in wheel.flexible_modes if m.hub_coupling > 0] == [8127.0]


def test_guiding_block_is_unsprung_mass():
    """Below the axle mode everything moves together: the apparent mass at the contact at
    40 Hz (below the box's modes on its guides) is the wheel, axle box and guiding block
    together."""
    w = load_config("calibrated").wheel
    assert w.guiding_block_mass_kg > 0.0
    wa = wheel_assembly_model(w)
    assert wa.M[2, 2] == pytest.approx(w.axle_box_mass_kg + w.guiding_block_mass_kg)
    f = 40.0
    om = 2 * np.pi * f
    D = wa.K - om * om * wa.M + 1j * om * wa.C
    q = np.linalg.solve(D, wa.W @ np.array([0.0, 0.0, 1.0]))
    # dynamic stiffness seen at the contact ~ -m w^2 + k_susp: the apparent mass
    m_app = -np.real(1.0 / q[5] - w.suspension_stiffness_n_per_m) / om**2
    assert m_app == pytest.approx(w.unsprung_mass_kg, rel=0.03)


def test_modal_masses_must_be_a_share_of_the_wheel():
    bad = dataclasses.replace(load_config("calibrated").wheel, wheel_mass_kg=0.25)  # 0.3 kg of modes on the hub
    with pytest.raises(ParameterError) as exc:
        validate(bad, "wheel.")
    assert "flexible_modes" in exc.value.field


def test_a_mode_added_on_top_of_the_tuned_assembly_moves_alone_and_continuously():
    """The gap library's wheelset mode is tuned by its own spring: across its prior
    (400-1600 Hz) the assembly has an eigenfrequency at it, the rig's springs stay as
    they were, and every eigenfrequency moves continuously with it. (Refitting all
    springs with it in the sorted match re-tuned the axle's bending spring to it at
    1.27-1.54 kHz and swapped branches back at 1.6 kHz.)"""
    from solver_bridge.effects import WHEELSET_MODE_DAMPING, WHEELSET_MODE_MASS_KG
    from solver_bridge.rolling_parameters import WheelMode
    from solver_bridge.wheel_assembly import axle_springs

    w = load_config(None).wheel
    ka0, km0 = axle_springs(w)
    prev = None
    for f_hz in np.geomspace(400.0, 1600.0, 41):
        mode = WheelMode(float(f_hz), WHEELSET_MODE_MASS_KG, WHEELSET_MODE_DAMPING, 0.0, 1.0, 0.0, 1.0, tuned_alone=True)
        ww = dataclasses.replace(w, flexible_modes=(*w.flexible_modes, mode))
        ka, km = axle_springs(ww)
        np.testing.assert_array_equal(ka, ka0)
        np.testing.assert_array_equal(km[:-1], km0)
        f, _ = wheel_assembly_model(ww).free_modes()
        assert np.min(np.abs(f / f_hz - 1.0)) < 1e-8
        if prev is not None:  # 3.5 % steps of the target: no eigenfrequency jumps
            assert np.max(np.abs(np.log(f[2:] / prev[2:]))) < 0.1
        prev = f


def test_an_added_mode_in_the_band_its_coupling_leaves_free_is_refused():
    from solver_bridge.effects import WHEELSET_MODE_DAMPING, WHEELSET_MODE_MASS_KG
    from solver_bridge.rolling_parameters import WheelMode

    w = load_config(None).wheel
    mode = WheelMode(1900.0, WHEELSET_MODE_MASS_KG, WHEELSET_MODE_DAMPING, 0.0, 1.0, 0.0, 1.0, tuned_alone=True)
    with pytest.raises(ParameterError, match="wheel.flexible_modes"):
        wheel_assembly_model(dataclasses.replace(w, flexible_modes=(*w.flexible_modes, mode)))
