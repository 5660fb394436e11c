"""The stability controller: each instability gets its countermeasure on its axle group, only where
the group's ABS cannot keep the wheels rolling; the intervention ends with hysteresis once the hitch
state is back in the safe region; its frames are what the brakes accept; in the simulator it saves
a jackknife run and leaves a run with both ABS working alone."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from jackknife_ros.can.intervention import AXLE_GROUP_HUBS, AxleGroup, AxleGroupMode, XbrControlMode
from jackknife_ros.can.intervention_receiver import InterventionReceiver
from jackknife_ros.common.config import ConfigError
from jackknife_ros.mitigation.config import StabilityConfig
from jackknife_ros.mitigation.controller import ControllerInputs, StabilityController
from jackknife_ros.mitigation.strategy import Instability, hitch_safe, hitch_trend
from jackknife_ros.observer.warning import WarningLevel
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.brakes.arbitration import make_arbitration
from sim_nodes.brakes.config import load_brake_config

SPEED = 20.0            # m/s
DEMAND = 600e3          # Pa
DT = 0.01
LEFT = math.radians(2.0)     # road-wheel steer of a left turn


@pytest.fixture(scope='module')
def rig():
    return load_brake_config('air_drum'), load_vehicle('half_gvw')


@pytest.fixture
def controller(half_gvw):
    return StabilityController(half_gvw)


def _wheels(locked: tuple[AxleGroup, ...] = (), slip: float = -1.0) -> np.ndarray:
    w = np.full(10, SPEED)
    for g in locked:
        w[list(AXLE_GROUP_HUBS[g])] = SPEED * (1.0 + slip)
    return w


def _inputs(t: float, locked=(), *, warning=WarningLevel.OK, cause=None, hitch=(0.0, 0.0), abs_ok=False,
            demand=DEMAND, steer=LEFT, valid=True, yaw_rate=math.nan, abs_working=None,
            regulating=False) -> ControllerInputs:
    return ControllerInputs(t=t, wheel_speed=_wheels(locked), longitudinal_accel=0.0, steer=steer,
                            hitch_angle=hitch[0], hitch_rate=hitch[1], hitch_valid=valid, warning=warning,
                            cause=cause, driver_demand=demand, group_pressure=(DEMAND,) * 3,
                            abs_working=abs_working or (abs_ok,) * 3, yaw_rate=yaw_rate,
                            trailer_abs_regulating=regulating)


def _run(ctl: StabilityController, t0: float, t1: float, **kw):
    dec = None
    for k in range(round((t1 - t0) / DT)):
        dec = ctl.step(_inputs(t0 + k * DT, **kw))
    return dec


def _modes(ctl: StabilityController) -> tuple[AxleGroupMode, ...]:
    return tuple(ch.mode for ch in ctl.channels)


@pytest.mark.parametrize('locked, group, cause', [
    ((AxleGroup.DRIVE,), AxleGroup.DRIVE, Instability.TRACTOR_JACKKNIFE),
    ((AxleGroup.TRAILER,), AxleGroup.TRAILER, Instability.TRAILER_SWING),
    ((AxleGroup.STEER,), AxleGroup.STEER, Instability.PLOUGH_OUT),
])
def test_each_instability_is_answered_on_its_own_axle_group(controller, locked, group, cause):
    """A locked drive tandem is released (steer and trailer keep braking: the trailer stretches the
    rig), a locked trailer is released, a locked steer axle is released."""
    _run(controller, 0.0, 0.5)
    dec = _run(controller, 0.5, 0.65, locked=locked, warning=WarningLevel.CAUTION, cause=cause)
    assert dec.active and dec.cause == cause
    modes = _modes(controller)
    assert modes[group] == AxleGroupMode.RELEASE
    assert all(m == AxleGroupMode.NONE for g, m in enumerate(modes) if g != group)
    assert dec.intervention.command(group).allowed_pressure(DEMAND) == 0.0


def test_the_warning_arms_the_cause_group_on_weaker_slip(controller):
    """15-30 % slip is no lock, but with the warning naming a tractor jackknife it releases the drive
    tandem; the same slip without a warning does not."""
    quiet = StabilityController(controller.vehicle)
    for ctl, warning in ((controller, WarningLevel.CAUTION), (quiet, WarningLevel.OK)):
        for k in range(15):
            inp = _inputs(k * DT, warning=warning, cause=Instability.TRACTOR_JACKKNIFE)
            inp.wheel_speed[list(AXLE_GROUP_HUBS[AxleGroup.DRIVE])] = SPEED * 0.8
            ctl.step(inp)
    assert controller.channels[AxleGroup.DRIVE].mode == AxleGroupMode.RELEASE
    assert _modes(quiet) == (AxleGroupMode.NONE,) * 3 and quiet.last.intervention is None


def test_the_steer_axle_is_held_while_the_drive_tandem_slides(controller):
    """Both tractor axles locked: the drive tandem is released first; easing the front with a
    sliding rear would spin the tractor."""
    _run(controller, 0.0, 0.2)
    _run(controller, 0.2, 0.4, locked=(AxleGroup.STEER, AxleGroup.DRIVE))
    assert _modes(controller)[AxleGroup.DRIVE] == AxleGroupMode.RELEASE
    assert controller.last.intervention.command(AxleGroup.STEER).mode == AxleGroupMode.NONE


@pytest.mark.parametrize('drive_slip, eased', [(-0.08, False), (-0.02, True)])
def test_a_locked_steer_axle_is_eased_only_while_the_drive_tandem_truly_rolls(controller, drive_slip, eased):
    """The rear must roll, not merely stay short of a lock: with the drive tandem at 8 % slip (near
    the peak of its tire, where it has little lateral force to spare) the locked steer axle keeps
    the driver's demand; with the drive tandem at 2 % it is released."""
    _run(controller, 0.0, 0.2)
    for k in range(20):
        inp = _inputs(0.2 + k * DT, locked=(AxleGroup.STEER,))
        inp.wheel_speed[list(AXLE_GROUP_HUBS[AxleGroup.DRIVE])] = SPEED * (1.0 + drive_slip)
        controller.step(inp)
    assert controller.config.steer_ease_drive_slip < -drive_slip or eased
    steer = controller.last.intervention.command(AxleGroup.STEER).mode if controller.last.active else AxleGroupMode.NONE
    assert (steer == AxleGroupMode.RELEASE) == eased
    assert _modes(controller)[AxleGroup.DRIVE] == AxleGroupMode.NONE


