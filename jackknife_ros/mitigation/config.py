"""Stability-controller tuning: :class:`StabilityConfig` (``config/stability.yaml``), declared once
through :mod:`jackknife_ros.common.config` (loader, bounds, node parameters, documentation tables).

Slips are |κ| fractions of the reference speed; angles in the file in degrees, SI inside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from jackknife_ros.can.intervention import AxleGroup
from jackknife_ros.common.config import Config, find_config, read_config_yaml, section, setting

CONFIG_NAME = 'stability'
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class GroupTuning(Config):
    """One axle group's thresholds (slips as |κ| fractions; rates 1/s)."""

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    lock_slip: float = setting(0.3, '', 'worst wheel beyond this for lock_time: a lock (the group is released)',
                               gt=0, lt=1)
    arm_slip: float = setting(0.15, '', "worst wheel beyond this for arm_time while the hitch diverges with "
                              "this group's cause: released", gt=0, lt=1)
    target_slip: float = setting(0.08, '', "a limited group's limit falls while its worst wheel slips beyond "
                                 'this', gt=0, lt=1)
    limit_margin: float = setting(0.85, '', 'limit after a release = this × the pressure at which the wheel '
                                  'broke away', gt=0, le=1)
    limit_rise_rate: float = setting(1.0, '1/s', 'relative growth of the limit while the worst wheel slips less '
                                     'than target_slip', gt=0)
    limit_fall_rate: float = setting(1.5, '1/s', 'relative fall of the limit beyond target_slip', gt=0)


_TRAILER = GroupTuning(lock_slip=0.5, arm_slip=0.3, target_slip=0.15, limit_margin=0.7, limit_rise_rate=0.4,
                       limit_fall_rate=1.0)


@dataclass(frozen=True)
class StabilityConfig(Config):
    """Stability-controller tuning, SI (Pa, m/s, s, rad, rad/s)."""

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    braking_pressure: float = setting(14.0, 'kPa', 'driver demand above this is braking',
                                      key='braking_pressure_kpa', gt=0, scale=1e3)
    full_pedal_pressure: float = setting(758.4, 'kPa', "driver's demand at a full pedal (EBC1 pedal position "
                                         '100 %): the reservoir, 110 psi', key='full_pedal_pressure_kpa', gt=0,
                                         scale=1e3)
    min_speed: float = setting(2.5, 'm/s', 'no intervention below this reference speed', gt=0)
    lock_time: float = setting(0.06, 's', 'a lock lasts this long before the group is released', gt=0)
    arm_time: float = setting(0.06, 's', 'arm evidence lasts this long before the cause group is released',
                              gt=0)
    recovered_slip: float = setting(0.06, '', 'wheels within this slip roll again', gt=0, lt=1)
    recovered_time: float = setting(0.03, 's', 'a released group rolls this long before it is re-applied '
                                    'as a limit', gt=0)
    held_slip: float = setting(0.03, '', "the cause's group, hitch not yet safe: its limit rises only below this slip "
                               '(0: no rise)', ge=0, lt=1)
    warning_limit: float = setting(1.0, '', "a warning limits its cause's group (ABS failed) to this × the driver's "
                                   'demand at once (1: off)', gt=0, le=1)
    steer_ease_drive_slip: float = setting(0.04, '', "steer axle eased only while the drive tandem's worst "
                                           'wheel slips less than this (a sliding rear spins it)',
                                           gt=0, lt=1)
    limit_initial: float = setting(0.3, '', "limit after a release without a reported pressure, × the "
                                   "driver's demand", gt=0, lt=1)
    limit_exit_time: float = setting(0.6, 's', "a limit at the full driver's demand this long frees the group",
                                     gt=0)
    divergence_angle: float = setting(4.0, '°', 'articulation beyond the steady one by this ...',
                                      key='divergence_angle_deg', gt=0, scale=_DEG)
    divergence_rate: float = setting(6.0, '°/s', '... and moving away faster than this: the hitch diverges',
                                     key='divergence_rate_deg_s', gt=0, scale=_DEG)
    safe_angle: float = setting(3.0, '°', 'safe region: within this of the steady articulation ...',
                                key='safe_angle_deg', gt=0, scale=_DEG)
    safe_rate: float = setting(3.0, '°/s', '... and slower than this', key='safe_rate_deg_s', gt=0, scale=_DEG)
    safe_yaw_rate_error: float = setting(3.0, '°/s', 'without a supported hitch estimate: safe while the yaw '
                                         'rate is within this of the steady one', key='safe_yaw_rate_error_deg_s',
                                         gt=0, scale=_DEG)
    safe_time: float = setting(0.5, 's', "in the safe region this long: the cause's group may be freed", gt=0)
    frame_period: float = setting(0.02, 's', 'XBR and axle-group frame period while active (can.md: 20 ms)', gt=0)
    xbr_deceleration: float = setting(8.0, 'm/s²', 'XBR demand (maximum mode) while a tractor instability is '
                                      'answered with the trailer ABS working', gt=0, le=15.0)
    steer: GroupTuning = section(GroupTuning, 'steer', 'steer axle')
    drive: GroupTuning = section(GroupTuning, 'drive', 'drive tandem')
    trailer: GroupTuning = section(GroupTuning, 'trailer', 'trailer tandem', default=_TRAILER)

    def group(self, group: AxleGroup) -> GroupTuning:
        return (self.steer, self.drive, self.trailer)[group]

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        for name in ('steer', 'drive', 'trailer'):
            g: GroupTuning = getattr(self, name)
            if not self.recovered_slip < g.target_slip <= g.arm_slip <= g.lock_slip:
                yield f'{name}.arm_slip', 'need recovered_slip < target_slip ≤ arm_slip ≤ lock_slip'
            if not self.held_slip < g.target_slip:
                yield 'held_slip', f'must be below {name}.target_slip'
            if g.limit_fall_rate * self.lock_time >= 1.0:
                yield f'{name}.limit_fall_rate', 'must be below 1/lock_time'
        if self.safe_angle > self.divergence_angle or self.safe_rate > self.divergence_rate:
            yield 'safe_angle_deg', 'the safe region must lie inside the divergence thresholds (hysteresis)'


def load_stability_config(name: str | Path = CONFIG_NAME) -> StabilityConfig:
    """Read ``config/stability.yaml`` (or a file laid out like it)."""
    path = find_config(name)
    return StabilityConfig.from_mapping(read_config_yaml(path), str(path))
