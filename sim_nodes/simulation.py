"""Run a scenario in-process: plant, air brakes and ABS, driver, road and sensors, no ROS.

:func:`simulate` is what ``jackknife sim``, the studies and the tests call. The brake system and
ABS are stepped directly every plant step; the driver and the sensors run at the driver period
(100 Hz). The result holds the 100 Hz time series, the sensor frames the observer would receive,
the events (first steering input, brake application, end of run) and a JSON-able summary.

An *intervention* (:mod:`sim_nodes.interventions`: the driver releasing the brakes, a stability
controller) may change every driver period's command; :func:`run_periods` can stop at a period
boundary and resume, so that a run can be copied there (the point-of-no-return bisection does).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, Callable, Sequence

import numpy as np

from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_FAILED, ABS_READY, SensorFrame
from jackknife_ros.vehicle.linear_model import steady_state_gains
from jackknife_ros.vehicle.params import VehicleParams, load_vehicle
from sim_nodes.brakes.abs_controller import AbsController
from sim_nodes.brakes.abs_kernel import CompiledAbsController
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.system import BrakeSystem
from sim_nodes.brakes.torque import PressureLimits
from sim_nodes.plant.config import PlantConfig, load_plant_config
from sim_nodes.plant.truck import TruckPlant
from sim_nodes.compiled_period import LEFT_ROAD_M, compiles, run_compiled_periods
from sim_nodes.interventions import Intervention
from sim_nodes.period_kernel import HUB_SERIES, SERIES, PeriodState
from sim_nodes.scenarios import Scenario
from sim_nodes.substeps import batches, run_substeps
from sim_nodes.world.driver import Driver, DriverConfig, SteerProfile, TreadleProfile
from sim_nodes.world.road import FrictionField, LanePath, LateralOffset, Segment
from sim_nodes.world.sensors import SensorFaults, SensorSuite

#: Outcome thresholds (Dunn 2003 Ch. 4 labels, spec §8).
NEAR_JACKKNIFE_DEG = 15.0
JACKKNIFE_DEG = 60.0
#: Tractor heading off the lane direction by more than this for YAW_OUT_TIME is a yaw-out.
YAW_OUT_DEG = 30.0
YAW_OUT_TIME = 0.5
#: Half the rig's overall width, m: a wheel leaves the lane when the axle centre is further out
#: than lane_width/2 minus this.
RIG_HALF_WIDTH = 1.3



@dataclass
class SimResult:
    """A finished run: 100 Hz series (``series[name]``, hub series shaped (n, 10)), sensor frames,
    events and the summary dictionary."""

    scenario: Scenario
    seed: int
    t: np.ndarray
    series: dict[str, np.ndarray]
    frames: list[SensorFrame]
    events: dict[str, Any]
    vehicle: VehicleParams
    summary: dict[str, Any] = field(default_factory=dict)


def build_path(sc: Scenario, reference: bool = False) -> LanePath:
    """The scenario's lane centreline (``reference``: see :class:`LanePath`)."""
    segs = [Segment(length, radius, spiral) for length, radius, spiral in sc.road.segments]
    lc = sc.road.lane_change
    offset = LateralOffset(*lc) if lc is not None else None
    return LanePath(segs, offset=offset, reference=reference)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


_PEAK_AY_CACHE: dict[tuple, float] = {}


def _peak_lateral_accel_time(sc: Scenario, seed: int, fraction: float) -> float:
    """Phase II timing: when the same run without brakes first reaches ``fraction`` of its peak
    |lateral acceleration|. Cached per process: brake type and ABS do not matter without braking,
    so every tractor-off variant of a load/μ pair shares one unbraked run."""
    key = (sc.vehicle, sc.road, sc.speed, sc.speed_mode, sc.steering, sc.duration, repr(sc.sensors),
           repr(sorted(sc.driver.items())), seed, fraction)
    if key in _PEAK_AY_CACHE:
        return _PEAK_AY_CACHE[key]
    free = simulate(replace(sc, braking=None, name=sc.name + '/unbraked'), seed=seed, record_frames=False)
    ay = np.abs(free.series['lateral_accel'])
    # 0.2 s moving average so that a single noisy sample cannot set the trigger.
    k = 20
    smooth = np.convolve(ay, np.ones(k) / k, mode='same')
    peak = float(smooth.max())
    idx = int(np.argmax(smooth >= fraction * peak))
    _PEAK_AY_CACHE[key] = float(free.t[idx])
    return _PEAK_AY_CACHE[key]


