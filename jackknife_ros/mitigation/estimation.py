"""What the stability controller reads from the sensors: vehicle speed, each axle group's wheel slip,
and the articulation the driver's steer asks for. No ROS.

Wheel slip per axle group
    A tractor ESC sees the wheels' speeds and its own accelerometer, not the vehicle's speed. The
    reference speed ``V`` follows the second-fastest wheel (one wheel spinning up past the ground
    speed is ignored) when it is not slower than the integrated
    longitudinal acceleration predicts, and the integration otherwise (every wheel may lock: ABS
    off); a wheel within ``sync`` of the prediction is taken to roll freely and re-anchors ``V``,
    so an accelerometer bias does not accumulate. Without braking ``V`` is the median wheel. The
    slip of a group is that of its worst wheel (``κ = (v − V)/V``, negative braking): the group's
    pressure is one command, and its first wheel to lock is the one that loses lateral force
    first.
Articulation and yaw rate the steer asks for
    The linear 5-axle model's steady-state gains (:func:`~jackknife_ros.vehicle.linear_model.steady_state_gains`)
    per unit road-wheel steer on a speed grid: ``γ_ss = G_γ(u)·δ``, ``r_ss = G_r(u)·δ``. Under heavy
    braking and near the friction limit the model is only the driver's intent, which is what the
    hitch state is compared against.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jackknife_ros.can.intervention import AXLE_GROUP_HUBS, AxleGroup
from jackknife_ros.observer.sensor_frame import ABS_FAILED
from jackknife_ros.vehicle.linear_model import steady_state_gains
from jackknife_ros.vehicle.params import VehicleParams

GROUP_ORDER = (AxleGroup.STEER, AxleGroup.DRIVE, AxleGroup.TRAILER)
#: Plausible longitudinal acceleration of the rig, m/s² (an accelerometer beyond is not integrated).
_AX_RANGE = (-12.0, 4.0)


@dataclass(frozen=True, slots=True)
class GroupSlips:
    """Worst-wheel slip per axle group (negative braking; ``nan`` without a usable wheel) and the
    reference speed, m/s."""

    steer: float
    drive: float
    trailer: float
    speed: float

    def of(self, group: AxleGroup) -> float:
        return (self.steer, self.drive, self.trailer)[group]


class SlipEstimator:
    """Reference speed and axle-group slips from the ten hub speeds (m/s) and the accelerometer.

    :param sync: relative distance of a wheel below the predicted speed within which it is taken
        to roll freely (re-anchors the reference), fraction.
    :param max_climb, max_fall: m/s² by which the wheels may move the reference away from the
        integrated accelerometer, up and down.
    """

    def __init__(self, sync: float = 0.05, max_climb: float = 0.5, max_fall: float = 1.0) -> None:
        self.sync = float(sync)
        self.max_climb = float(max_climb)
        self.max_fall = float(max_fall)
        self._hubs = [np.array(AXLE_GROUP_HUBS[g]) for g in GROUP_ORDER]
        self.reset()

    def reset(self) -> None:
        self.speed = math.nan
        self._t = math.nan

    def update(self, t: float, wheel_speed: np.ndarray, longitudinal_accel: float, braking: bool) -> GroupSlips:
        """One sample at ``t`` (s): ``wheel_speed`` (10,) hub surface speeds, m/s (nan unknown);
        ``longitudinal_accel`` m/s² (forward positive; nan unknown); ``braking``: the driver brakes."""
        w = np.asarray(wheel_speed, dtype=float)
        finite = w[np.isfinite(w)]
        dt = t - self._t if math.isfinite(self._t) else 0.0
        self._t = t
        if finite.size == 0:
            self.speed = math.nan
            return GroupSlips(math.nan, math.nan, math.nan, math.nan)
        # The second-fastest wheel: one wheel spinning up past the ground speed (it does, after
        # a release or an ABS dump) must not lift the reference.
        fastest = float(np.partition(finite, -2)[-2]) if finite.size > 1 else float(finite[0])
        v = self.speed
        if not braking or not math.isfinite(v):
            v = float(np.median(finite))
        else:
            ax = longitudinal_accel if math.isfinite(longitudinal_accel) else 0.0
            h = max(dt, 0.0)
            pred = v + min(max(ax, _AX_RANGE[0]), _AX_RANGE[1]) * h
            # A rolling wheel corrects the integration, at a bounded rate either way: a wheel
            # spinning up after a release overshoots the ground speed, a locking one passes
            # through the sync band on its way down.
            if fastest >= pred * (1.0 - self.sync):
                v = pred + min(max(fastest - pred, -self.max_fall * h), self.max_climb * h)
            else:
                v = pred
        v = max(v, 0.0)
        self.speed = v
        if v < 0.5:
            return GroupSlips(math.nan, math.nan, math.nan, v)
        slips = []
        for hubs in self._hubs:
            g = w[hubs]
            g = g[np.isfinite(g)]
            slips.append(float((g.min() - v) / v) if g.size else math.nan)
        return GroupSlips(slips[0], slips[1], slips[2], v)


def group_pressures(chamber_pressure: np.ndarray) -> tuple[float, float, float]:
    """Application pressure per axle group (steer, drive, trailer) from the ten chamber pressures
    (Pa, hub order; nan unknown): the highest of the group's known chambers, nan without any."""
    p = np.asarray(chamber_pressure, dtype=float)
    out = []
    for g in GROUP_ORDER:
        x = p[list(AXLE_GROUP_HUBS[g])]
        x = x[np.isfinite(x)]
        out.append(float(x.max()) if x.size else math.nan)
    return out[0], out[1], out[2]


def abs_working(tractor_abs: float, trailer_abs: float) -> tuple[bool, bool, bool]:
    """Per axle group (steer, drive, trailer) whether its ABS ECU reports itself fully operational,
    from the ECUs' states as the observer's sensor frame carries them (:data:`ABS_FAILED`, ready,
    active; ``nan`` unknown, which counts as not operational)."""
    tractor = math.isfinite(tractor_abs) and tractor_abs != ABS_FAILED
    trailer = math.isfinite(trailer_abs) and trailer_abs != ABS_FAILED
    return tractor, tractor, trailer


class SteerReference:
    """Steady-state articulation and tractor yaw rate per unit road-wheel steer for one vehicle,
    interpolated over speed (the linear model's gains)."""

    SPEEDS = (2.0, 5.0, 8.0, 11.0, 14.0, 17.0, 20.0, 23.0, 26.0, 30.0, 35.0)

    def __init__(self, vehicle: VehicleParams) -> None:
        gains = [steady_state_gains(vehicle, u) for u in self.SPEEDS]
        self._u = np.array(self.SPEEDS)
        self._g_hitch = np.array([g.hitch_angle_gain for g in gains])
        self._g_yaw = np.array([g.yaw_rate_gain for g in gains])

    def hitch_angle(self, steer: float, speed: float) -> float:
        """γ_ss, rad, for road-wheel steer ``steer`` (rad) at ``speed`` (m/s)."""
        return float(np.interp(speed, self._u, self._g_hitch)) * steer

    def yaw_rate(self, steer: float, speed: float) -> float:
        """r_ss, rad/s."""
        return float(np.interp(speed, self._u, self._g_yaw)) * steer
