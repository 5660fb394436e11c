"""Observer inputs from separately arriving sensor samples, and their health (no ROS import).

The observer node receives the IMU, the hand-wheel angle and the wheel speeds as three independent
message streams (``/vehicle/imu``, ``/vehicle/steering``, ``/vehicle/wheel_speeds``), and, when the
vehicle has them on its bus, the brake demand and the ABS states (``/vehicle/brake_status``,
optional: without it the observer runs as before, without the brake-risk prediction); the J1939
bridge as several CAN frames. Both keep the newest sample of each group with the time it was
*measured* and assemble a :class:`~jackknife_ros.observer.sensor_frame.SensorFrame` when the observer steps;
the observer core then judges freshness from the stamps (``max_age``), so stale data is never
silently taken as current.

:class:`InputMonitor` counts what came in (valid, malformed, non-finite, stale) and turns it into
per-input health reports (level + message + key/values) for a diagnostics topic. Levels follow
``diagnostic_msgs/DiagnosticStatus`` (OK, WARN, ERROR, STALE) but are plain ints here.

All times in seconds on one clock (ROS time of the node, i.e. simulation time under
``use_sim_time``); speeds m/s; angles rad; rates rad/s; accelerations m/s².
"""
from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from jackknife_ros.observer.sensor_frame import HUB_NAMES, SensorFrame

N_HUBS = len(HUB_NAMES)
INPUT_NAMES = ('imu', 'steering', 'wheel_speeds', 'brake_status')
#: Inputs without which there is no estimate (``brake_status`` only adds evidence).
REQUIRED_INPUTS = ('imu', 'steering', 'wheel_speeds')
_nan = math.nan
_isfinite = math.isfinite


class Level(enum.IntEnum):
    """Health level, numerically equal to ``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


class MessageError(ValueError):
    """A sensor message that cannot be interpreted (wrong array lengths, unknown joint names)."""


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Tractor IMU: yaw rate (rad/s, CCW +), lateral and longitudinal acceleration (m/s², ISO)."""

    stamp: float
    yaw_rate: float = _nan
    lateral_accel: float = _nan
    longitudinal_accel: float = _nan

    def non_finite(self) -> tuple[str, ...]:
        """Names of the fields that are nan or inf."""
        return tuple(n for n in ('yaw_rate', 'lateral_accel', 'longitudinal_accel')
                     if not _isfinite(getattr(self, n)))


@dataclass(frozen=True, slots=True)
class SteeringSample:
    """Steering-wheel (hand-wheel) angle, rad, left positive."""

    stamp: float
    handwheel_angle: float = _nan

    def non_finite(self) -> tuple[str, ...]:
        return () if _isfinite(self.handwheel_angle) else ('handwheel_angle',)


@dataclass(frozen=True, slots=True)
class WheelSpeedSample:
    """Hub linear speeds ω·r_w (m/s) in :data:`HUB_NAMES` order; ``nan`` = no sensor / not available."""

    stamp: float
    wheel_speed: tuple[float, ...] = (_nan,) * N_HUBS

    def __post_init__(self) -> None:
        if len(self.wheel_speed) != N_HUBS:
            raise MessageError(f'wheel speeds need {N_HUBS} hubs ({", ".join(HUB_NAMES)}), '
                               f'got {len(self.wheel_speed)}')

    def valid_hubs(self) -> tuple[str, ...]:
        return tuple(h for h, w in zip(HUB_NAMES, self.wheel_speed) if _isfinite(w))


@dataclass(frozen=True, slots=True)
class BrakeStatusSample:
    """Brake demand (pedal fraction 0–1) and the two ABS ECUs' states (``ABS_FAILED`` /
    ``ABS_READY`` / ``ABS_ACTIVE`` of :mod:`~jackknife_ros.observer.sensor_frame`, nan unknown)."""

    stamp: float
    brake_demand: float = _nan
    tractor_abs: float = _nan
    trailer_abs: float = _nan

    def non_finite(self) -> tuple[str, ...]:
        return tuple(n for n in ('brake_demand', 'tractor_abs', 'trailer_abs') if not _isfinite(getattr(self, n)))


def assemble_frame(t: float, imu: ImuSample | None, steering: SteeringSample | None,
                   wheels: WheelSpeedSample | None, brakes: BrakeStatusSample | None = None) -> SensorFrame:
    """The observer's input at time ``t`` from the newest sample of each group.

    A group never received gives ``nan`` values *and* a ``nan`` stamp; the observer reports those
    values as missing. Each received group keeps its own measurement stamp, so a sample that stopped
    arriving is seen as stale by the observer rather than re-used as if it were new.
    """
    f = SensorFrame(t=float(t))
    if imu is not None:
        f.yaw_rate = float(imu.yaw_rate)
        f.lateral_accel = float(imu.lateral_accel)
        f.longitudinal_accel = float(imu.longitudinal_accel)
        f.imu_stamp = float(imu.stamp)
    if steering is not None:
        f.handwheel_angle = float(steering.handwheel_angle)
        f.steering_stamp = float(steering.stamp)
    if wheels is not None:
        f.wheel_speed = np.array(wheels.wheel_speed, dtype=float)
        f.wheel_speed_stamp = float(wheels.stamp)
    if brakes is not None:
        f.brake_demand = float(brakes.brake_demand)
        f.tractor_abs = float(brakes.tractor_abs)
        f.trailer_abs = float(brakes.trailer_abs)
        f.brake_stamp = float(brakes.stamp)
    return f


