"""The fully laden variant (config/vehicle_gvw.yaml): half GVW plus point-mass freight to 80 000 lb."""
from __future__ import annotations

import pytest

from jackknife_ros.common.config import ConfigError
from jackknife_ros.vehicle.params import (
    GRAVITY,
    PointMass,
    add_payload,
    check_static_balance,
    load_vehicle,
    remove_payload,
)

LB = 4.4482216152605   # N per lbf


def test_gvw_static_loads_balance_and_meet_the_federal_limits():
    half, gvw = load_vehicle('half_gvw'), load_vehicle('gvw')
    res = check_static_balance(gvw, tolerance=1e-9)
    assert max(abs(v) for v in res.values()) < 1e-9
    assert gvw.total_mass * GRAVITY / LB == pytest.approx(80_000, rel=1e-3)    # 23 CFR 658.17(b)
    w = gvw.static_axle_loads
    for tandem in (w[1] + w[2], w[3] + w[4]):
        assert tandem / LB == pytest.approx(34_000, rel=0.01)                  # 23 CFR 658.17(c)
    assert w[0] / LB < 20_000 and w[0] > half.static_axle_loads[0]
    # The tractor is the same; the freight moves the trailer's CG forward of the half-GVW one.
    assert (gvw.m1, gvw.J1, gvw.a) == (half.m1, half.J1, half.a)
    assert gvw.d < half.d and gvw.J2 > half.J2 and gvw.heights.cg_trailer == 1.70
    # Heavier axles, stiffer tires (the tire model's load sensitivity).
    assert all(g > h for g, h in zip(gvw.cornering_stiffness, half.cornering_stiffness))


def test_adding_then_removing_a_payload_gives_back_the_rig():
    half = load_vehicle('half_gvw')
    load = [PointMass(3000.0, 1.5), PointMass(2000.0, 9.0)]
    back = remove_payload(add_payload(half, load, 'heavier'), load, 'back')
    for k in ('m2', 'd', 'J2'):
        assert getattr(back, k) == pytest.approx(getattr(half, k), rel=1e-9), k
    # Derived loads come from statics; the half-GVW file's are the source's annotations (within 0.4 %).
    assert back.static_axle_loads == pytest.approx(half.static_axle_loads, rel=5e-3)
    assert back.kingpin_load == pytest.approx(half.kingpin_load, rel=5e-3)


def test_a_derived_file_takes_exactly_one_payload_change(tmp_path):
    base = tmp_path / 'base.yaml'
    base.write_text(open(load_vehicle('half_gvw').source).read())
    both = tmp_path / 'both.yaml'
    both.write_text('derive_from: base.yaml\nremove_payload: [{mass: 1, x_behind_kingpin: 1}]\n'
                    'add_payload: [{mass: 1, x_behind_kingpin: 1}]\n')
    with pytest.raises(ConfigError, match='exactly one of remove_payload and add_payload'):
        load_vehicle(both)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('derive_from: base.yaml\nadd_payload: [{mass: -5, x_behind_kingpin: 1}]\n')
    with pytest.raises(ConfigError, match=r'add_payload\[0\]\.mass'):
        load_vehicle(bad)