@pytest.mark.parametrize('cause', [Instability.TRACTOR_JACKKNIFE, Instability.TRAILER_SWING])
def test_a_working_abs_is_left_to_do_its_job(controller, cause):
    """Even a warned trailer swing with a trailer wheel sliding (a 2S/2M trailer ABS senses one
    axle only) is left to the working ABS: releasing the trailer of a stable rig with both ABS
    working only lengthens its stop."""
    dec = _run(controller, 0.0, 1.0, locked=(AxleGroup.DRIVE, AxleGroup.TRAILER), abs_ok=True,
               warning=WarningLevel.WARNING, cause=cause)
    assert not dec.active and controller.frames(1.0) == []


def test_no_intervention_without_braking_or_below_walking_pace(controller):
    assert not _run(controller, 0.0, 0.5, locked=(AxleGroup.DRIVE,), demand=0.0).active
    slow = StabilityController(controller.vehicle)
    for k in range(50):
        inp = _inputs(k * DT, locked=(AxleGroup.DRIVE,))
        inp.wheel_speed[:] = np.where(inp.wheel_speed > 1.0, 2.0, 0.0)
        assert not slow.step(inp).active


@pytest.mark.parametrize('held_slip', [0.0, 0.03])
def test_a_released_group_is_reapplied_as_a_limit_then_freed_with_hysteresis(half_gvw, held_slip):
    """After the release the wheels spin up: the group is re-applied as a limit below the pressure
    at which it broke away. While the warning lasts the limit does not rise; while the hitch state
    stays outside the safe region (here between the safe region and the divergence thresholds) the
    cause's group is not handed back, and brakes more (its limit rises up to the driver's demand)
    only with held_slip > 0 and its wheels rolling below it; once the hitch state has been back
    inside for safe_time, it is handed back."""
    controller = StabilityController(half_gvw, StabilityConfig(held_slip=held_slip))
    c = controller.config
    jk = dict(warning=WarningLevel.CAUTION, cause=Instability.TRACTOR_JACKKNIFE)
    _run(controller, 0.0, 0.2)
    _run(controller, 0.2, 0.35, locked=(AxleGroup.DRIVE,), **jk)
    drive = controller.channels[AxleGroup.DRIVE]
    assert drive.mode == AxleGroupMode.RELEASE
    _run(controller, 0.35, 0.45, **jk)                    # wheels roll again, still warned
    assert drive.mode == AxleGroupMode.LIMIT and 0.0 < drive.fraction < 1.0
    limit_warned = drive.limit
    _run(controller, 0.45, 0.65, **jk)
    assert drive.limit == pytest.approx(limit_warned)     # no rise while the warning lasts
    steady = controller.reference.hitch_angle(LEFT, SPEED)
    between = (steady - (c.safe_angle + c.divergence_angle) / 2, 0.0)   # outside the safe region, not diverging
    _run(controller, 0.65, 0.7, hitch=between)
    assert drive.mode == AxleGroupMode.LIMIT
    assert limit_warned < drive.limit < DEMAND if held_slip else drive.limit == pytest.approx(limit_warned)
    _run(controller, 0.7, 12.0, hitch=between)
    assert drive.mode == AxleGroupMode.LIMIT                                 # held
    assert drive.limit == pytest.approx(DEMAND if held_slip else limit_warned)
    safe = (steady, 0.0)
    _run(controller, 12.0, 12.0 + c.safe_time - 0.05, hitch=safe)
    assert drive.mode == AxleGroupMode.LIMIT
    dec = _run(controller, 12.0 + c.safe_time - 0.05, 12.0 + c.safe_time + 3.0, hitch=safe)
    assert drive.mode == AxleGroupMode.NONE and not dec.active


