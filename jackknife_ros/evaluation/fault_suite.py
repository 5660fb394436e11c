"""The observer's single-sensor fault suite: every fault class on every channel on straight, curve
and braking runs, each scored against the same run without the fault (no ROS).

For each case the clean sensor stream of a plant run gets one :class:`InjectedFault`; the observer
runs on both streams and :func:`score_case` measures what issue #14 asks of it:

* ``false_warning``: a WARNING on the faulted stream where the clean stream has none;
* ``flag_delay``: time from the fault's start to the first step whose status flags the channel
  (a fault bit, a missing/stale bit or a fault record of the channel), ``inf`` if never;
* ``recovered``: from ``recovery_time`` after the fault ends, the hitch angle within
  ``recovery_tolerance`` of the clean run's and the same warning level;
* ``unflagged_speed_error``: the largest speed error (against the plant's truth) on a step without
  ``SPEED_LOST``.

A fault that does not change the data beyond the channel's own noise (the wrong sign of a yaw rate
that is zero on a straight road) has no effect to detect: such cases are reported as ``no_effect``
and not held to the flag target.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from jackknife_ros.evaluation.fault_injection import (
    FAULT_KINDS,
    SCALAR_CHANNELS,
    InjectedFault,
    channel_hubs,
    inject_faults,
)
from jackknife_ros.observer.faults import CHANNEL_NAMES
from jackknife_ros.observer.output import ObserverOutput, ObserverStatus
from jackknife_ros.observer.sensor_frame import SensorFrame
from jackknife_ros.observer.warning import WarningLevel

#: Fault size per channel kind for the suite (SI): large enough to matter, as a broken sensor does.
MAGNITUDES = {
    'yaw_rate': {'spike': 0.3, 'noise': 0.05, 'bias': 0.1},
    'lateral_accel': {'spike': 5.0, 'noise': 1.0, 'bias': 1.5},
    'longitudinal_accel': {'spike': 5.0, 'noise': 1.0, 'bias': 1.0},
    'handwheel_angle': {'spike': 1.0, 'noise': 0.2, 'bias': 0.5},
    'wheel': {'spike': 8.0, 'noise': 2.0, 'bias': 3.0},
}
#: The channel's noise (SI): a fault whose data stay within 3 of these of the clean data has no effect.
NOISE = {'yaw_rate': 0.0035, 'lateral_accel': 0.05, 'longitudinal_accel': 0.05, 'handwheel_angle': 0.005,
         'wheel': 0.02}
SUITE_CHANNELS = ('yaw_rate', 'lateral_accel', 'longitudinal_accel', 'handwheel_angle', 'wheel:L1', 'wheel:R2',
                  'wheel:L4', 'axle:1', 'axle:2', 'axle:4', 'wheels:all')
_FLAG_BITS = {
    'yaw_rate': ObserverStatus.YAW_RATE_FAULT | ObserverStatus.YAW_RATE_MISSING | ObserverStatus.YAW_RATE_OUT_OF_RANGE,
    'lateral_accel': (ObserverStatus.LATERAL_ACCEL_FAULT | ObserverStatus.LATERAL_ACCEL_MISSING
                      | ObserverStatus.LATERAL_ACCEL_OUT_OF_RANGE),
    'longitudinal_accel': ObserverStatus.LONGITUDINAL_ACCEL_INVALID,
    'handwheel_angle': ObserverStatus.HANDWHEEL_FAULT | ObserverStatus.STEER_HELD,
}
_WHEEL_BITS = ObserverStatus.WHEEL_SPEED_FAULT | ObserverStatus.WHEEL_SPEED_PARTIAL | ObserverStatus.TRAILER_SLIP_UNKNOWN


def _kind_of(channel: str) -> str:
    return channel if channel in SCALAR_CHANNELS else 'wheel'


def suite_faults(start: float, duration: float, channels: Sequence[str] = SUITE_CHANNELS,
                 kinds: Sequence[str] = FAULT_KINDS) -> list[InjectedFault]:
    """One :class:`InjectedFault` per channel and kind, sized by :data:`MAGNITUDES`."""
    out = []
    for ch in channels:
        sizes = MAGNITUDES[_kind_of(ch)]
        for kind in kinds:
            out.append(InjectedFault(ch, kind, start, duration, sizes.get(kind, math.nan)))
    return out


@dataclass
class CaseScore:
    """The outcome of one fault case (module docstring)."""

    fault: InjectedFault
    no_effect: bool
    false_warning: bool
    flag_delay: float
    recovered: bool
    recovery_error_deg: float
    unflagged_speed_error: float
    max_hitch_error_deg: float

    @property
    def label(self) -> str:
        return self.fault.label


def _effect(fault: InjectedFault, clean: Sequence[SensorFrame], faulty: Sequence[SensorFrame]) -> bool:
    """Whether the fault changed the data: a value lost, or the mean change over the fault beyond
    3 × the channel's noise."""
    noise = NOISE[_kind_of(fault.channel)]
    hubs = channel_hubs(fault.channel)
    diffs = []
    for c, f in zip(clean, faulty):
        if not fault.active(c.t):
            continue
        if hubs:
            a = np.asarray(c.wheel_speed)[list(hubs)]
            b = np.asarray(f.wheel_speed)[list(hubs)]
        else:
            a = np.array([getattr(c, fault.channel)])
            b = np.array([getattr(f, fault.channel)])
        # A hub without a sensor carries nothing to fault.
        valid = np.isfinite(a)
        if not valid.any():
            continue
        if not np.isfinite(b[valid]).all():
            return True
        diffs.append(float(np.max(np.abs(b[valid] - a[valid]))))
    return bool(diffs) and float(np.mean(diffs)) > 3.0 * noise


