"""Brake arbitration: the driver's demand against the stability intervention, per axle group.

Rules (can.md "Stability intervention", issue #11): a valid axle-group request limits or releases a
group relative to the driver's demand; a valid XBR may raise the demand; a request that times out
(three cycles), fails its counter/checksum or is out of range is ignored, the driver's demand comes
back and a DM1 code says why; the ABS keeps acting below the limits. 10⁴ fuzzed or replayed frames
never reduce braking below the driver's demand outside a valid request."""
from __future__ import annotations

import math
import random
from types import SimpleNamespace

import numpy as np
import pytest
from _intervention_stream import CYCLE, Oracle, stream

# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.can.intervention import (
    AXLE_GROUP_HUBS,
    AxleGroup,
    AxleGroupCommand,
    AxleGroupIntervention,
    AxleGroupMode,
    ExternalBrakeRequest,
    InterventionEncoder,
    XbrControlMode,
)
from jackknife_ros.can.intervention_receiver import FMI_ABNORMAL_UPDATE_RATE, FMI_NETWORK_DATA_IN_ERROR, FRAME_SPN
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.brakes.arbitration import make_arbitration
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.pneumatics import N_HUBS
from sim_nodes.brakes.system import BrakeSystem

DRIVER = 400e3                    # Pa
HUB_SPEED = np.full(N_HUBS, 40.0)  # rad/s, about 80 km/h
DRIVE_HUBS = list(AXLE_GROUP_HUBS[AxleGroup.DRIVE])
STEER_HUBS = list(AXLE_GROUP_HUBS[AxleGroup.STEER])
AXLE_SPN = FRAME_SPN['AxleGroupIntervention']
XBR_SPN = FRAME_SPN['XBR']


def _pneumatics():
    return SimpleNamespace(hub_cap=np.full(N_HUBS, math.inf), trailer_line_cap=math.inf)


@pytest.fixture(scope='module')
def rig():
    return load_brake_config('air_drum'), load_vehicle('half_gvw')


def _arbitration(rig):
    return make_arbitration(*rig)


def test_a_valid_request_limits_and_releases_groups_relative_to_the_driver(rig):
    arb, pn, enc = _arbitration(rig), _pneumatics(), InterventionEncoder()
    iv = AxleGroupIntervention(drive=AxleGroupCommand(AxleGroupMode.RELEASE),
                               trailer=AxleGroupCommand(AxleGroupMode.LIMIT, 0.5))
    arb.receive(enc.encode_axle_groups(iv), 0.0)
    demand = arb.step(0.0, DRIVER, HUB_SPEED, pn)
    assert demand == DRIVER                                  # no XBR: the driver's demand
    assert np.all(pn.hub_cap[DRIVE_HUBS] == 0.0)            # released
    assert np.all(np.isinf(pn.hub_cap[STEER_HUBS]))          # steer keeps the driver's demand
    assert pn.trailer_line_cap == pytest.approx(0.5 * DRIVER, abs=0.004 * DRIVER)
    st = arb.state
    assert st.source == 'intervention' and st.group_mode == ('none', 'release', 'limit') and not st.dtcs


def test_a_limited_group_never_gets_more_than_the_driver_asked_even_under_an_xbr(rig):
    arb, pn, enc = _arbitration(rig), _pneumatics(), InterventionEncoder()
    arb.receive(enc.encode_axle_groups(AxleGroupIntervention(drive=AxleGroupCommand(AxleGroupMode.LIMIT, 0.8))), 0.0)
    arb.receive(enc.encode_xbr(ExternalBrakeRequest(XbrControlMode.MAXIMUM, -4.0, 1.0)), 0.0)
    demand = arb.step(0.0, 100e3, HUB_SPEED, pn)
    assert demand > 100e3                                   # a valid XBR raises the demand ...
    assert np.all(pn.hub_cap[DRIVE_HUBS] <= 0.8 * 100e3 + 500)   # ... but not above a limit of the driver's
    assert arb.state.xbr_pressure == pytest.approx(demand)


def test_xbr_addition_and_maximum_modes(rig):
    for mode in (XbrControlMode.MAXIMUM, XbrControlMode.ADDITION):
        arb, pn, enc = _arbitration(rig), _pneumatics(), InterventionEncoder()
        arb.receive(enc.encode_xbr(ExternalBrakeRequest(mode, -2.0, 1.0)), 0.0)
        d = arb.step(0.0, 50e3, HUB_SPEED, pn)
        x = arb.state.xbr_pressure
        assert x > 0.0
        assert d == pytest.approx(max(50e3, x) if mode == XbrControlMode.MAXIMUM else 50e3 + x)
    # a stronger deceleration needs more pressure
    arb = _arbitration(rig)
    assert arb.feed_forward.pressure(4.0, 20.0) > arb.feed_forward.pressure(2.0, 20.0) > 0.0


def test_silence_for_three_cycles_brings_the_driver_back_and_dm1_says_timeout(rig):
    arb, pn, enc = _arbitration(rig), _pneumatics(), InterventionEncoder()
    iv = AxleGroupIntervention(drive=AxleGroupCommand(AxleGroupMode.RELEASE))
    t = 0.0
    for k in range(5):
        arb.receive(enc.encode_axle_groups(iv), k * CYCLE)
    last = 4 * CYCLE
    while t <= last + 3 * CYCLE:
        arb.step(t, DRIVER, HUB_SPEED, pn)
        assert np.all(pn.hub_cap[DRIVE_HUBS] == 0.0), t
        t += 0.01
    t = last + 3 * CYCLE + 0.011
    arb.step(t, DRIVER, HUB_SPEED, pn)
    assert np.all(np.isinf(pn.hub_cap)) and math.isinf(pn.trailer_line_cap)
    st = arb.state
    assert st.source == 'driver' and st.demand == DRIVER
    assert (AXLE_SPN, FMI_ABNORMAL_UPDATE_RATE) in {(d.spn, d.fmi) for d in st.dtcs}
    assert 'timeout' in st.reasons['AxleGroupIntervention']