@lru_cache(maxsize=32)
def _steer_per_curvature(p: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """What the driver knows of the rig: steady road-wheel steer per unit path curvature, from the
    linear 5-axle model (u / yaw-rate gain), on a speed grid (once per rig and process; read-only)."""
    speeds = np.array([0.5, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0])
    steer = np.array([u / steady_state_gains(p, u).yaw_rate_gain for u in speeds])
    for a in (speeds, steer):
        a.setflags(write=False)
    return speeds, steer


class LaneHitchReference:
    """The articulation of an ideal, slip-free rig whose tractor rear axle follows the lane
    centreline exactly: the kinematic hitch model integrated over distance along the lane.

    With e the kingpin's lead over the tractor's rear axle (tandem centre), f_t the kingpin-to-
    trailer-axle distance and κ(s) the lane curvature under the rear axle,
    ``dγ/ds = (e·κ·cos γ − sin γ)/f_t − κ``. This is what the driver is asking of the rig, including
    the lag of the trailer in and out of a tight turn; the real articulation's distance from it is
    the part that is instability rather than geometry.
    """

    def __init__(self, p: VehicleParams, path: LanePath, rear_offset: float, step: float = 0.25) -> None:
        self.e = p.tractor_wheelbase - p.c
        self.ft = p.trailer_wheelbase
        self.path = path
        self.rear_offset = rear_offset
        self.step = step
        self.s = None
        self.gamma = 0.0

    def advance(self, s_cg: float, curvature: float | None = None) -> float:
        """Move to the tractor CG's lane position ``s_cg`` (m, never backwards) and return γ (rad).

        ``curvature`` (1/m) replaces the lane's over this advance: an open-loop steering test has no
        lane to follow, its rear axle's path curvature is the slip-free tan(δ)/wheelbase.
        """
        if self.s is None:
            self.s = s_cg
            return self.gamma
        while self.s < s_cg - 1e-9:
            h = min(self.step, s_cg - self.s)
            k = curvature if curvature is not None else self.path.point(self.s + 0.5 * h - self.rear_offset)[3]
            g = self.gamma
            self.gamma = g + h * ((self.e * k * math.cos(g) - math.sin(g)) / self.ft - k)
            self.s += h
        return self.gamma


#: Reservoir pressure (Pa, the declared default) a brake demand is a fraction of when the brake
#: state does not say (EBC1's pedal position, as the brake controller reports it).
DEFAULT_RESERVOIR_PA = PressureLimits().reservoir


def _abs_state(off: bool, failed: bool, active: bool) -> float:
    if off or failed:
        return ABS_FAILED
    return ABS_ACTIVE if active else ABS_READY


def ecu_status(mode: str, failed: bool, active: bool) -> float:
    """The ABS state an ECU in ``mode`` reports, given whether a channel has failed and whether
    one is in an ABS cycle."""
    return _abs_state(mode == 'off', failed, active)


def _ecu_state(ecu: AbsController | CompiledAbsController) -> float:
    failed, active = ecu.flags() if isinstance(ecu, CompiledAbsController) else (
        bool(ecu.channel_failed.any()), bool(ecu.abs_active.any()))
    return ecu_status(ecu.mode, failed, active)


def brake_status(treadle_pa: float, brake_state: Any) -> tuple[float, float, float] | None:
    """What the brake ECUs tell the observer (EBC1 and the trailer ABS): the driver's demand as a
    fraction of the reservoir pressure and each ECU's ABS state, from the in-process
    :class:`~sim_nodes.brakes.system.BrakeSystem` (modes known) or the plant's CAN link (ABS
    activity from the modulator commands, tractor ABS health from EBC1, faults from DM1); ``None``
    before there is any brake state."""
    if brake_state is None:
        return None
    cfg = getattr(brake_state, 'config', None)
    reservoir = cfg.limits.reservoir if cfg is not None else DEFAULT_RESERVOIR_PA
    demand = min(max(float(treadle_pa) / reservoir, 0.0), 1.0)
    if hasattr(brake_state, 'tractor_abs'):
        return demand, _ecu_state(brake_state.tractor_abs), _ecu_state(brake_state.trailer_abs)
    active = np.asarray(brake_state.abs_active, dtype=bool)
    tractor_ok, trailer_ok = brake_state.abs_operational()
    return (demand, _abs_state(not tractor_ok, False, bool(active[0:4].any())),
            _abs_state(not trailer_ok, False, bool(active[4:6].any())))


@dataclass
class PeriodCommand:
    """What the driver and the scenario ask for during one driver period (held over its steps)."""

    t: float                 # s, start of the period
    steer: float             # rad, road-wheel steer of axle 1
    treadle: float           # Pa, driver's brake demand at the treadle
    drive: np.ndarray        # (10,) N·m drive torque per hub


class ScenarioRun:
    """One scenario, stepped from outside: everything but the brake system.

    The in-process :func:`simulate` and the ROS ``truck_plant`` node drive the same object, so a
    run over CAN differs from an in-process one only in how brake torque arrives. Per driver period
    (``driver_period``, 100 Hz):

    1. :meth:`begin_period` applies the brake trigger, runs the driver, records the state and samples
       the sensors; it returns the :class:`PeriodCommand`, or ``None`` once the run has ended;
    2. ``substeps`` times: :meth:`abs_wheel_speeds` is what the ABS wheel-speed sensors read
       (NaN for a lost signal), :meth:`step` advances the plant one integration step with the brake
       torque the brake system produced;
    3. :meth:`end_period`.

    :meth:`finish` returns the :class:`SimResult`.
    """

    def __init__(self, sc: Scenario, seed: int = 0, plant_cfg: PlantConfig | None = None,
                 vehicle: VehicleParams | None = None, record_frames: bool = True,
                 reference: bool = False) -> None:
        cfg = plant_cfg or load_plant_config()
        #: Step the plain-Python, one-call-per-step reference path (what the fast path is pinned to).
        self.reference = reference
        p = vehicle or load_vehicle(sc.vehicle)
        self.scenario, self.seed, self.cfg, self.vehicle = sc, seed, cfg, p
        self.record_frames = record_frames
        self.path = path = build_path(sc, reference)
        friction = FrictionField(sc.road.mu, relative_std=sc.road.mu_variation,
                                 correlation=sc.road.mu_correlation, seed=seed,
                                 split_right_mean=sc.road.split_mu_right, length=path.length + 200.0,
                                 reference=reference)
        self.plant = TruckPlant(p, cfg, path, friction, sc.speed)
        steer_profile = None
        if sc.steering.mode == 'open_loop':
            st = sc.steering
            steer_profile = SteerProfile(st.kind, st.amplitude, st.start, st.frequency, st.ramp_rate)
        self.treadle = None
        self.brake_at = None
        if sc.braking is not None:
            self.treadle = TreadleProfile(sc.braking.treadle, sc.braking.ramp_time)
            if sc.braking.trigger == 'time':
                self.brake_at = sc.braking.value
            elif sc.braking.trigger == 'peak_lateral_accel':
                self.brake_at = _peak_lateral_accel_time(sc, seed, sc.braking.value)
        dcfg = DriverConfig(**{'steering_ratio': p.steering_ratio, 'handwheel_limit_deg': p.handwheel_limit_deg,
                               **sc.driver})
        self.driver = Driver(dcfg, path, wheelbase=p.tractor_wheelbase,
                             rear_axle_behind_cg=p.tractor_wheelbase - p.a, target_speed=sc.speed,
                             speed_mode=sc.speed_mode, steer_profile=steer_profile, treadle=self.treadle,
                             steer_per_curvature=_steer_per_curvature(p))
        self.sensors = SensorSuite(sc.sensors, cfg.driver_period, seed + 1000,
                                   p.steering_ratio, SensorFaults(dict(sc.wheel_lost_from)))
        self._lost_hubs = [(hub, t) for hub, t in sc.wheel_lost_from.items()]
        #: The same as arrays (hub, plant time from which its ABS signal is lost), for compiled steps.
        self.lost_hub = np.array([hub for hub, _ in self._lost_hubs], dtype=np.int64)
        self.lost_from = np.array([t for _, t in self._lost_hubs], dtype=np.float64)
        self.closed_loop = sc.steering.mode != 'open_loop'
        self.lane_hitch = LaneHitchReference(p, path, p.tractor_wheelbase - p.a)
        self.substeps = int(round(cfg.driver_period / cfg.dt))
        self.n_out = int(math.floor(sc.duration / cfg.driver_period + 1e-9))
        # One block per kind, a row per series: the compiled period writes the blocks, the Python
        # objects the rows (views into them).
        self._rec = np.full((len(SERIES), self.n_out + 1), np.nan)
        self._hub = np.full((len(HUB_SERIES), self.n_out + 1, 10), np.nan)
        self.rec = dict(zip(SERIES, self._rec))
        self.hub = dict(zip(HUB_SERIES, self._hub))
        self.frames: list[SensorFrame] = []
        self.events: dict[str, Any] = {'first_steer_time': None, 'brake_time': None, 'end_reason': 'time',
                                       'contact': False, 'yaw_out_time': None, 'lifted_wheel_time': None}
        self._yaw_out_since: float | None = None
        self.k = -1
        self.k_last = self.n_out
        self.finished = False
        self._brake_dist_start: float | None = None
        self._travelled = 0.0
        self._drive = np.zeros(10)
        self._ws_abs = np.empty(10)
        self._last_steer = 0.0
        #: The latest sensor frame (what the observer would receive this period).
        self.frame: SensorFrame | None = None
        self.command: PeriodCommand | None = None
        #: The compiled period (:mod:`sim_nodes.period_kernel`) where it reproduces the Python
        #: objects; it then owns the driver's, the lane search's and the hitch reference's state
        #: (and writes it to them after every compiled call).
        self._period = None if reference or not PeriodState.supports(self) else PeriodState(self)

    def __getstate__(self) -> dict[str, Any]:
        # The series are views into the record blocks; a copy (the no-return bisection's) must
        # view its own blocks.
        state = self.__dict__.copy()
        del state['rec'], state['hub']
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.rec = dict(zip(SERIES, self._rec))
        self.hub = dict(zip(HUB_SERIES, self._hub))

    # ----------------------------------------------------------------------------------------------
    def begin_period(self, brake_state: Any = None) -> PeriodCommand | None:
        """Start the next driver period. ``brake_state`` (optional) has ``chamber_pressure`` and
        ``torque`` arrays (10,) to record; ``None`` records NaN (e.g. no brake answer yet)."""
        if self.finished:
            return None
        t = self._start_period()
        return self._close_period(t, *self._world(t, brake_state))

    def _start_period(self) -> float:
        """Step to the next period and apply the brake trigger; returns its time, s."""
        self.k += 1
        sc, ev, treadle = self.scenario, self.events, self.treadle
        t = self.k * self.cfg.driver_period
        # Brake trigger, evaluated on the driver's clock.
        if treadle is not None and treadle.applied_at is None:
            if self.brake_at is not None and t >= self.brake_at - 1e-9:
                treadle.apply_at(t)
            elif sc.braking.trigger == 'after_steer' and self.driver.first_steer_time is not None and \
                    t >= self.driver.first_steer_time + sc.braking.value - 1e-9:
                treadle.apply_at(t)
            if treadle.applied_at is not None:
                ev['brake_time'] = t
                self._brake_dist_start = self._travelled
        return t

    def _world(self, t: float, brake_state: Any) -> tuple[float, float, float, float, bool]:
        """This period's driver, road, records and sensors (:attr:`frame`), compiled where it can
        be; returns (steer rad, treadle Pa, heading error rad, lane curvature 1/m, a wheel lifted)."""
        k = self.k
        fast = self._period.run_period(self, t) if self._period is not None else None
        if fast is None:
            if self._period is not None:       # a plant state the compiled period declines
                self._period.store(self)
            steer, treadle_pa, heading_error, lane_k, lifted, self.frame = self._python_world(k, t, brake_state)
            if self._period is not None:
                self._period.load(self)
        else:
            _, steer, treadle_pa, heading_error, lane_k, lifted, yaw_s, ay_s, ax_s, hw_s = fast
            self.frame = self.sensors.frame(t, yaw_s, ay_s, ax_s, hw_s, self._period.wheel_out.copy(),
                                            brake_status(treadle_pa, brake_state))
            self._last_steer = steer
        if brake_state is not None:
            self.hub['chamber_pressure'][k] = brake_state.chamber_pressure
            self.hub['brake_torque'][k] = brake_state.torque
        return steer, treadle_pa, heading_error, lane_k, lifted

    def _close_period(self, t: float, steer: float, treadle_pa: float, heading_error: float, lane_k: float,
                      lifted: bool) -> PeriodCommand | None:
        """Keep the frame, note the events and check the end conditions of the period at ``t``;
        returns its command, ``None`` once the run has ended."""
        k, cfg, ev, rec = self.k, self.cfg, self.events, self.rec
        if self.record_frames:
            self.frames.append(self.frame)
        if ev['lifted_wheel_time'] is None and lifted:
            ev['lifted_wheel_time'] = t
        # End conditions, on the state this period recorded (the compiled period has stepped the
        # plant on by now; compiled_period.period_ends decides the same before it steps).
        if abs(rec['hitch_angle'][k]) >= self.plant.contact_angle:
            ev['end_reason'], ev['contact'] = 'contact', True
            return self._end(k)
        # Lane-relative checks only mean something when the driver follows the lane; an open-loop
        # steering test drives wherever its steer takes it.
        # A yaw-out is the tractor turning *into* the curve beyond the lane; pointing out of it is a
        # plough-out (the rig going straight on), which the lane-excursion check reports instead.
        into_turn = heading_error * math.copysign(1.0, lane_k) if abs(lane_k) > 1e-6 else abs(heading_error)
        if self.closed_loop and into_turn > math.radians(YAW_OUT_DEG):
            self._yaw_out_since = t if self._yaw_out_since is None else self._yaw_out_since
            if t - self._yaw_out_since >= YAW_OUT_TIME and ev['yaw_out_time'] is None:
                ev['yaw_out_time'] = self._yaw_out_since
        else:
            self._yaw_out_since = None
        if ev['brake_time'] is not None and rec['speed'][k] < cfg.min_speed:
            ev['end_reason'] = 'stopped'
            return self._end(k)
        if self.closed_loop and abs(rec['lane_offset'][k]) > LEFT_ROAD_M:
            ev['end_reason'] = 'left_road'
            return self._end(k)
        if k == self.n_out:
            return self._end(k)
        self.command = PeriodCommand(t, steer, treadle_pa, self._drive)
        return self.command

    def _python_world(self, k: int, t: float, brake_state: Any) -> tuple:
        """Period ``k`` at ``t`` (s) on the Python objects, after the brake trigger: driver,
        friction, records, hitch reference and sensors (what :func:`~sim_nodes.period_kernel.
        period_world` does compiled). Returns (steer, treadle, heading error, lane curvature,
        a wheel lifted, sensor frame)."""
        cfg, plant, driver, p = self.cfg, self.plant, self.driver, self.vehicle
        steer, drive_per_hub, treadle_pa = driver.update(t, cfg.driver_period, plant.X, plant.Y, plant.yaw,
                                                          plant.speed, float(plant.y[5]), plant.yaw_rate)
        self._drive[2:6] = drive_per_hub
        plant.update_friction(driver.path_s + p.a)
        s_tr, e_tr = self.path.project(*plant.trailer_axle_position())
        _, _, lane_heading, lane_k = self.path.point(driver.path_s)
        heading_error = _wrap(plant.yaw - lane_heading)
        rec, hub = self.rec, self.hub
        rec['X'][k], rec['Y'][k], rec['yaw'][k] = plant.X, plant.Y, plant.yaw
        rec['hitch_angle'][k], rec['hitch_rate'][k] = plant.hitch_angle, plant.hitch_rate
        rec['speed'][k], rec['lateral_velocity'][k] = plant.speed, float(plant.y[5])
        rec['yaw_rate'][k] = plant.yaw_rate
        rec['lateral_accel'][k], rec['longitudinal_accel'][k] = plant.lateral_accel, plant.longitudinal_accel
        rec['trailer_lateral_accel'][k] = float(plant.aux[3])
        rec['handwheel'][k], rec['steer'][k], rec['treadle'][k] = driver.handwheel, steer, treadle_pa
        rec['lane_offset'][k], rec['trailer_lane_offset'][k] = driver.lane_offset, e_tr
        rec['path_s'][k], rec['heading_error'][k] = driver.path_s, heading_error
        rec['kingpin_load'][k] = plant.kingpin_load
        if self.closed_loop:
            rec['kinematic_hitch_angle'][k] = self.lane_hitch.advance(driver.path_s)
        else:
            rec['kinematic_hitch_angle'][k] = self.lane_hitch.advance(
                self._travelled, math.tan(self._last_steer) / p.tractor_wheelbase)
        self._last_steer = steer
        hub['omega'][k] = plant.omega
        hub['slip'][k] = plant.aux[26:36]
        hub['slip_angle'][k] = plant.aux[36:46]
        hub['mu'][k] = plant.mu
        hub['tire_load'][k] = plant.load
        hub['tire_fx'][k] = plant.aux[6:16]
        hub['tire_fy'][k] = plant.aux[16:26]
        frame = self.sensors.sample(t, plant.yaw_rate, plant.lateral_accel, plant.longitudinal_accel,
                                    driver.handwheel, plant.omega * p.tires.rolling_radius,
                                    brake_status(treadle_pa, brake_state))
        return steer, treadle_pa, heading_error, lane_k, bool(plant.lifted_wheels().any()), frame

    def apply(self, command: PeriodCommand) -> PeriodCommand:
        """Replace this period's command (an intervention's answer); the recorded ``steer`` and
        ``treadle`` are then what reached the plant and the brakes."""
        self.command = command
        self.rec['steer'][self.k], self.rec['treadle'][self.k] = command.steer, command.treadle
        return command

    def unstable_so_far(self) -> bool:
        """True once this run can no longer end ``stable``: :func:`summarise`'s criteria (contact,
        yaw-out, articulation beyond the lane's by more than NEAR_JACKKNIFE_DEG) on what has been
        recorded. Asked at every period boundary, it marks the moment the outcome was sealed."""
        ev = self.events
        if ev['contact'] or ev['yaw_out_time'] is not None:
            return True
        k = self.k
        if k < 0:
            return False
        excess = self.rec['hitch_angle'][k] - self.rec['kinematic_hitch_angle'][k]
        return abs(math.degrees(excess)) > NEAR_JACKKNIFE_DEG

    def _end(self, k: int) -> None:
        self.k_last = k
        self.finished = True
        self.command = None
        return None

    def abs_wheel_speeds(self) -> np.ndarray:
        """(10,) hub spin rates the ABS sensors report now, rad/s; NaN where the signal is lost."""
        plant = self.plant
        np.copyto(self._ws_abs, plant.omega)
        for h_i, t_lost in self._lost_hubs:
            if plant.t >= t_lost:
                self._ws_abs[h_i] = np.nan
        return self._ws_abs

    def step(self, brake_torque: np.ndarray) -> None:
        """One integration step with this brake torque per hub (N·m, ≥ 0)."""
        c = self.command
        self.plant.step(c.steer, brake_torque, c.drive)

    def end_period(self) -> None:
        self._travelled += self.plant.speed * self.cfg.driver_period

    # ----------------------------------------------------------------------------------------------
    def finish(self, faults: Sequence[Any] = ()) -> SimResult:
        """The result so far (the run need not have ended: a node that is stopped early reports what
        it ran)."""
        k_last = self.k_last if self.finished else max(self.k, 0)
        n = k_last + 1
        if self._period is not None:
            self._period.store(self)
        ev, cfg = dict(self.events), self.cfg
        series = {k: v[:n] for k, v in self.rec.items()}
        series.update({k: v[:n] for k, v in self.hub.items()})
        if not self.finished:
            ev['end_reason'] = 'interrupted'
        ev['first_steer_time'] = self.driver.first_steer_time
        ev['end_time'] = k_last * cfg.driver_period
        ev['contact_angle_deg'] = math.degrees(self.plant.contact_angle)
        ev['stopping_distance_m'] = (self._travelled - self._brake_dist_start) if (
            ev['end_reason'] == 'stopped' and self._brake_dist_start is not None) else None
        ev['faults'] = [f.__dict__ if hasattr(f, '__dict__') else str(f) for f in faults]
        res = SimResult(scenario=self.scenario, seed=self.seed, t=np.arange(n) * cfg.driver_period, series=series,
                        frames=self.frames[:n], events=ev, vehicle=self.vehicle)
        res.summary = summarise(res)
        return res


def simulate(sc: Scenario, seed: int = 0, plant_cfg: PlantConfig | None = None,
             vehicle: VehicleParams | None = None, record_frames: bool = True,
             intervention: Intervention | None = None, reference: bool = False) -> SimResult:
    """Run one scenario in-process, the brake system stepped directly; deterministic for a given
    scenario and seed. ``intervention`` (:mod:`sim_nodes.interventions`) may change each driver
    period's command. ``reference``: take the step-by-step reference path, which the default
    (batched, compiled) path reproduces exactly."""
    run = ScenarioRun(sc, seed, plant_cfg, vehicle, record_frames, reference)
    brakes = new_brake_system(run)
    run_periods(run, brakes, intervention)
    return run.finish(brakes.faults)


def new_brake_system(run: ScenarioRun) -> BrakeSystem:
    """The scenario's brake system and ABS controllers, stepped at the run's integration step
    (the ECUs compiled, except on the reference path)."""
    sc = run.scenario
    return BrakeSystem(load_brake_config(sc.brakes), run.vehicle, sc.tractor_abs, sc.trailer_abs, run.cfg.dt,
                       compiled_abs=not run.reference)


def run_periods(run: ScenarioRun, brakes: BrakeSystem, intervention: Intervention | None = None,
                until: Callable[[ScenarioRun], bool] | None = None) -> bool:
    """Step ``run`` and ``brakes`` period by period. ``until(run)``, asked at every period boundary,
    stops early; the run can be resumed by calling again (or copied first). True once the run has
    ended, False when ``until`` stopped it."""
    if not run.reference and compiles(run, brakes, intervention):
        return run_compiled_periods(run, brakes, until)
    plant = run.plant
    while until is None or not until(run):
        cmd = run.begin_period(brakes)
        if cmd is None:
            return True
        if intervention is not None:
            cmd = run.apply(intervention(run, brakes, cmd))
        if run.reference or not batches(plant, brakes):
            for _ in range(run.substeps):
                torque = brakes.step(cmd.treadle, run.abs_wheel_speeds(), plant.omega)
                run.step(torque)
        else:
            run_substeps(plant, brakes, run.substeps, cmd.steer, cmd.treadle, cmd.drive, run.lost_hub, run.lost_from)
        run.end_period()
    return False


def summarise(res: SimResult) -> dict[str, Any]:
    """The numbers ``jackknife sim --json`` prints."""
    s, ev, sc = res.series, res.events, res.scenario
    gamma = np.degrees(s['hitch_angle'])
    max_abs_hitch = float(np.nanmax(np.abs(gamma)))
    max_yaw = float(np.nanmax(np.abs(np.degrees(s['yaw_rate']))))
    # Articulation beyond what the lane (or, open loop, the steer) itself asks for: on the 152.4 m
    # curve the slip-free hitch angle is about -4°, so this is close to |γ|; in a 14 m yard turn it
    # is -45°, which is no sign of instability.
    excess = gamma - np.degrees(s['kinematic_hitch_angle'])
    max_excess = float(np.nanmax(np.abs(excess)))
    if max_excess > JACKKNIFE_DEG or ev['contact'] or ev['yaw_out_time'] is not None:
        outcome = 'jackknife'
    elif max_excess > NEAR_JACKKNIFE_DEG:
        outcome = 'near_jackknife'
    else:
        outcome = 'stable'
    # Which unit lost control: the tractor rotating into the trailer makes γ more negative in a
    # left turn (tractor jackknife); the trailer swinging out makes it positive (trailer swing).
    turn_sign = 1.0 if any(seg[1] > 0 for seg in sc.road.segments) else -1.0
    g_turn = gamma * turn_sign
    limit = sc.road.lane_width / 2 - RIG_HALF_WIDTH
    closed_loop = sc.steering.mode != 'open_loop'
    max_off = float(np.nanmax(np.abs(s['lane_offset']))) if closed_loop else 0.0
    max_off_tr = float(np.nanmax(np.abs(s['trailer_lane_offset']))) if closed_loop else 0.0
    instability = 'none'
    if outcome != 'stable':
        instability = 'tractor_jackknife' if -np.nanmin(g_turn) >= np.nanmax(g_turn) else 'trailer_swing'
    elif np.nanmax(s['lane_offset'] * -turn_sign) > sc.road.lane_width / 2:
        # Plough-out: the tractor fails to follow the curve and its centre leaves the lane on the
        # outside. Wheels merely crossing the edge line (a lane-keeping error) are `lane_excursion`.
        instability = 'plough_out'
    return {
        'scenario': sc.name, 'seed': res.seed, 'vehicle': res.vehicle.name, 'brakes': sc.brakes,
        'tractor_abs': sc.tractor_abs, 'trailer_abs': sc.trailer_abs, 'mu': sc.road.mu,
        'entry_speed_kph': sc.speed * 3.6,
        'max_yaw_rate_deg_s': max_yaw,
        'max_abs_hitch_deg': max_abs_hitch,
        'max_excess_hitch_deg': max_excess,
        'outcome': outcome,
        'instability': instability,
        'lane_excursion': bool(max_off > limit or max_off_tr > limit),
        'max_lane_offset_m': max(max_off, max_off_tr) if closed_loop else None,
        'stopping_distance_m': ev['stopping_distance_m'],
        'duration_s': float(res.t[-1]),
        'end_reason': ev['end_reason'],
        'brake_time_s': ev['brake_time'],
        'first_steer_time_s': ev['first_steer_time'],
        'final_speed_kph': float(s['speed'][-1] * 3.6),
        'lifted_wheel_time_s': ev['lifted_wheel_time'],
    }
