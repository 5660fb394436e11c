"""The simulated driver: lane following with preview, hand-wheel limits, treadle and throttle.

Steering is a pure-pursuit preview controller on the tractor's rear axle (the point that moves along
its own heading): the driver looks ``preview_time`` ahead along the lane, steers the curvature that
reaches that point, and turns it into a hand-wheel angle through the steering ratio. A first-order
neuromuscular lag, a hand-wheel rate limit and an angle limit (±240° by default, the source's
emergency limit) sit between intention and the wheel. Open-loop steering profiles (the linear-range
tests) bypass the preview but keep the limits.

Loop stability: with the rig's curvature following the steer with a lag τ, the loop is stable only
while ``steer_gain × preview_time`` exceeds τ (Routh on τs³ + g s² + 2g(u/L)s + 2g(u/L)²); on a
half-GVW rig at 68 km/h, μ 0.55, τ is about 1.2–1.5 s. A quick driver (short preview) must be firm
(high gain) to hold the rig; a quick, soft one makes the swing grow (docs/studies.md).

Speed: ``hold`` tracks the entry speed with drive torque on the drive hubs (PI), ``coast`` never
touches the throttle. Once the brakes are applied the driver never accelerates again.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jackknife_ros.common.config import Config, setting
from sim_nodes.world.road import LanePath


@dataclass(frozen=True)
class DriverConfig(Config):
    """The driver model's tuning; a scenario's ``driver:`` mapping may override the first five (the
    vehicle file sets ``steering_ratio`` and ``handwheel_limit_deg``)."""

    preview_time: float = setting(1.5, 's', 'preview time along the lane', gt=0, le=10)
    min_preview: float = setting(8.0, 'm', 'shortest preview distance', gt=0, le=200)
    lag: float = setting(0.1, 's', 'neuromuscular first-order lag', ge=0, le=2)
    steer_gain: float = setting(1.0, '', 'preview steering gain (1: the lateral gap closes over one preview '
                                'distance)', gt=0, le=5)
    handwheel_rate_limit_deg_s: float = setting(720.0, 'deg/s', 'hand-wheel rate limit', gt=0, le=3600)
    handwheel_limit_deg: float = setting(240.0, 'deg', 'hand-wheel angle limit', gt=0, le=1080)
    steering_ratio: float = setting(25.0, '', 'hand wheel : road wheel', gt=1, le=60)
    speed_kp: float = setting(4000.0, 'N·m/(m/s)', 'speed-hold drive torque per drive hub per m/s', ge=0)
    speed_ki: float = setting(800.0, 'N·m/m', 'speed-hold integral gain per drive hub', ge=0)
    max_drive_torque: float = setting(6000.0, 'N·m', 'drive torque limit per drive hub', ge=0)
    #: The driver knows the steer a curve needs (including the rig's understeer) and never
    #: steers for more than ``lateral_accel_margin`` (m/s²) of lateral acceleration, or
    #: ``curvature_margin_rel`` of the lane curvature, away from it: a driver who has run wide on
    #: ice steers back gently instead of winding on full lock, so the preview controller recovers
    #: without throwing the rig into an oscillation when grip returns. Expressed as an
    #: acceleration it vanishes at walking speed, where the hand wheel must go to the lock.
    lateral_accel_margin: float = setting(3.0, 'm/s²', 'largest lateral-acceleration correction beyond the '
                                          "curve's steer", ge=0)
    curvature_margin_rel: float = setting(2.0, '', "largest correction relative to the lane's curvature",
                                          ge=0)


@dataclass
class SteerProfile:
    """Open-loop road-wheel steer δ(t), rad. Kinds: ``sine`` (amplitude ramped at ``ramp_rate``),
    ``step``, ``ramp`` (to ``amplitude`` at ``ramp_rate``); all start at ``start``."""

    kind: str
    amplitude: float
    start: float = 1.0
    frequency: float = 0.5
    ramp_rate: float = 0.0

    def __call__(self, t: float) -> float:
        tau = t - self.start
        if tau <= 0:
            return 0.0
        if self.kind == 'step':
            return self.amplitude
        if self.kind == 'ramp':
            return math.copysign(min(abs(self.amplitude), self.ramp_rate * tau), self.amplitude)
        if self.kind == 'sine':
            amp = self.amplitude if self.ramp_rate <= 0 else min(self.amplitude, self.ramp_rate * tau)
            return amp * math.sin(2 * math.pi * self.frequency * tau)
        raise ValueError(f'unknown steer profile {self.kind!r}')


@dataclass
class TreadleProfile:
    """Driver's brake reference: ramp from 0 to ``pressure`` (Pa) in ``ramp_time`` s from the
    trigger time, then held. The trigger is set by the scenario logic (:meth:`apply_at`)."""

    pressure: float
    ramp_time: float
    applied_at: float | None = None
    #: The driver lifts off the pedal from this time on (s; an intervention, never the scenario).
    released_at: float | None = None

    def apply_at(self, t: float) -> None:
        if self.applied_at is None:
            self.applied_at = t

    def release_at(self, t: float) -> None:
        if self.released_at is None:
            self.released_at = t

    def __call__(self, t: float) -> float:
        if self.applied_at is None or t < self.applied_at:
            return 0.0
        if self.released_at is not None and t >= self.released_at - 1e-9:
            return 0.0
        if self.ramp_time <= 0:
            return self.pressure
        return self.pressure * min(1.0, (t - self.applied_at) / self.ramp_time)


def predicted_rear_point(X: float, Y: float, psi: float, v: float, r: float, uu: float, rear: float,
                         kv: float, look: float) -> tuple[float, float, float]:
    """Where the rear axle will be one preview distance ``look`` (m) ahead, and its heading there:
    from the rear axle (``rear`` m behind the CG at ``X, Y``, heading ``psi``), along its course
    (the velocity direction: lateral velocity ``v`` and yaw rate ``r`` at forward speed ``uu``),
    on the arc of curvature ``kv`` = r/uu it is turning now. Returns (x, y, heading), m and rad.
    Plain Python: the driver's reference; the compiled driver period compiles this same function."""
    xr = X - rear * math.cos(psi)
    yr = Y - rear * math.sin(psi)
    course = psi + math.atan2(v - rear * r, uu)
    if abs(kv * look) < 1e-6:
        return xr + look * math.cos(course), yr + look * math.sin(course), course
    fh = course + kv * look
    return xr + (math.sin(fh) - math.sin(course)) / kv, yr - (math.cos(fh) - math.cos(course)) / kv, fh