@pytest.mark.parametrize('spoil, reason', [
    (lambda d: d.__setitem__(7, d[7] ^ 0x10), 'bad_checksum'),
    (lambda d: d.__setitem__(1, 0xFB), 'reserved'),           # drive fraction raw 251: beyond 100 %
    (None, 'counter_repeat'),
])
def test_a_refused_frame_brings_the_driver_back_at_once_and_dm1_says_why(rig, spoil, reason):
    from _intervention_stream import signed
    arb, pn, enc = _arbitration(rig), _pneumatics(), InterventionEncoder()
    iv = AxleGroupIntervention(drive=AxleGroupCommand(AxleGroupMode.LIMIT, 0.3))
    good = enc.encode_axle_groups(iv)
    arb.receive(good, 0.0)
    arb.step(0.0, DRIVER, HUB_SPEED, pn)
    assert np.all(pn.hub_cap[DRIVE_HUBS] < DRIVER)
    if spoil is None:
        bad = bytes(good.data)                                  # the same frame again: a replay
    else:
        nxt = bytearray(enc.encode_axle_groups(iv).data)
        spoil(nxt)
        bad = signed(good.arbitration_id, bytes(nxt[:7]), nxt[7] & 0x0F) if reason == 'reserved' else bytes(nxt)
    verdict = arb.receiver.receive_frame(good.arbitration_id, bad, CYCLE)
    assert not verdict.accepted and reason in verdict.reason
    arb.step(CYCLE, DRIVER, HUB_SPEED, pn)
    assert np.all(np.isinf(pn.hub_cap)) and arb.state.source == 'driver'
    assert (AXLE_SPN, FMI_NETWORK_DATA_IN_ERROR) in {(d.spn, d.fmi) for d in arb.state.dtcs}


def test_the_abs_keeps_dumping_below_a_limit_and_the_chambers_follow_the_request(rig):
    """In the brake system: a released drive tandem exhausts while steer and trailer follow the
    driver; when the frames stop, the drive chambers come back to the driver's demand."""
    cfg, vehicle = rig
    bs = BrakeSystem(cfg, vehicle, 'off', 'off', 1e-3)
    arb = bs.accept_interventions()
    enc = InterventionEncoder()
    iv = AxleGroupIntervention(drive=AxleGroupCommand(AxleGroupMode.RELEASE))
    omega = np.full(N_HUBS, 30.0)
    for k in range(1500):                 # 1.5 s at 1 kHz; frames every 20 ms for the first second
        t = k * 1e-3
        if k % 20 == 0 and t < 1.0:
            arb.receive(enc.encode_axle_groups(iv), t)
        bs.step(DRIVER, omega, omega)
        if k == 990:
            p_released = bs.chamber_pressure.copy()
    assert np.all(p_released[DRIVE_HUBS] < 5e3)
    assert np.all(p_released[STEER_HUBS] > 0.9 * DRIVER) and np.all(p_released[6:] > 0.9 * DRIVER)
    assert np.all(bs.chamber_pressure[DRIVE_HUBS] > 0.8 * DRIVER)
    assert arb.state.source == 'driver'


def test_ten_thousand_fuzzed_or_replayed_frames_never_reduce_braking_outside_a_valid_request(rig):
    """Against the independent oracle: at every control period, a group is below the driver's demand
    only as the latest valid, fresh axle-group request says, and the demand is above the driver's
    only as the latest valid, fresh XBR says."""
    arb, pn, oracle = _arbitration(rig), _pneumatics(), Oracle()
    rng = random.Random(5)
    latest: dict[str, tuple[float, object]] = {}
    reduced = raised = fallbacks = 0
    snapshot: dict[str, tuple[float, object]] = {}
    updates = 0
    for ident, data, t in stream(23, 10_000):
        v = arb.receiver.receive_frame(ident, data, t)
        assert v.accepted == oracle.valid(ident, data, t)
        if v.accepted:
            latest[v.frame] = (t, v.value)
        else:
            latest.pop(v.frame, None)
        driver = rng.uniform(0.0, 700e3)
        before = arb.state
        demand = arb.step(t, driver, HUB_SPEED, pn)
        if arb.state is not before:
            snapshot = dict(latest)          # what the arbitration saw at its update
            updates += 1
        t_upd = arb.state.t
        assert t - t_upd < arb.period + 1e-9

        def fresh(frame: str):
            if frame not in snapshot:
                return None
            t_valid, value = snapshot[frame]
            return value if value.active and t_upd - t_valid <= 3 * CYCLE else None

        groups = fresh('AxleGroupIntervention')
        caps = [pn.hub_cap[STEER_HUBS[0]], pn.hub_cap[DRIVE_HUBS[0]], pn.trailer_line_cap]
        for g, cap in zip(AxleGroup, caps):
            if groups is None or groups.command(g).mode == AxleGroupMode.NONE:
                assert math.isinf(cap), (t, g, cap)
            else:
                assert cap == pytest.approx(groups.command(g).allowed_pressure(driver), abs=1.0)
                assert cap <= driver + 1e-6
                reduced += cap < driver
        xbr = fresh('XBR')
        if xbr is None:
            assert demand == driver
        else:
            assert demand >= driver
            raised += demand > driver
        if arb.state.source == 'driver' and arb.state.dtcs:
            fallbacks += 1
    assert updates > 5000 and reduced > 300 and raised > 300 and fallbacks > 1000