def test_without_a_supported_estimate_the_yaw_rate_tells_when_the_rig_follows_again(controller):
    """The observer freezes its WARNING when its estimate becomes unsupported: that is no longer
    urgent, and the measured yaw rate against the steady one decides when the cause's group is
    handed back."""
    jk = dict(warning=WarningLevel.WARNING, cause=Instability.TRACTOR_JACKKNIFE)
    _run(controller, 0.0, 0.2)
    _run(controller, 0.2, 0.35, locked=(AxleGroup.DRIVE,), **jk)
    drive = controller.channels[AxleGroup.DRIVE]
    assert drive.mode == AxleGroupMode.RELEASE
    r_ss = controller.reference.yaw_rate(LEFT, SPEED)
    spinning = r_ss + math.radians(10.0)
    _run(controller, 0.35, 3.0, valid=False, yaw_rate=spinning, **jk)
    assert drive.mode == AxleGroupMode.LIMIT                              # held: the tractor still yaws away
    dec = _run(controller, 3.0, 8.0, valid=False, yaw_rate=r_ss, **jk)
    assert drive.mode == AxleGroupMode.NONE and not dec.active


def test_the_frames_are_accepted_by_the_brakes_and_end_with_one_all_off_pair(controller):
    rx = InterventionReceiver()
    sent = []
    for k in range(30):     # still limited at 0.3 s (the limit reaches the demand later)
        t = k * DT
        locked = (AxleGroup.DRIVE,) if 0.1 <= t < 0.2 else ()
        controller.step(_inputs(t, locked=locked))
        for msg in controller.frames(t):
            sent.append((t, msg))
            assert rx.receive(msg, t).accepted
        if controller.last.active:
            assert rx.status(t).axle_group_request is not None
    times = sorted({t for t, _ in sent})
    assert np.allclose(np.diff(times[:-1]), 0.02)          # 20 ms while active
    assert all(sum(t == u for u, _ in sent) == 2 for t in times)   # XBR and axle groups each time
    controller.channels[AxleGroup.DRIVE].reset()          # end the intervention
    controller.step(_inputs(0.3))
    last = controller.frames(0.3)
    assert len(last) == 2 and all(rx.receive(m, 0.3).accepted for m in last)
    st = rx.status(0.31)
    assert st.axle_group_request is None and st.xbr_request is None and not rx.status(0.4).faults   # idle
    assert controller.frames(0.32) == []