class Driver:
    """Steering, throttle and brake commands, updated every driver period."""

    def __init__(self, cfg: DriverConfig, path: LanePath, wheelbase: float, rear_axle_behind_cg: float,
                 target_speed: float, speed_mode: str = 'hold', steer_profile: SteerProfile | None = None,
                 treadle: TreadleProfile | None = None,
                 steer_per_curvature: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """``steer_per_curvature``: (speeds m/s, road-wheel steer per unit path curvature, rad·m)
        of the driver's rig in a steady turn; default the kinematic value (wheelbase)."""
        if speed_mode not in ('hold', 'coast'):
            raise ValueError(f"speed_mode must be 'hold' or 'coast', got {speed_mode!r}")
        self.cfg = cfg
        self.path = path
        self.wheelbase = wheelbase
        self.rear_offset = rear_axle_behind_cg
        self.target_speed = target_speed
        self.speed_mode = speed_mode
        self.steer_profile = steer_profile
        self.treadle = treadle
        self.handwheel = 0.0            # rad, actual hand-wheel angle
        self._intent = 0.0              # rad, lagged hand-wheel intention
        self._speed_int = 0.0
        self.lane_offset = 0.0          # m, tractor CG from the lane centre (left +)
        self.path_s = 0.0
        self.first_steer_time: float | None = None
        if steer_per_curvature is None:
            steer_per_curvature = (np.array([0.0, 100.0]), np.array([wheelbase, wheelbase]))
        self._spc = steer_per_curvature

    def update(self, t: float, dt: float, X: float, Y: float, psi: float, u: float,
               v: float = 0.0, r: float = 0.0) -> tuple[float, float, float]:
        """Return (road-wheel steer rad, drive torque per drive hub N·m, treadle demand Pa).

        ``u, v`` are the tractor's longitudinal and lateral velocity at its CG (m/s) and ``r`` its
        yaw rate (rad/s): the driver steers by where the rear axle is going, not where it points.
        """
        c = self.cfg
        self.path_s, self.lane_offset = self.path.project(X, Y)
        if self.steer_profile is not None:
            target_hw = c.steering_ratio * self.steer_profile(t)
        else:
            # Preview with a predicted path (MacAdam-style single-point preview): from the rear
            # axle, moving along its course (velocity direction, not heading: in a hard turn the rear
            # tires slip outward by a degree or two, which over the preview is a curvature error of
            # the order of the lane's own) on the arc it is turning now (yaw rate / speed), predict
            # where it will be one preview distance ahead, and ask for the extra curvature that
            # closes the lateral gap to the lane there. Because the prediction already contains the
            # current rotation, the loop is damped: a rig that is already turning enough is not
            # steered further.
            uu = max(u, 0.5)
            kv = r / uu
            look = max(c.min_preview, uu * c.preview_time)
            fx, fy, fh = predicted_rear_point(X, Y, psi, v, r, uu, self.rear_offset, kv, look)
            s_rear = self.path_s - self.rear_offset  # along the lane, close enough for preview
            px, py, _, _ = self.path.point(s_rear + look)
            gap = -(px - fx) * math.sin(fh) + (py - fy) * math.cos(fh)
            curvature = kv + c.steer_gain * 2.0 * gap / (look * look)
            lane_k = self.path.point(self.path_s + 0.5 * look)[3]
            margin = max(c.lateral_accel_margin / (uu * uu), c.curvature_margin_rel * abs(lane_k))
            # Steady-state steer per unit curvature of this rig at this speed (understeer included).
            gain = float(np.interp(u, *self._spc))
            feedforward = gain * lane_k
            delta = gain * curvature
            delta = min(max(delta, feedforward - gain * margin), feedforward + gain * margin)
            target_hw = c.steering_ratio * math.atan(delta)
        # Neuromuscular lag, then rate and angle limits of the hand wheel.
        self._intent += (target_hw - self._intent) * min(1.0, dt / c.lag)
        rate = math.radians(c.handwheel_rate_limit_deg_s) * dt
        step = min(max(self._intent - self.handwheel, -rate), rate)
        lim = math.radians(c.handwheel_limit_deg)
        self.handwheel = min(max(self.handwheel + step, -lim), lim)
        if self.first_steer_time is None and abs(self.handwheel) > math.radians(5.0):
            self.first_steer_time = t
        treadle = self.treadle(t) if self.treadle is not None else 0.0
        drive = 0.0
        braking = self.treadle is not None and self.treadle.applied_at is not None
        if self.speed_mode == 'hold' and not braking:
            err = self.target_speed - u
            # min/max clip as np.clip does (a NaN passes through both) at a tenth of its cost.
            self._speed_int = min(max(self._speed_int + err * dt, -5.0), 5.0)
            drive = min(max(c.speed_kp * err + c.speed_ki * self._speed_int, 0.0), c.max_drive_torque)
        return self.handwheel / c.steering_ratio, drive, treadle
