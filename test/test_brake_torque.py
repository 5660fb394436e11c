"""Brake torque fits (spec §4): self-check values, regions, latch, clamping, hysteresis."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG

from jackknife_ros.common.yamlio import read_yaml
from sim_nodes.brakes.torque import (
    MPS_PER_MPH,
    NM_PER_FTLB,
    PA_PER_PSI,
    BrakeTorqueBank,
    BrakeTorqueFit,
    PressureLimits,
    play,
    static_brake_torque,
)

_DATA = read_yaml(CONFIG / 'brakes.yaml')
FITS = {name: BrakeTorqueFit(name, np.array(k)) for name, k in _DATA['brake_fits'].items()}
LIMITS = PressureLimits(pushout=7 * PA_PER_PSI, linear_limit=20 * PA_PER_PSI,
                        reservoir=110 * PA_PER_PSI,
                        speed_range=(20 * MPS_PER_MPH, 60 * MPS_PER_MPH))


def torque_ftlb(brake: str, psi, mph):
    return static_brake_torque(np.asarray(psi) * PA_PER_PSI, np.asarray(mph) * MPS_PER_MPH,
                               FITS[brake], LIMITS) / NM_PER_FTLB


# Spec §4 self-check, ft·lb at 20/50/100 psi (printed to the nearest ft·lb).
SELF_CHECK = [
    ('steer_drum', 20, (1155, 3807, 8391)),
    ('steer_drum', 60, (1199, 2698, 5450)),
    ('drive_drum', 20, (2505, 7070, 14223)),
    ('trailer_drum', 20, (2191, 6210, 11259)),
    ('disc', 20, (2297, 7117, 13153)),
    ('disc', 60, (2530, 6908, 12559)),
]


@pytest.mark.parametrize('brake,mph,expected', SELF_CHECK)
def test_self_check_values(brake, mph, expected):
    got = torque_ftlb(brake, [20.0, 50.0, 100.0], mph)
    # The spec rounds to whole ft·lb, so the fit must land within half a unit.
    np.testing.assert_allclose(got, expected, atol=0.5, rtol=0)


@pytest.mark.parametrize('brake', sorted(FITS))
def test_zero_below_pushout_and_line_through_origin(brake):
    assert np.all(torque_ftlb(brake, [0.0, 3.0, 7.0], 35.0) == 0.0)
    t20 = float(torque_ftlb(brake, 20.0, 35.0))
    # Low-pressure region: the straight line Tb(P0)·Pc/P0.
    np.testing.assert_allclose(torque_ftlb(brake, [7.5, 10.0, 15.0], 35.0),
                               t20 * np.array([7.5, 10.0, 15.0]) / 20.0, rtol=1e-12)


@pytest.mark.parametrize('brake', sorted(FITS))
@pytest.mark.parametrize('mph', [20.0, 37.0, 60.0])
def test_continuous_at_p0(brake, mph):
    eps = 1e-7
    lo = float(torque_ftlb(brake, 20.0 - eps, mph))
    hi = float(torque_ftlb(brake, 20.0 + eps, mph))
    assert abs(hi - lo) < 1e-3


def test_speed_clamped_to_fitted_range():
    for brake in FITS:
        np.testing.assert_allclose(torque_ftlb(brake, 80.0, 5.0), torque_ftlb(brake, 80.0, 20.0))
        np.testing.assert_allclose(torque_ftlb(brake, 80.0, 90.0), torque_ftlb(brake, 80.0, 60.0))
        assert torque_ftlb(brake, 80.0, 40.0) != torque_ftlb(brake, 80.0, 20.0)


def test_reservoir_saturation():
    for brake in FITS:
        np.testing.assert_allclose(torque_ftlb(brake, 150.0, 30.0), torque_ftlb(brake, 110.0, 30.0))
        assert torque_ftlb(brake, 110.0, 30.0) > torque_ftlb(brake, 100.0, 30.0)


def test_si_conversion_matches_us_units():
    # Evaluate the published table by hand in US units and compare with the SI path.
    k = np.array(_DATA['brake_fits']['drive_drum'])
    v, p = 33.0, 77.0
    c2, c1, c0 = (k @ np.array([v * v, v, 1.0]))
    expected = c2 * p * p + c1 * p + c0
    assert float(torque_ftlb('drive_drum', p, v)) == pytest.approx(expected, rel=1e-12)


def bank(brake: str, width_ftlb: float, n: int = 1) -> BrakeTorqueBank:
    k = np.repeat(FITS[brake].coeffs_si[None], n, axis=0)
    return BrakeTorqueBank(k, width_ftlb * NM_PER_FTLB, LIMITS)


def test_latch_holds_application_speed():
    b = bank('steer_drum', 0.0)
    v_app = 50 * MPS_PER_MPH
    b.step(np.array([5 * PA_PER_PSI]), np.array([v_app]))   # below push-out: speed taken
    # The wheel slows while braking: the coefficients stay at the application speed.
    for mph in (45.0, 35.0, 25.0, 10.0):
        t = b.step(np.array([80 * PA_PER_PSI]), np.array([mph * MPS_PER_MPH]))[0]
        assert t / NM_PER_FTLB == pytest.approx(float(torque_ftlb('steer_drum', 80.0, 50.0)), rel=1e-12)
    assert b.application_speed[0] == pytest.approx(v_app)
    # Release below push-out, re-apply at a new speed: the latch takes the new speed.
    b.step(np.array([2 * PA_PER_PSI]), np.array([25 * MPS_PER_MPH]))
    t = b.step(np.array([80 * PA_PER_PSI]), np.array([10 * MPS_PER_MPH]))[0]
    assert t / NM_PER_FTLB == pytest.approx(float(torque_ftlb('steer_drum', 80.0, 25.0)), rel=1e-12)


def test_latch_per_hub_independent():
    b = bank('trailer_drum', 0.0, n=2)
    b.step(np.array([0.0, 0.0]), np.array([30.0, 30.0]) * MPS_PER_MPH)
    b.step(np.array([50.0, 0.0]) * PA_PER_PSI, np.array([20.0, 55.0]) * MPS_PER_MPH)
    t = b.step(np.array([50.0, 50.0]) * PA_PER_PSI, np.array([10.0, 10.0]) * MPS_PER_MPH)
    np.testing.assert_allclose(t / NM_PER_FTLB, [torque_ftlb('trailer_drum', 50.0, 30.0),
                                                 torque_ftlb('trailer_drum', 50.0, 55.0)], rtol=1e-12)


@pytest.mark.parametrize('width_ftlb', [83.3, 416.7, 1000.0])
def test_hysteresis_width_on_slow_cycle(width_ftlb):
    b = bank('drive_drum', width_ftlb)
    speed = np.array([30 * MPS_PER_MPH])
    up = np.linspace(0.0, 100.0, 4001)
    rising = np.array([b.step(np.array([p * PA_PER_PSI]), speed)[0] for p in up])
    falling = np.array([b.step(np.array([p * PA_PER_PSI]), speed)[0] for p in up[::-1]])[::-1]
    static = torque_ftlb('drive_drum', up, 30.0) * NM_PER_FTLB
    w = width_ftlb * NM_PER_FTLB
    # Away from the ends, where the loop closes: the falling branch leaves the top only after
    # the static torque has dropped by w, and both branches meet at zero.
    mid = (static > w) & (static < static.max() - w)
    # Rising branch w/2 below the static torque, falling branch w/2 above: the loop is w wide.
    np.testing.assert_allclose(falling[mid] - rising[mid], w, rtol=1e-9)
    np.testing.assert_allclose(rising[mid], static[mid] - w / 2, rtol=1e-9)
    # Released brake carries no torque, and torque is never negative.
    assert falling[0] == 0.0
    assert rising.min() >= 0.0 and falling.min() >= 0.0


def test_hysteresis_zero_width_is_static():
    b = bank('disc', 0.0)
    for p in (10.0, 60.0, 30.0, 90.0):
        t = b.step(np.array([p * PA_PER_PSI]), np.array([40 * MPS_PER_MPH]))[0]
        assert t / NM_PER_FTLB == pytest.approx(float(torque_ftlb('disc', p, 40.0)), rel=1e-12)


def test_play_inside_band_keeps_output():
    assert float(play(100.0, 120.0, 50.0)) == 100.0   # inside [70, 170]
    assert float(play(100.0, 200.0, 50.0)) == 150.0   # dragged up by the lower edge
    assert float(play(100.0, 20.0, 50.0)) == 40.0     # upper edge 20 + min(50, 20)
    assert float(play(100.0, 0.0, 50.0)) == 0.0       # released


def test_bad_fit_table_rejected():
    with pytest.raises(ValueError, match='3×3'):
        BrakeTorqueFit('bad', np.zeros((2, 3)))
    with pytest.raises(ValueError, match='finite'):
        BrakeTorqueFit('bad', np.full((3, 3), np.nan))
    with pytest.raises(ValueError):
        PressureLimits(pushout=10.0, linear_limit=5.0, reservoir=20.0, speed_range=(1.0, 2.0))