TRACTOR_ABS_FAILED = (False, False, True)
#: Tractor ABS failed, the trailer's working and seen regulating.
TRAILER_ABS = dict(abs_working=TRACTOR_ABS_FAILED, regulating=True)


def test_with_the_trailer_abs_working_a_tractor_jackknife_brakes_the_trailer_harder_by_xbr(controller, rig):
    """Tractor ABS failed, trailer ABS working, drive tandem locked: the drive tandem is released, the
    XBR (maximum mode) asks the brakes for xbr_deceleration, and the steer axle, whose ABS has failed,
    is held at the driver's demand. Through the arbitration: the trailer's demand rises above the
    driver's, the steer axle's cap is the driver's, the drive tandem's zero."""
    jk = dict(warning=WarningLevel.CAUTION, cause=Instability.TRACTOR_JACKKNIFE, **TRAILER_ABS)
    _run(controller, 0.0, 0.2, **TRAILER_ABS)
    dec = _run(controller, 0.2, 0.35, locked=(AxleGroup.DRIVE,), **jk)
    assert dec.active and dec.xbr is not None
    assert dec.xbr.control_mode == XbrControlMode.MAXIMUM
    assert dec.xbr.acceleration_demand == pytest.approx(-controller.config.xbr_deceleration)
    iv = dec.intervention
    assert iv.drive.mode == AxleGroupMode.RELEASE and iv.trailer.mode == AxleGroupMode.NONE
    assert iv.steer.mode == AxleGroupMode.LIMIT and iv.steer.allowed_fraction == 1.0
    arb, pn = make_arbitration(*rig), SimpleNamespace(hub_cap=np.full(10, math.inf), trailer_line_cap=math.inf)
    frames = controller.frames(0.35)
    assert {m.arbitration_id for m in frames} == {0x0CEF0BFD, 0x0C040BFD}
    for m in frames:
        assert arb.receive(m, 0.35).accepted
    demand = arb.step(0.35, DEMAND / 2, np.full(10, 40.0), pn)
    assert demand > DEMAND / 2 and math.isinf(pn.trailer_line_cap)
    assert pn.hub_cap[0] == pytest.approx(DEMAND / 2) and pn.hub_cap[2] == 0.0


@pytest.mark.parametrize('abs_working, regulating, cause', [
    ((False, False, False), False, Instability.TRACTOR_JACKKNIFE),   # trailer would lock
    ((False, False, True), False, Instability.TRACTOR_JACKKNIFE),    # trailer ABS never seen working
    ((False, False, True), True, Instability.TRAILER_SWING),         # braking the swing
])
def test_no_extra_braking_where_it_would_lock_wheels_or_push_a_swinging_trailer(controller, abs_working, regulating,
                                                                                 cause):
    """With the trailer ABS failed or never seen regulating (a trailer without an ABS ECU reports
    no fault either), or answering a trailer swing, the XBR asks for nothing: it is sent with
    override disabled and the brakes take it as no request."""
    kw = dict(warning=WarningLevel.CAUTION, cause=cause, abs_working=abs_working, regulating=regulating)
    locked = (AxleGroup.DRIVE,)
    _run(controller, 0.0, 0.2, abs_working=abs_working, regulating=regulating)
    dec = _run(controller, 0.2, 0.35, locked=locked, **kw)
    assert dec.active and dec.xbr is None
    rx = InterventionReceiver()
    for m in controller.frames(0.35):
        assert rx.receive(m, 0.35).accepted
    st = rx.status(0.35)
    assert st.axle_group_request is not None and st.xbr_request is None and not st.dtcs()


