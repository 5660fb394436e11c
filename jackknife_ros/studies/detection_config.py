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

from dataclasses import dataclass, fields
from typing import Any, Iterator

from jackknife_ros.common.config import Config, setting

SPLITS = ('train', 'test')
_STREAM = {'train': 0, 'test': 1}
#: A run whose truth is out of the box within this long of its end has not settled (s).
END_WINDOW_S = 2.0


@dataclass(frozen=True)
class DetectionStudyConfig(Config):
    """Monte-Carlo distributions (uniform ranges ``(low, high)`` unless said otherwise), split sizes and
    the threshold-selection rule."""

    train_runs: int = setting(200, '', 'Monte-Carlo training runs (the threshold is chosen on them)', ge=0)
    test_runs: int = setting(700, '', 'held-out Monte-Carlo runs (every reported number; ≥ 300 stable)', ge=0)
    manoeuvre_share: float = setting(0.5, '', 'share of the runs drawn from the unbraked manoeuvres (the hard '
                                     'stable cases); the rest from the brake-in-turn matrix', ge=0, le=1)
    manoeuvre_bases: tuple[str, ...] = setting(('dlc-curve',), '', 'scenarios the manoeuvre runs start from',
                                               kind='strings', any_length=True, allow_empty=False)
    payload_half_gvw: tuple[float, float] = setting((0.6, 1.4), '', 'trailer mass factor range, half-GVW rig', gt=0)
    payload_empty: tuple[float, float] = setting((1.0, 1.5), '', 'trailer mass factor range, empty rig', gt=0)
    mu_scale: tuple[float, float] = setting((0.75, 1.25), '', 'road friction factor range', gt=0)
    speed_scale: tuple[float, float] = setting((0.9, 1.08), '', 'entry speed factor range', gt=0)
    noise_scale: tuple[float, float] = setting((0.5, 2.0), '', 'sensor noise factor range (yaw rate, lateral '
                                               'acceleration, hand wheel)', ge=0)
    yaw_rate_bias_std_deg_s: float = setting(0.25, '°/s', 'standard deviation of the yaw-rate bias', ge=0)
    lateral_accel_bias_std: float = setting(0.1, 'm/s²', 'standard deviation of the lateral acceleration bias',
                                            ge=0)
    handwheel_bias_std_deg: float = setting(1.0, '°', 'standard deviation of the hand-wheel bias', ge=0)
    # The drivers are drawn where their preview loop holds this rig (docs/studies.md, "A driver who
    # closes the loop"): a short preview with a low gain drives the rig into a growing swing that a
    # driver would not (the rig alone is well damped), so the hard stable cases come from quick,
    # firm drivers and sharp lane changes instead. Until 2026-12-18: preview 0.4-1.6 s, gain 0.7-1.3,
    # amplitude 0.8-2.0 m, length 40-80 m, and half the lane changes ended in driver-made jackknifes.
    preview_time: tuple[float, float] = setting((1.0, 2.0), 's', "range of the driver's preview time", gt=0)
    lag: tuple[float, float] = setting((0.05, 0.2), 's', "range of the driver's neuromuscular lag", ge=0)
    steer_gain: tuple[float, float] = setting((2.5, 5.0), '', "range of the driver's preview steering gain", gt=0)
    lane_change_amplitude: tuple[float, float] = setting((1.0, 2.5), 'm', 'lane change |amplitude| range (either '
                                                         'side)', gt=0)
    lane_change_length: tuple[float, float] = setting((35.0, 70.0), 'm', 'lane change length range', gt=0)
    lane_change_start: tuple[float, float] = setting((110.0, 150.0), 'm', 'lane change start range', ge=0)
    # To 2.5 s until the brake risk got its own threshold; beyond 1.5 s the training false alarms
    # only grew (issue #10).
    thresholds: tuple[float, ...] = setting((0.25, 0.5, 1.0, 1.5), 's', 'EKF CAUTION thresholds '
                                            'caution_time_to_limit of the sweep', gt=0, any_length=True)
    #: Selection on the training rows: among thresholds whose false-alarm rate is ≤ the target and
    #: whose upper 95 % bound is ≤ the bound target, the one with the most early detections; if none
    #: qualifies, the one with the fewest false alarms.
    false_alarm_target: float = setting(0.01, '', 'false-alarm rate a chosen threshold stays within', ge=0, le=1)
    false_alarm_upper_target: float = setting(0.03, '', "the same for the rate's upper 95 % bound", ge=0, le=1)
    margin_target: float = setting(0.2, 's', 'actionable margin that counts as enough to act on', ge=0)
    no_return_on_training: bool = setting(False, '', 'bisect the point of no return on the training runs too '
                                          '(reported on held-out and fixed runs; nothing is tuned on it)')

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        for s in self.settings():
            v = getattr(self, s.name)
            if s.length == 2 and not v[0] <= v[1]:
                yield s.key, f'must be a range (low ≤ high), got {list(v)}'

    def __post_init__(self) -> None:
        self.validate()     # built in code and from the command line, checked like a file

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
