"""CAN bus-load arithmetic (worst-case stuffing) and the fit / refusal planning."""

from __future__ import annotations

import pytest

from sensors.can_bus_load import bus_load, classic_frame_bits, fd_frame_time_s, frame_layout, plan, refusal

RIG = [("wheel1/dynamometer", 3), ("wheel1/axlebox", 3), ("wheel2/dynamometer", 3), ("wheel2/axlebox", 3),
       ("track/s075/rail", 3)]


def test_classic_frame_lengths_match_iso_11898_worst_case():
    assert classic_frame_bits(8) == 135  # 111 bits + 24 stuff bits
    assert classic_frame_bits(0) == 55
    with pytest.raises(ValueError):
        classic_frame_bits(9)


def test_fd_frame_time_scales_with_the_data_rate_and_length():
    t2 = fd_frame_time_s(64, 1e6, 2e6)
    t5 = fd_frame_time_s(64, 1e6, 5e6)
    assert t5 < t2 < 2 * 64 * 8 / 2e6
    # the arbitration and tail (33 bits) stay at the nominal rate
    assert fd_frame_time_s(64, 1e6, 1e11) == pytest.approx(33e-6, rel=1e-3)
    assert fd_frame_time_s(8, 1e6, 2e6) < fd_frame_time_s(12, 1e6, 2e6)
    with pytest.raises(ValueError):
        fd_frame_time_s(10, 1e6, 2e6)


def test_layouts_carry_a_counter_and_status():
    assert frame_layout(3, fd=False) == (1, 8)  # 2 + 6 bytes
    assert frame_layout(3, fd=True) == (10, 64)  # 2 + 60 bytes
    with pytest.raises(ValueError):
        frame_layout(4, fd=False)


def test_the_rig_at_25_6_khz_does_not_fit_and_the_suggestion_does():
    p = plan(RIG, 25600.0, fd=False, nominal_bps=1e6)
    assert not p["fits"] and p["load"] == pytest.approx(5 * 25600 * 135 / 1e6)
    msg = refusal(p)
    assert "1728 %" in msg and "decimate by 22" in msg and "CAN FD" in msg
    ok = plan(RIG, p["rate_to_fit_hz"], fd=False, nominal_bps=1e6)
    assert ok["fits"]
    fd = plan(RIG, 25600.0, fd=True, nominal_bps=1e6, data_bps=5e6)
    assert fd["load"] < p["load"] / 5 and not fd["fits"]
    assert plan(RIG, 25600.0 / fd["decimation_to_fit"], fd=True, nominal_bps=1e6, data_bps=5e6)["fits"]
    assert bus_load([], fd=False, nominal_bps=1e6) == 0.0