def _flagged(fault: InjectedFault, out: ObserverOutput, records: Iterable[str]) -> bool:
    if fault.channel in SCALAR_CHANNELS:
        if out.status & _FLAG_BITS[fault.channel]:
            return True
        return fault.channel in records
    if out.status & _WHEEL_BITS or out.status & ObserverStatus.SPEED_DEAD_RECKONING and fault.channel == 'wheels:all':
        return True
    names = {CHANNEL_NAMES[4 + h] for h in channel_hubs(fault.channel)}
    return bool(names & set(records))


def score_case(fault: InjectedFault, clean_frames: Sequence[SensorFrame], clean_out: Sequence[ObserverOutput],
               faulty_frames: Sequence[SensorFrame], faulty_out: Sequence[ObserverOutput],
               fault_records: Sequence[Sequence[str]], truth_hitch: np.ndarray, truth_speed: np.ndarray,
               recovery_time: float = 2.0, recovery_tolerance_deg: float = 0.5) -> CaseScore:
    """Score one case; ``fault_records[k]`` are the channel names the observer reported faulty at
    step ``k``; ``truth_*`` the plant's hitch angle (rad) and speed (m/s) per frame."""
    t = np.array([o.t for o in faulty_out])
    clean_warn = any(o.warning == WarningLevel.WARNING for o in clean_out)
    false_warning = not clean_warn and any(o.warning == WarningLevel.WARNING for o in faulty_out)
    delay = math.inf
    for k, o in enumerate(faulty_out):
        if o.t < fault.start - 1e-9:
            continue
        if _flagged(fault, o, fault_records[k]):
            delay = o.t - fault.start
            break
        if o.t > fault.end:
            break
    g_f = np.array([o.hitch_angle for o in faulty_out])
    g_c = np.array([o.hitch_angle for o in clean_out])
    after = t >= fault.end + recovery_time
    rec_err = 0.0
    recovered = True
    if after.any():
        d = np.degrees(np.abs(g_f[after] - g_c[after]))
        # Where one run has no estimate (kinematic start-up, standstill) and the other does, that counts.
        both_nan = np.isnan(g_f[after]) & np.isnan(g_c[after])
        d = np.where(both_nan, 0.0, d)
        rec_err = float(np.nanmax(np.where(np.isnan(d), np.inf, d)))
        levels_equal = all(a.warning == b.warning for a, b, m in zip(faulty_out, clean_out, after) if m)
        recovered = rec_err <= recovery_tolerance_deg and levels_equal
    u = np.array([o.speed for o in faulty_out])
    lost = np.array([bool(o.status & ObserverStatus.SPEED_LOST) for o in faulty_out])
    err = np.abs(u - truth_speed[:len(u)])
    err = np.where(lost | np.isnan(err), 0.0, err)
    herr = np.degrees(np.abs(g_f - truth_hitch[:len(g_f)]))
    return CaseScore(fault, not _effect(fault, clean_frames, faulty_frames), false_warning, delay, recovered,
                     rec_err, float(err.max()) if err.size else 0.0,
                     float(np.nanmax(herr)) if np.isfinite(herr).any() else math.nan)


def run_observer(observer_factory, frames: Sequence[SensorFrame]) -> tuple[list[ObserverOutput], list[tuple[str, ...]]]:
    """Run a fresh observer over ``frames``; returns its outputs and, per step, the names of the
    channels it reported faulty."""
    obs = observer_factory()
    outs, recs = [], []
    for f in frames:
        outs.append(obs.step(f))
        recs.append(tuple(r.channel for r in obs.sensor_faults()))
    return outs, recs


def run_suite(observer_factory, frames: Sequence[SensorFrame], truth_hitch: np.ndarray, truth_speed: np.ndarray,
              faults: Iterable[InjectedFault], seed: int = 0) -> list[CaseScore]:
    """Score every fault in ``faults`` on one clean run."""
    clean_out, _ = run_observer(observer_factory, frames)
    scores = []
    for i, fault in enumerate(faults):
        faulty = inject_faults(frames, [fault], seed=seed + i)
        out, recs = run_observer(observer_factory, faulty)
        scores.append(score_case(fault, frames, clean_out, faulty, out, recs, truth_hitch, truth_speed))
    return scores
