"""Sensor models of the simulated truck: what the observer and the ABS actually get.

Each channel adds, in order: a constant bias, band-limited noise (white noise through a first-order
low-pass, ``lowpass_hz`` = 10 Hz by default as in the source's tests, scaled so that the noise has
the configured standard deviation), quantisation, a latency (whole samples) and random dropouts
(``nan``). All randomness comes from one seeded generator, so a run is reproducible.

Ground truth (hitch angle and rate) is recorded separately and never fed to the observer.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from jackknife_ros.common.config import Config, section, setting
from jackknife_ros.observer.sensor_frame import SensorFrame


@dataclass(frozen=True)
class ChannelSpec(Config):
    """Error model of one sensor channel (SI units of the channel)."""

    noise_std: float = setting(0.0, 'channel unit', 'standard deviation of the band-limited noise', ge=0)
    bias: float = setting(0.0, 'channel unit', 'constant bias')
    quantum: float = setting(0.0, 'channel unit', 'resolution; 0 = continuous', ge=0)
    latency: float = setting(0.0, 's', 'delay, rounded to whole samples', ge=0, le=1)
    dropout_prob: float = setting(0.0, '', 'probability that one sample is lost (nan)', ge=0, le=1)
    lowpass_hz: float = setting(10.0, 'Hz', 'noise bandwidth; 0 = white', ge=0)

    @property
    def variance(self) -> float:
        """Variance of the channel's error about its bias: the noise plus the quantisation's q²/12."""
        return self.noise_std ** 2 + self.quantum ** 2 / 12.0


@dataclass(frozen=True)
class SensorConfig(Config):
    """Defaults: a MEMS yaw-rate gyro and accelerometer, a steering-angle sensor, ABS wheel-speed
    sensors (J1939 resolutions: 1/1024 rad steering, 1/256 km/h wheel speed). A scenario's
    ``sensors:`` mapping overrides single values (``sensors.yaw_rate.bias``)."""

    yaw_rate: ChannelSpec = section(ChannelSpec, 'yaw_rate', 'yaw-rate gyro, rad/s',
                                    ChannelSpec(noise_std=math.radians(0.2), quantum=1 / 8192))
    lateral_accel: ChannelSpec = section(ChannelSpec, 'lateral_accel', 'lateral accelerometer, m/s²',
                                         ChannelSpec(noise_std=0.05, quantum=1 / 2048))
    longitudinal_accel: ChannelSpec = section(ChannelSpec, 'longitudinal_accel',
                                              'longitudinal accelerometer, m/s²',
                                              ChannelSpec(noise_std=0.05, quantum=0.01))
    handwheel: ChannelSpec = section(ChannelSpec, 'handwheel', 'hand-wheel angle sensor, rad',
                                     ChannelSpec(noise_std=math.radians(0.3), quantum=1 / 1024))
    wheel_speed: ChannelSpec = section(ChannelSpec, 'wheel_speed', 'ABS wheel-speed sensors, m/s',
                                       ChannelSpec(noise_std=0.02, quantum=1 / 256 / 3.6, lowpass_hz=0.0))
    #: ABS-sensed wheels by default; the trailer's L4/R4 arrive when the trailer ABS publishes them.
    wheel_sensors: tuple[int, ...] = setting((0, 1, 2, 3, 6, 7), '', 'hubs whose wheel speed reaches the '
                                             'observer (0..9 = L1 R1 … R5)', ge=0, le=9, any_length=True)


class _Channel:
    def __init__(self, spec: ChannelSpec, dt: float, width: int, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.width = width
        if spec.lowpass_hz > 0:
            self.a = math.exp(-2 * math.pi * spec.lowpass_hz * dt)
            self.gain = spec.noise_std * math.sqrt((1 + self.a) / (1 - self.a))
        else:
            self.a = 0.0
            self.gain = spec.noise_std
        self.state = np.zeros(width)
        if spec.noise_std > 0 and spec.lowpass_hz > 0:
            self.state = rng.standard_normal(width) * spec.noise_std
        self.delay = int(round(spec.latency / dt))
        self.buffer: deque[np.ndarray] = deque()

    def sample_scalar(self, truth: float) -> float:
        """:meth:`sample` for a one-wide channel in plain floats (same random draws, same result:
        numpy's small-array overhead was most of a simulated period's sensor cost)."""
        s = self.spec
        if s.noise_std > 0:
            w = self.rng.standard_normal() * self.gain
            st = self.a * float(self.state[0]) + (1 - self.a) * w
            self.state[0] = st
            value = truth + s.bias + st
        else:
            value = truth + s.bias
        if s.quantum > 0:
            steps = value / s.quantum
            # round() halves to even as np.round does, at a tenth of its cost on a float; it
            # refuses NaN and infinities, which np.round passes through.
            value = (float(round(steps)) if math.isfinite(steps) else steps) * s.quantum
        if s.dropout_prob > 0 and self.rng.random() < s.dropout_prob:
            value = math.nan
        if self.delay == 0:
            return value
        self.buffer.append(value)
        if len(self.buffer) > self.delay:
            return self.buffer.popleft()
        return math.nan  # nothing has arrived yet

    def sample(self, truth: np.ndarray) -> np.ndarray:
        s = self.spec
        if s.noise_std > 0:
            w = self.rng.standard_normal(self.width) * self.gain
            self.state = self.a * self.state + (1 - self.a) * w
            value = truth + s.bias + self.state
        else:
            value = truth + s.bias
        if s.quantum > 0:
            value = np.round(value / s.quantum) * s.quantum
        if s.dropout_prob > 0:
            lost = self.rng.random(self.width) < s.dropout_prob
            value = np.where(lost, np.nan, value)
        self.buffer.append(value)
        if len(self.buffer) > self.delay:
            return self.buffer.popleft()
        return np.full(self.width, np.nan)  # nothing has arrived yet


@dataclass
class SensorFaults:
    """Scheduled faults: hub index → time from which its wheel-speed signal is lost (nan)."""

    wheel_lost_from: dict[int, float] = field(default_factory=dict)


class SensorSuite:
    """Samples the plant every ``dt`` and returns the observer's :class:`SensorFrame`."""

    def __init__(self, cfg: SensorConfig, dt: float, seed: int, steering_ratio: float,
                 faults: SensorFaults | None = None) -> None:
        self.cfg = cfg
        self.dt = dt
        rng = np.random.default_rng(seed)
        self._yaw = _Channel(cfg.yaw_rate, dt, 1, rng)
        self._ay = _Channel(cfg.lateral_accel, dt, 1, rng)
        self._ax = _Channel(cfg.longitudinal_accel, dt, 1, rng)
        self._hw = _Channel(cfg.handwheel, dt, 1, rng)
        self._ws = _Channel(cfg.wheel_speed, dt, 10, rng)
        self._mask = np.full(10, np.nan)
        self._mask[list(cfg.wheel_sensors)] = 1.0
        self.faults = faults or SensorFaults()
        self.steering_ratio = steering_ratio

    def sample(self, t: float, yaw_rate: float, ay: float, ax: float, handwheel: float,
               hub_speed: np.ndarray, brake_status: tuple[float, float, float] | None = None) -> SensorFrame:
        """One frame from the true signals (hub_speed: ω·r_w per hub, m/s). ``brake_status``:
        (pedal fraction, tractor ABS state, trailer ABS state) as the brake ECUs broadcast them
        (digital bus values: no noise model; the pedal at EBC1's 0.4 % resolution)."""
        ws = self._ws.sample(np.asarray(hub_speed, dtype=float)) * self._mask
        for hub, t_lost in self.faults.wheel_lost_from.items():
            if t >= t_lost:
                ws[hub] = np.nan
        return self.frame(t, self._yaw.sample_scalar(yaw_rate), self._ay.sample_scalar(ay),
                          self._ax.sample_scalar(ax), self._hw.sample_scalar(handwheel), ws, brake_status)

    def frame(self, t: float, yaw_rate: float, ay: float, ax: float, handwheel: float, wheel_speed: np.ndarray,
              brake_status: tuple[float, float, float] | None) -> SensorFrame:
        """The frame of sensed values at ``t`` (what :meth:`sample` returns), the brake status
        added (the pedal at EBC1's 0.4 % resolution)."""
        lat = self.cfg
        demand = tractor = trailer = math.nan
        if brake_status is not None:
            demand, tractor, trailer = brake_status
            demand = round(demand / 0.004) * 0.004 if math.isfinite(demand) else math.nan
        return SensorFrame(
            t=t,
            yaw_rate=yaw_rate,
            lateral_accel=ay,
            longitudinal_accel=ax,
            imu_stamp=t - lat.yaw_rate.latency,
            handwheel_angle=handwheel,
            steering_stamp=t - lat.handwheel.latency,
            wheel_speed=wheel_speed,
            wheel_speed_stamp=t - lat.wheel_speed.latency,
            brake_demand=demand, tractor_abs=tractor, trailer_abs=trailer,
            brake_stamp=t if brake_status is not None else math.nan,
        )
