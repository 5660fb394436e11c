"""What one observer step returns: the estimate, its status bits and the warning."""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

from jackknife_ros.observer.warning import (
    WarningLevel,
)

_isfinite = math.isfinite
_nan = math.nan

#: One value per axle group (steer, two drive, two trailer): "no force known" and "no slip".
AXLES_NAN = (_nan,) * 5
AXLES_ZERO = (0.0,) * 5
#: Start of ObserverOutput.disarm_reason when the rig is merely slow (the one benign reason).
LOW_SPEED_REASON = 'speed below the arming speed'


class ObserverStatus(enum.IntFlag):
    """Per-step status bits of :class:`ObserverOutput` (several may be set at once)."""

    NONE = 0
    NOT_INITIALISED = enum.auto()         # no valid forward speed seen yet: no estimate
    TIME_INVALID = enum.auto()            # frame time non-finite or not advancing: frame ignored
    TIME_GAP = enum.auto()                # gap longer than max_gap: filter re-initialised
    YAW_RATE_MISSING = enum.auto()        # nan / inf / absent
    YAW_RATE_STALE = enum.auto()          # older than max_age, or stamped in the future
    YAW_RATE_OUT_OF_RANGE = enum.auto()
    YAW_RATE_REJECTED = enum.auto()       # failed the NIS gate (outlier)
    LATERAL_ACCEL_MISSING = enum.auto()
    LATERAL_ACCEL_STALE = enum.auto()
    LATERAL_ACCEL_OUT_OF_RANGE = enum.auto()
    LATERAL_ACCEL_REJECTED = enum.auto()
    LONGITUDINAL_ACCEL_INVALID = enum.auto()  # loads / speed use the last good value
    STEER_HELD = enum.auto()              # steer invalid or stale: last good value held
    STEER_LOST = enum.auto()              # no valid steer for longer than steer_hold_time
    SPEED_DEAD_RECKONING = enum.auto()    # the wheels do not anchor the speed: integrated from ax (or held)
    SPEED_LOST = enum.auto()              # speed σ above speed.std_limit (or no speed at all)
    WHEEL_SPEED_PARTIAL = enum.auto()     # some expected hub speeds invalid
    TRAILER_SLIP_UNKNOWN = enum.auto()    # no trailer wheel speeds: trailer axles assumed free rolling
    PREDICT_ONLY = enum.auto()            # no measurement used this step
    LOW_SPEED_KINEMATIC = enum.auto()     # kinematic hitch model (below the dynamic model's speed)
    STANDSTILL = enum.auto()
    GYRO_BIAS_LEARNING = enum.auto()      # at standstill, gyro bias being learned
    REINITIALISED = enum.auto()           # see ObserverOutput.diagnostic
    DIVERGENCE = enum.auto()              # divergence detected this step (then re-initialised)
    COVARIANCE_REPAIRED = enum.auto()     # P was not positive definite and was repaired
    COVARIANCE_CAPPED = enum.auto()       # a standard deviation reached its configured maximum
    WARNING_DISARMED = enum.auto()        # the warning cannot fire: ObserverOutput.disarm_reason says why
    INTERNAL_ERROR = enum.auto()          # an unexpected exception was caught (see diagnostic)
    # Appended after INTERNAL_ERROR so that the values of the older bits do not change.
    LOW_OBSERVABILITY = enum.auto()       # every measured axle locked/sliding: γ nearly unobservable,
    #                                       hitch rate damped, estimate invalid (warning frozen)
    # Sensor faults (observer/faults.py): the channel is flagged and not used; details per channel
    # in ObserverOutput.sensor_faults.
    YAW_RATE_FAULT = enum.auto()
    LATERAL_ACCEL_FAULT = enum.auto()
    HANDWHEEL_FAULT = enum.auto()
    WHEEL_SPEED_FAULT = enum.auto()
    STEER_FROM_YAW_RATE = enum.auto()     # hand wheel unusable: steer from the yaw rate's steady-state gain
    SLIP_UNKNOWN = enum.auto()            # braking with no usable tractor wheel speed: tire slips unknown
    ESTIMATE_UNSUPPORTED = enum.auto()    # the model lacks evidence (see disarm_reason): articulation
    #                                       held, estimate invalid (warning frozen)