def frame_brake_status(frame: SensorFrame) -> BrakeStatusSample | None:
    """The brake-status sample of a frame, ``None`` if the frame carries none (all nan)."""
    vals = (float(frame.brake_demand), float(frame.tractor_abs), float(frame.trailer_abs))
    if not any(_isfinite(v) for v in vals):
        return None
    stamp = float(frame.brake_stamp)
    return BrakeStatusSample(stamp if _isfinite(stamp) else float(frame.t), *vals)


def split_frame(frame: SensorFrame) -> tuple[ImuSample, SteeringSample, WheelSpeedSample]:
    """The three samples a :class:`SensorFrame` is made of (inverse of :func:`assemble_frame`).

    A ``nan`` stamp in the frame (no stamp given) becomes the frame time ``t``: a message always
    carries a stamp.
    """
    def stamp(s: float) -> float:
        return float(s) if _isfinite(float(s)) else float(frame.t)
    ws = np.asarray(frame.wheel_speed, dtype=float).reshape(-1)
    return (ImuSample(stamp(frame.imu_stamp), float(frame.yaw_rate), float(frame.lateral_accel),
                      float(frame.longitudinal_accel)),
            SteeringSample(stamp(frame.steering_stamp), float(frame.handwheel_angle)),
            WheelSpeedSample(stamp(frame.wheel_speed_stamp), tuple(float(x) for x in ws)))


# --------------------------------------------------------------------------------------------------
# Input health

@dataclass(frozen=True, slots=True)
class InputReport:
    """Health of one input group at one time: what a ``DiagnosticStatus`` carries."""

    name: str
    level: Level
    message: str
    values: Mapping[str, str]


@dataclass
class _InputState:
    received: int = 0
    rejected: int = 0
    non_finite: Counter[str] = field(default_factory=Counter)
    last_stamp: float = _nan
    last_error: str = ''


