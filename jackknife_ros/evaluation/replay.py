"""The hitch observer run offline over a recorded bag, scored against its recorded truth.

:func:`replay_observer` reads the bag's sensor topics as frames
(:func:`~jackknife_ros.bag.sensor_bag.read_sensor_bag`), runs
:class:`~jackknife_ros.observer.ekf.HitchObserver` over them, as the live node would have, and
compares the estimate with ``/truth/hitch`` when the bag has it. A damaged bag replays what could be
read, and the summary says ``partial`` with the log-time ranges lost.
"""
from __future__ import annotations

import math
import os
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from jackknife_ros.bag.sensor_bag import SensorBag, read_sensor_bag

_nan = math.nan


@dataclass
class ReplayResult:
    """The observer's output over a bag, one entry per frame (angles rad, rates rad/s)."""

    bag: SensorBag
    t: np.ndarray
    hitch_angle: np.ndarray
    hitch_rate: np.ndarray
    hitch_angle_std: np.ndarray
    warning: np.ndarray            # WarningLevel values (0 OK, 1 CAUTION, 2 WARNING)
    modes: Counter
    status_counts: Counter
    diagnostics: list[tuple[float, str]]
    true_hitch_angle: np.ndarray | None   # truth at the frame times (nan outside its span)

    def hitch_angle_rms_error_deg(self) -> float | None:
        """RMS of estimate − truth where both exist, degrees; ``None`` without truth or overlap."""
        if self.true_hitch_angle is None:
            return None
        e = self.hitch_angle - self.true_hitch_angle
        e = e[np.isfinite(e)]
        return float(np.degrees(np.sqrt(np.mean(e * e)))) if e.size else None

    def summary(self) -> dict[str, Any]:
        """JSON-able summary (what ``jackknife replay --json`` prints)."""
        def first(level: int) -> float | None:
            idx = np.flatnonzero(self.warning >= level)
            return float(self.t[idx[0]]) if idx.size else None

        rep = self.bag.recovery
        finite = np.isfinite(self.hitch_angle)
        out: dict[str, Any] = {
            'bag': str(self.bag.path),
            'time_source': self.bag.time_source,
            'order': self.bag.order,
            'frames': int(self.t.size),
            'duration_s': float(self.t[-1] - self.t[0]) if self.t.size > 1 else 0.0,
            'messages': dict(self.bag.counts),
            'message_problems': dict(self.bag.problems),
            'partial': rep.partial,
            'lost_time_ranges_s': rep.lost_ranges_s(self.bag.start_time_ns),
            'recovery': rep.as_dict(self.bag.start_time_ns),
            'first_caution_t': first(1),
            'first_warning_t': first(2),
            'max_warning': int(self.warning.max()) if self.warning.size else 0,
            'max_abs_hitch_angle_deg': (float(np.degrees(np.max(np.abs(self.hitch_angle[finite]))))
                                        if finite.any() else None),
            'estimate_available_fraction': float(finite.mean()) if finite.size else 0.0,
            'mode_counts': dict(self.modes),
            'status_counts': dict(self.status_counts),
            'diagnostics': len(self.diagnostics),
            'truth': self.true_hitch_angle is not None,
            'hitch_angle_rms_error_deg': self.hitch_angle_rms_error_deg(),
        }
        if self.true_hitch_angle is not None:
            tg = self.true_hitch_angle
            ok = np.isfinite(tg)
            out['true_max_abs_hitch_angle_deg'] = (float(np.degrees(np.max(np.abs(tg[ok]))))
                                                   if ok.any() else None)
            e = np.abs(self.hitch_angle - tg)
            e = e[np.isfinite(e)]
            out['hitch_angle_max_error_deg'] = float(np.degrees(e.max())) if e.size else None
        return out


def replay_observer(bag_path: str | os.PathLike[str], vehicle: Any = 'half_gvw',
                    observer_config: Any = None, *, time_source: str = 'header',
                    order: str = 'time') -> ReplayResult:
    """Run :class:`~jackknife_ros.observer.ekf.HitchObserver` over a bag's sensor topics.

    :param bag_path: ``.mcap`` file or rosbag2 directory (recoverable damage is tolerated and reported).
    :param vehicle: :class:`~jackknife_ros.vehicle.params.VehicleParams`, or a vehicle YAML path / config name.
    :param observer_config: :class:`~jackknife_ros.observer.config.ObserverConfig`, a YAML path / config name, or
        ``None`` for ``config/observer.yaml``.
    :param time_source, order: see :func:`read_sensor_bag`.

    With ``/truth/hitch`` in the bag, the truth is interpolated at the frame times (``nan`` outside
    its time span) into :attr:`ReplayResult.true_hitch_angle`.
    """
    from jackknife_ros.observer.config import ObserverConfig, load_observer_config
    from jackknife_ros.observer.ekf import HitchObserver
    from jackknife_ros.observer.output import status_names
    from jackknife_ros.vehicle.params import VehicleParams, load_vehicle

    if not isinstance(vehicle, VehicleParams):
        vehicle = load_vehicle(vehicle)
    if observer_config is None:
        observer_config = load_observer_config()
    elif not isinstance(observer_config, ObserverConfig):
        observer_config = load_observer_config(observer_config)
    bag = read_sensor_bag(bag_path, time_source=time_source, order=order)
    obs = HitchObserver(vehicle, observer_config)
    n = len(bag.frames)
    t = np.array([f.t for f in bag.frames], dtype=float)
    g, q, gs = np.full(n, _nan), np.full(n, _nan), np.full(n, _nan)
    lv = np.zeros(n, dtype=int)
    modes: Counter = Counter()
    flags: Counter = Counter()
    diags: list[tuple[float, str]] = []
    for i, fr in enumerate(bag.frames):
        o = obs.step(fr)
        g[i], q[i], gs[i], lv[i] = o.hitch_angle, o.hitch_rate, o.hitch_angle_std, int(o.warning)
        modes[o.mode] += 1
        flags.update(status_names(o.status))
        if o.diagnostic:
            diags.append((fr.t, o.diagnostic))
    true_g = None
    if bag.truth is not None and bag.truth.t.size:
        order = np.argsort(bag.truth.t, kind='stable')
        true_g = np.interp(t, bag.truth.t[order], bag.truth.hitch_angle[order],
                           left=_nan, right=_nan)
    return ReplayResult(bag=bag, t=t, hitch_angle=g, hitch_rate=q, hitch_angle_std=gs, warning=lv,
                        modes=modes, status_counts=flags, diagnostics=diags,
                        true_hitch_angle=true_g)
