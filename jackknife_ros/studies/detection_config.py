"""The detection study's configuration: the Monte-Carlo draws, the training / held-out split and
how the warning threshold is chosen.

Every Monte-Carlo run belongs to one *split*: ``train`` or ``test`` (held out). Run ``i`` of a split
draws its parameters from ``numpy.random.default_rng([seed, 7, stream, i])`` (stream 0: train,
1: test) and simulates with a seed from the same sequence, so the two splits never share a draw or
a simulation seed and a run does not depend on how many runs either split has. Thresholds and any
tuning are chosen on the ``train`` rows only; every reported number comes from the ``test`` rows
and from the fixed runs, which no choice looks at.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

SPLITS = ('train', 'test')
_STREAM = {'train': 0, 'test': 1}


@dataclass(frozen=True)
class DetectionStudyConfig:
    """Monte-Carlo distributions (uniform ranges ``(low, high)`` unless said otherwise), split sizes and
    the threshold-selection rule."""

    train_runs: int = 200
    test_runs: int = 700
    #: Share of Monte-Carlo runs drawn from the unbraked manoeuvres (the hard stable cases), the rest
    #: from the brake-in-turn matrix.
    manoeuvre_share: float = 0.5
    manoeuvre_bases: tuple[str, ...] = ('dlc-curve',)
    #: Trailer mass factor: half-GVW rig, empty rig.
    payload_half_gvw: tuple[float, float] = (0.6, 1.4)
    payload_empty: tuple[float, float] = (1.0, 1.5)
    mu_scale: tuple[float, float] = (0.75, 1.25)
    speed_scale: tuple[float, float] = (0.9, 1.08)
    #: Sensor noise multiplier (yaw rate, lateral acceleration, hand wheel) and bias standard deviations.
    noise_scale: tuple[float, float] = (0.5, 2.0)
    yaw_rate_bias_std_deg_s: float = 0.25
    lateral_accel_bias_std: float = 0.1
    handwheel_bias_std_deg: float = 1.0
    #: The driver (every run): preview time s, neuromuscular lag s, preview steering gain.
    preview_time: tuple[float, float] = (0.4, 1.6)
    lag: tuple[float, float] = (0.05, 0.2)
    steer_gain: tuple[float, float] = (0.7, 1.3)
    #: The lane change of a manoeuvre run: |amplitude| m (either side), length m, start m.
    lane_change_amplitude: tuple[float, float] = (0.8, 2.0)
    lane_change_length: tuple[float, float] = (40.0, 80.0)
    lane_change_start: tuple[float, float] = (110.0, 150.0)
    #: EKF CAUTION thresholds ``caution_time_to_limit`` (s) of the sweep.
    thresholds: tuple[float, ...] = (0.25, 0.5, 1.0, 1.5, 2.0, 2.5)
    #: Selection on the training rows: among thresholds whose false-alarm rate is ≤ the target and
    #: whose upper 95 % bound is ≤ the bound target, the one with the most early detections; if none
    #: qualifies, the one with the fewest false alarms.
    false_alarm_target: float = 0.01
    false_alarm_upper_target: float = 0.03
    #: Actionable margin that counts as enough to act on (s).
    margin_target: float = 0.2
    #: Bisect the point of no return on the training runs too (it is reported on the held-out and
    #: fixed runs; nothing is tuned on it).
    no_return_on_training: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith('_runs') and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise ValueError(f'{f.name} must be a non-negative integer, got {v!r}')
            if isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v) \
                    and f.name != 'thresholds' and not (math.isfinite(v[0]) and math.isfinite(v[1]) and v[0] <= v[1]):
                raise ValueError(f'{f.name} must be a finite range (low ≤ high), got {v!r}')
        if not 0.0 <= self.manoeuvre_share <= 1.0:
            raise ValueError(f'manoeuvre_share must be in [0, 1], got {self.manoeuvre_share!r}')
        for thr in self.thresholds:
            if not (isinstance(thr, (int, float)) and not isinstance(thr, bool) and math.isfinite(thr) and thr > 0):
                raise ValueError(f'warning thresholds must be positive seconds, got {thr!r}')

    def runs(self, split: str) -> int:
        return self.train_runs if split == 'train' else self.test_runs

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def stream(split: str) -> int:
    """The random stream of a split (the third element of the draws' seed sequence)."""
    if split not in _STREAM:
        raise ValueError(f'split must be one of {", ".join(SPLITS)}, got {split!r}')
    return _STREAM[split]


def describe(cfg: DetectionStudyConfig, seed: int) -> list[str]:
    """Markdown bullets stating the split and the draws (docs/detection.md)."""
    def rng(r: tuple[float, float], unit: str = '') -> str:
        return f'U({r[0]:g}, {r[1]:g}){unit}'
    return [
        f'**Split.** Monte-Carlo runs: {cfg.train_runs} *training* runs (random stream '
        f'`default_rng([{seed}, 7, 0, i])`) and {cfg.test_runs} *held-out* runs (stream `[{seed}, 7, 1, i]`); '
        'simulation seeds come from the same streams, so the sets share no draw. The CAUTION threshold is '
        'chosen on the training runs only; every other table reports the held-out runs and the fixed runs, '
        'which no choice looks at.',
        f'**Draws.** {cfg.manoeuvre_share:.0%} of the runs are unbraked manoeuvres '
        f'({", ".join(cfg.manoeuvre_bases)}: lane change ±{rng(cfg.lane_change_amplitude, " m")} either side, '
        f'length {rng(cfg.lane_change_length, " m")}, start {rng(cfg.lane_change_start, " m")}), the rest a '
        f'brake-in-turn matrix run. Every run: driver preview {rng(cfg.preview_time, " s")}, lag '
        f'{rng(cfg.lag, " s")}, steering gain {rng(cfg.steer_gain)}; trailer mass × '
        f'{rng(cfg.payload_half_gvw)} (half GVW) or × {rng(cfg.payload_empty)} (empty); μ × {rng(cfg.mu_scale)}; '
        f'entry speed × {rng(cfg.speed_scale)}; sensor noise × {rng(cfg.noise_scale)}; biases N(0, '
        f'{cfg.yaw_rate_bias_std_deg_s:g} °/s) yaw rate, N(0, {cfg.lateral_accel_bias_std:g} m/s²) lateral '
        f'acceleration, N(0, {cfg.handwheel_bias_std_deg:g}°) hand wheel. The observer is not told the drawn '
        'payload or μ.',
        f'**Threshold selection (training runs).** Sweep of `caution_time_to_limit` over '
        f'{", ".join(f"{t:g}" for t in cfg.thresholds)} s: among thresholds with a false-alarm rate ≤ '
        f'{cfg.false_alarm_target:.0%} and an upper 95 % bound ≤ {cfg.false_alarm_upper_target:.0%}, the one with '
        'the most early detections; if none qualifies, the one with the fewest false alarms.',
    ]