class InputMonitor:
    """Counts the samples of each input group and reports their health.

    :param stale_timeout: a group whose newest sample is older than this (s) is STALE.
    :param future_tolerance: a sample stamped more than this (s) after ``now`` is flagged (clock
        mismatch between publisher and observer).

    Rules (per group): never received → STALE "no data"; newest sample older than
    ``stale_timeout`` → STALE; stamped in the future → WARN; newest sample has non-finite values →
    WARN (ERROR for wheel speeds when no hub is valid); wheel hubs that were valid earlier and are
    now ``nan`` → WARN; malformed messages since the last report → WARN; otherwise OK.
    """

    def __init__(self, stale_timeout: float, future_tolerance: float = 0.005) -> None:
        if not (_isfinite(stale_timeout) and stale_timeout > 0):
            raise ValueError(f'stale_timeout must be a positive number of seconds, got {stale_timeout!r}')
        if not (_isfinite(future_tolerance) and future_tolerance >= 0):
            raise ValueError(f'future_tolerance must be >= 0 s, got {future_tolerance!r}')
        self.stale_timeout = float(stale_timeout)
        self.future_tolerance = float(future_tolerance)
        self._state = {n: _InputState() for n in INPUT_NAMES}
        self._latest: dict[str, Any] = {n: None for n in INPUT_NAMES}
        self._hubs_seen: set[str] = set()
        self._rejected_reported = {n: 0 for n in INPUT_NAMES}

    # One property per input group (named access; alike by design).
    @property
    def imu(self) -> ImuSample | None:
        return self._latest['imu']

    @property
    def steering(self) -> SteeringSample | None:
        return self._latest['steering']

    @property
    def wheels(self) -> WheelSpeedSample | None:
        return self._latest['wheel_speeds']

    @property
    def brakes(self) -> BrakeStatusSample | None:
        return self._latest['brake_status']

    def accept(self, sample: ImuSample | SteeringSample | WheelSpeedSample | BrakeStatusSample) -> None:
        """Record a new sample as the newest of its group."""
        name = _group(sample)
        st = self._state[name]
        st.received += 1
        st.last_stamp = float(sample.stamp)
        if isinstance(sample, WheelSpeedSample):
            bad = [h for h, w in zip(HUB_NAMES, sample.wheel_speed) if not _isfinite(w)
                   and h in self._hubs_seen]
            self._hubs_seen.update(sample.valid_hubs())
            st.non_finite.update(bad)
        else:
            st.non_finite.update(sample.non_finite())
        self._latest[name] = sample

    def reject(self, name: str, reason: str) -> None:
        """Count a message of group ``name`` that could not be used (it does not replace the newest)."""
        st = self._state[name]
        st.rejected += 1
        st.last_error = reason

    def frame(self, t: float) -> SensorFrame:
        """:func:`assemble_frame` from the newest samples."""
        return assemble_frame(t, self.imu, self.steering, self.wheels, self.brakes)

    def stale_inputs(self, now: float) -> tuple[str, ...]:
        """Required groups never received or older than ``stale_timeout`` at ``now``."""
        out = []
        for name in REQUIRED_INPUTS:
            s = self._latest[name]
            if s is None or not now - float(s.stamp) <= self.stale_timeout:
                out.append(name)
        return tuple(out)

    def reports(self, now: float) -> list[InputReport]:
        """One report per group at time ``now`` (s). Marks the malformed count as reported."""
        return [self._report(name, now) for name in INPUT_NAMES]

    def levels(self, now: float) -> dict[str, Level]:
        """Levels only (does not mark anything reported), to detect changes cheaply."""
        return {name: self._report(name, now, mark=False).level for name in INPUT_NAMES}

    def _report(self, name: str, now: float, mark: bool = True) -> InputReport:
        """The report of group ``name``; without ``mark`` (a level check every step) the key/values
        are left out and the malformed count is not marked reported."""
        st = self._state[name]
        s = self._latest[name]
        new_rejects = st.rejected - self._rejected_reported[name]
        values: dict[str, str] = {}
        if mark:
            self._rejected_reported[name] = st.rejected
            values['received'] = str(st.received)
            values['rejected'] = str(st.rejected)
            if st.non_finite:
                values['non_finite'] = ', '.join(f'{k}={v}' for k, v in sorted(st.non_finite.items()))
            if st.last_error:
                values['last_error'] = st.last_error
        if s is None:
            if name not in REQUIRED_INPUTS:
                return InputReport(name, Level.OK, 'not received (optional: no brake-risk prediction)', values)
            return InputReport(name, Level.STALE, 'no data received', values)
        age = now - float(s.stamp)
        if mark:
            values['age_s'] = _fmt(age)
        level, problems = Level.OK, []
        if age < -self.future_tolerance:
            level = Level.WARN
            problems.append(f'stamped {-age:.3f} s in the future (clock mismatch?)')
        elif not age <= self.stale_timeout:
            return InputReport(name, Level.STALE,
                               f'stale: newest sample {age:.3f} s old (> {self.stale_timeout:g} s)',
                               values)
        if isinstance(s, WheelSpeedSample):
            valid = s.valid_hubs()
            if mark:
                values['valid_hubs'] = ' '.join(valid) if valid else '(none)'
            lost = sorted(self._hubs_seen - set(valid), key=HUB_NAMES.index)
            if not valid:
                level = Level.ERROR
                problems.append('no valid wheel speed')
            elif lost:
                level = max(level, Level.WARN)
                problems.append(f'wheel speed lost on {" ".join(lost)}')
        else:
            nf = s.non_finite()
            if nf:
                level = max(level, Level.WARN)
                problems.append(f'non-finite {", ".join(nf)}')
        if new_rejects:
            level = max(level, Level.WARN)
            problems.append(f'{new_rejects} malformed message(s): {st.last_error}')
        return InputReport(name, level, '; '.join(problems) if problems else 'ok', values)


_GROUP_OF_TYPE = {ImuSample: 'imu', SteeringSample: 'steering', WheelSpeedSample: 'wheel_speeds',
                  BrakeStatusSample: 'brake_status'}


def _group(sample: Any) -> str:
    group = _GROUP_OF_TYPE.get(type(sample))
    if group is None:
        raise TypeError(f'not a sensor sample: {type(sample).__name__}')
    return group


def _fmt(x: float) -> str:
    """Numbers in key/values: 6 significant digits, 'nan' / 'inf' / '-inf' spelled out."""
    if math.isnan(x):
        return 'nan'
    if math.isinf(x):
        return 'inf' if x > 0 else '-inf'
    return f'{x:.6g}'


def format_value(x: Any) -> str:
    """A key/value string for a number, bool, enum, or text (used by every diagnostics message)."""
    # The exact built-in types first: most values are, and the generic tests below cost ~1 µs each.
    cls = x.__class__
    if cls is float:
        return _fmt(x)
    if cls is str:
        return x
    if cls is int:
        return str(x)
    if isinstance(x, bool):
        return 'true' if x else 'false'
    if isinstance(x, enum.Enum):
        return x.name
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        return _fmt(float(x))
    if x is None:
        return 'n/a'
    if isinstance(x, Sequence) and not isinstance(x, str):
        return ' '.join(format_value(v) for v in x)
    return str(x)