def test_no_xbr_while_the_trailer_slips_beyond_its_target(controller):
    """A 2S/2M trailer ABS holds its sensed axle only: once the trailer's worst wheel slips beyond
    the trailer's target slip the XBR stops asking, the axle-group intervention goes on."""
    jk = dict(warning=WarningLevel.CAUTION, cause=Instability.TRACTOR_JACKKNIFE, **TRAILER_ABS)
    _run(controller, 0.0, 0.2, **TRAILER_ABS)
    assert _run(controller, 0.2, 0.35, locked=(AxleGroup.DRIVE,), **jk).xbr is not None
    inp = _inputs(0.36, locked=(AxleGroup.DRIVE,), **jk)
    inp.wheel_speed[list(AXLE_GROUP_HUBS[AxleGroup.TRAILER])[-1]] = SPEED * (1.0 - 2 * controller.config.trailer.target_slip)
    dec = controller.step(inp)
    assert dec.active and dec.xbr is None


@pytest.mark.parametrize('warning_limit', [1.0, 0.5])
def test_a_warning_limits_the_cause_group_before_its_wheels_slip_when_configured(half_gvw, warning_limit):
    """warning_limit < 1: the warning alone limits the failed-ABS cause group to that fraction of the
    driver's demand; 1 (waiting for slip evidence): the rolling group is left alone."""
    ctl = StabilityController(half_gvw, StabilityConfig(warning_limit=warning_limit))
    dec = _run(ctl, 0.0, 0.1, warning=WarningLevel.CAUTION, cause=Instability.TRACTOR_JACKKNIFE)
    drive = ctl.channels[AxleGroup.DRIVE]
    if warning_limit < 1.0:
        assert dec.active and drive.mode == AxleGroupMode.LIMIT
        assert drive.fraction == pytest.approx(warning_limit)
        assert all(ch.mode == AxleGroupMode.NONE for ch in ctl.channels if ch is not drive)
        ok = StabilityController(half_gvw, StabilityConfig(warning_limit=warning_limit))
        assert not _run(ok, 0.0, 0.1, warning=WarningLevel.CAUTION, cause=Instability.TRACTOR_JACKKNIFE,
                        abs_ok=True).active                       # a working ABS is left alone
    else:
        assert not dec.active and drive.mode == AxleGroupMode.NONE


def test_no_xbr_without_the_driver_braking(controller):
    """An intervention never brakes on its own: when the driver lets go, the XBR is off."""
    jk = dict(warning=WarningLevel.CAUTION, cause=Instability.TRACTOR_JACKKNIFE, **TRAILER_ABS)
    _run(controller, 0.0, 0.2, **TRAILER_ABS)
    assert _run(controller, 0.2, 0.35, locked=(AxleGroup.DRIVE,), **jk).xbr is not None
    dec = _run(controller, 0.35, 0.37, locked=(AxleGroup.DRIVE,), demand=0.0, **jk)
    assert dec.xbr is None


def test_hitch_trend_and_safe_region_signs(half_gvw):
    c = StabilityConfig()
    d = math.radians(10.0)
    # left turn (+1): articulation running to the inside (more negative) is the tractor jackknife
    assert hitch_trend(-d, -d, 0.0, 1.0, c) == Instability.TRACTOR_JACKKNIFE
    assert hitch_trend(d, d, 0.0, 1.0, c) == Instability.TRAILER_SWING
    assert hitch_trend(d, d, 0.0, -1.0, c) == Instability.TRACTOR_JACKKNIFE
    assert hitch_trend(d, -d, 0.0, 1.0, c) == Instability.NONE       # coming back
    assert hitch_trend(d, d, 0.0, 0.0, c) == Instability.NONE        # straight: no side
    assert hitch_safe(0.01, 0.01, 0.0, c) and not hitch_safe(math.nan, 0.0, 0.0, c)