#: (bit, name) of every status bit, in declaration order (iterating the enum costs ~10 µs a call).
_STATUS_BITS = tuple((int(m.value), m.name) for m in ObserverStatus if m.value)


def status_names(status: int) -> tuple[str, ...]:
    """Names of the bits set in ``status``."""
    return tuple(name for bit, name in _STATUS_BITS if status & bit)


@dataclass(slots=True)
class ObserverOutput:
    """One observer step. Angles rad, rates rad/s, forces N (ISO), ``nan`` where not available."""

    t: float
    hitch_angle: float
    hitch_rate: float
    hitch_angle_std: float
    hitch_rate_std: float
    lateral_velocity: float
    yaw_rate_est: float
    hitch_accel: float
    speed: float
    steer: float
    tire_forces: tuple[float, float, float, float, float]
    nis: float                      # Σ normalised innovations² of the measurements tried (nan if none)
    nis_dof: int                    # how many measurements that sum covers
    status: int                     # ObserverStatus bits
    mode: str                       # 'dynamic' | 'predict_only' | 'kinematic' | 'uninitialised'
    warning: WarningLevel
    time_to_limit: float            # predicted time to leave the safe box, s (inf: not diverging)
    diagnostic: str = ''
    disarm_reason: str = ''         # why the warning cannot fire ('' when it can)
    cause: str = ''                 # predicted instability: tractor_jackknife | trailer_swing | plough_out | ''
    friction: float = _nan          # tire-road friction μ the model uses now (estimated online)
    friction_std: float = _nan
    trailer_mass: float = _nan      # trailer mass estimate, kg (from deceleration per brake force)
    trailer_mass_std: float = _nan
    sensor_faults: tuple = ()       # FaultRecord of every input channel flagged faulty

    @property
    def status_names(self) -> tuple[str, ...]:
        return status_names(self.status)

    @property
    def can_warn(self) -> bool:
        """Whether the warning is able to fire now, or would at speed (``False``: disarmed because
        the estimate is missing, invalid or unsupported — ``disarm_reason`` says which)."""
        return not self.disarm_reason or self.disarm_reason.startswith(LOW_SPEED_REASON)

    def as_dict(self) -> dict[str, Any]:
        """Plain, JSON-able mapping (non-finite floats become ``None``)."""
        def fl(x: float) -> float | None:
            return float(x) if _isfinite(x) else None
        return {'t': fl(self.t), 'hitch_angle': fl(self.hitch_angle), 'hitch_rate': fl(self.hitch_rate),
                'hitch_angle_std': fl(self.hitch_angle_std), 'hitch_rate_std': fl(self.hitch_rate_std),
                'lateral_velocity': fl(self.lateral_velocity), 'yaw_rate_est': fl(self.yaw_rate_est),
                'hitch_accel': fl(self.hitch_accel), 'speed': fl(self.speed), 'steer': fl(self.steer),
                'tire_forces': [fl(f) for f in self.tire_forces], 'nis': fl(self.nis),
                'nis_dof': self.nis_dof, 'status': int(self.status), 'status_names': list(self.status_names),
                'mode': self.mode, 'warning': self.warning.name, 'time_to_limit': fl(self.time_to_limit),
                'diagnostic': self.diagnostic, 'disarm_reason': self.disarm_reason, 'cause': self.cause,
                'friction': fl(self.friction), 'friction_std': fl(self.friction_std),
                'trailer_mass': fl(self.trailer_mass), 'trailer_mass_std': fl(self.trailer_mass_std),
                'sensor_faults': [f.text for f in self.sensor_faults]}