def test_the_config_rejects_a_safe_region_outside_the_divergence_thresholds():
    with pytest.raises(ConfigError, match='safe_angle_deg'):
        StabilityConfig.from_mapping({'safe_angle_deg': 6.0})
    with pytest.raises(ConfigError, match='drive.arm_slip'):
        StabilityConfig.from_mapping({'drive': {'arm_slip': 0.5}})


# --- in process: the same controller and arbitration in the simulator --------------------------------

def test_in_process_mitigation_saves_a_jackknife_run_through_the_brakes_only():
    """Both ABS off, half treadle, μ 0.55: a jackknife without mitigation; with it the drive tandem
    is released and the run ends stable. The driver's commands are not touched (the recorded treadle
    is the driver's), only the brakes' arbitration acts, on valid frames."""
    from jackknife_ros.cli.sim_cmds import run_sim
    from jackknife_ros.mitigation.in_process import StabilityIntervention
    from sim_nodes.scenarios import get_scenario
    from sim_nodes.simulation import simulate

    sc = get_scenario('bit-half-mu055-absoff-drum-half')
    off = simulate(sc, 0, record_frames=False)
    iv = StabilityIntervention(t_on=0.0)
    on = simulate(sc, 0, record_frames=False, intervention=iv)
    assert off.summary['outcome'] == 'jackknife' and on.summary['outcome'] == 'stable'
    rep = iv.report()
    assert rep['intervened'] and rep['releases'].get('drive', 0) >= 1
    assert rep['causes'].get('tractor_jackknife', 0) > 0
    assert rep['receiver']['AxleGroupIntervention.accepted'] > 25
    assert rep['receiver']['XBR.accepted'] == rep['receiver']['AxleGroupIntervention.accepted']
    assert len(rep['receiver']) == 2                       # nothing refused, nothing timed out
    n = min(off.t.size, on.t.size)
    assert np.array_equal(off.series['treadle'][:n], on.series['treadle'][:n])
    drive = list(AXLE_GROUP_HUBS[AxleGroup.DRIVE])
    k = int(np.argmax(iv.series['drive_mode'] == 2)) + 20     # 0.2 s into the first release
    assert np.all(on.series['chamber_pressure'][k][drive] < 0.3 * off.series['chamber_pressure'][k][drive])
    cli = run_sim(sc.name, 0, observer=False, mitigation=True)
    assert cli['outcome'] == 'stable' and cli['mitigation']['first_t'] == rep['first_t']


def test_in_process_mitigation_leaves_a_run_with_both_abs_working_alone():
    from jackknife_ros.mitigation.in_process import StabilityIntervention
    from sim_nodes.scenarios import get_scenario
    from sim_nodes.simulation import simulate

    sc = get_scenario('bit-half-mu030-abson-drum-full')
    off = simulate(sc, 0, record_frames=False)
    iv = StabilityIntervention(t_on=0.0)
    on = simulate(sc, 0, record_frames=False, intervention=iv)
    assert not iv.report()['intervened']
    assert on.summary['stopping_distance_m'] == off.summary['stopping_distance_m']
    assert np.array_equal(on.series['hitch_angle'], off.series['hitch_angle'])


@pytest.mark.parametrize('name', ['bit-half-mu030-tractoroff-disc-full', 'bit-empty-mu030-absoff-drum-full'])
def test_a_stable_run_with_a_failed_abs_stays_stable_with_mitigation(name):
    """Stable without mitigation, a failed ABS locking wheels: the controller acts on the locked
    groups and the run still ends stable. Handing locked tractor wheels back at 5 m/s once let the
    tractor yaw in while it stopped; the groups stay supervised down to min_speed (2.5 m/s)."""
    from jackknife_ros.mitigation.in_process import StabilityIntervention
    from sim_nodes.scenarios import get_scenario
    from sim_nodes.simulation import simulate

    sc = get_scenario(name)
    iv = StabilityIntervention(t_on=0.0)
    assert simulate(sc, 0, record_frames=False).summary['outcome'] == 'stable'
    on = simulate(sc, 0, record_frames=False, intervention=iv)
    assert iv.report()['intervened'] and on.summary['outcome'] == 'stable'
