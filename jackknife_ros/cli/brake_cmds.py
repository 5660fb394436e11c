"""``jackknife brake-dyno`` and ``jackknife stop``: the brake system's user-facing experiments.

* ``brake-dyno`` — the dynamometer experiment of spec §4–5 on one brake: a step in chamber command
  pressure at t = 0 (released at ``--release-at``), the chamber's first-order response (Table 3.2),
  the torque fit with its application-speed latch and hysteresis, and a drum of a given inertia
  slowing under that torque.
* ``stop`` — a straight-line stop of the whole rig (:func:`sim_nodes.brakes.straight_stop.simulate_stop`).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from jackknife_ros.cli import CommandError, add_json_flag
from jackknife_ros.vehicle.params import GRAVITY, ConfigError, load_vehicle

#: Brake name -> (fit in brakes.yaml, chamber in brakes.yaml, default play width ft·lb, axle index).
#: The disc is the ECBS tractor brake: drive chamber, Table 3.1 ECBS width.
DYNO_BRAKES = {
    'steer_drum': ('steer_drum', 'steer', 416.7, 0),
    'drive_drum': ('drive_drum', 'drive', 416.7, 1),
    'trailer_drum': ('trailer_drum', 'trailer', 416.7, 3),
    'disc': ('disc', 'drive', 83.3, 1),
}
TARGET_PSI = 60.0


def _positive(name: str, v: float, allow_zero: bool = False) -> float:
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise CommandError(f'{name} must be a {"non-negative" if allow_zero else "positive"} '
                           f'finite number, got {v}')
    return v


def dyno_inertia(axle: int, vehicle: str = 'half_gvw') -> float:
    """Equivalent drum inertia (kg·m²) of one brake: the share of its axle's static load at the
    rolling radius, ``(Fz_axle/2/g)·r²`` (**assumption**, the usual inertia-dynamometer rule)."""
    p = load_vehicle(vehicle)
    return p.static_axle_loads[axle] / 2.0 / GRAVITY * p.tires.rolling_radius ** 2


def brake_dyno(brake: str, command_psi: float, speed_mph: float, release_at: float | None = None,
               hysteresis_ftlb: float | None = None, duration: float | None = None,
               inertia: float | None = None, dt: float = 1e-3, series: bool = False,
               plot: str | None = None) -> dict[str, Any]:
    """Run the dynamometer experiment; returns the JSON-able report (US units, as the source)."""
    from jackknife_ros.common.paths import config_dir
    from sim_nodes.brakes.pneumatics import ChamberBank, ChamberParams
    from sim_nodes.brakes.config import load_brake_config, read_brakes_file
    from sim_nodes.brakes.torque import MPS_PER_MPH, NM_PER_FTLB, PA_PER_PSI, BrakeTorqueBank, BrakeTorqueFit

    if brake not in DYNO_BRAKES:
        raise CommandError(f'unknown brake {brake!r} (choose from {", ".join(DYNO_BRAKES)})')
    _positive('--command-psi', command_psi, allow_zero=True)
    _positive('--speed-mph', speed_mph, allow_zero=True)
    fit_name, chamber_name, default_w, axle = DYNO_BRAKES[brake]
    w_ftlb = default_w if hysteresis_ftlb is None else _positive('--hysteresis-ftlb', hysteresis_ftlb,
                                                                  allow_zero=True)
    if release_at is not None:
        _positive('--release-at', release_at, allow_zero=True)
    if duration is None:
        duration = max(2.0, (release_at or 0.0) + 1.0)
    _positive('--duration', duration)
    try:
        cfg = load_brake_config('air_drum')
        raw = read_brakes_file(config_dir() / 'brakes.yaml')
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    limits = cfg.limits
    table = np.array(raw['brake_fits'][fit_name], dtype=float)
    fit = BrakeTorqueFit(fit_name, table)
    ch = raw['chambers'][chamber_name]
    chamber = ChamberBank([ChamberParams(ch['tau_filling_s'], ch['tau_rising_s'], ch['tau_falling_s'])],
                          limits.pushout, dt)
    bank = BrakeTorqueBank(fit.coeffs_si[None], w_ftlb * NM_PER_FTLB, limits, speed_scale=1.0)
    J = dyno_inertia(axle) if inertia is None else _positive('--inertia-kgm2', inertia)
    r = load_vehicle('half_gvw').tires.rolling_radius
    omega = speed_mph * MPS_PER_MPH / r
    n = int(round(duration / dt))
    t_hist = np.empty(n + 1)
    cmd_hist, pc_hist, tq_hist, v_hist = (np.empty(n + 1) for _ in range(4))
    t_hist[0], cmd_hist[0], pc_hist[0], tq_hist[0], v_hist[0] = 0.0, 0.0, 0.0, 0.0, speed_mph
    target = np.empty(1)
    for k in range(n):
        t = k * dt
        cmd = 0.0 if (release_at is not None and t >= release_at) else command_psi * PA_PER_PSI
        target[0] = cmd
        pc = chamber.step(target)
        tq = float(bank.step(pc, np.array([omega * r]))[0])
        # The drum slows under the brake torque and stops there (the brake then holds it).
        omega = max(omega - dt * tq / J, 0.0)
        t_hist[k + 1], cmd_hist[k + 1], pc_hist[k + 1] = t + dt, cmd / PA_PER_PSI, pc[0] / PA_PER_PSI
        tq_hist[k + 1], v_hist[k + 1] = tq / NM_PER_FTLB, omega * r / MPS_PER_MPH
    reached = np.flatnonzero(pc_hist >= TARGET_PSI)
    out: dict[str, Any] = {
        'brake': brake, 'command_psi': command_psi, 'speed_mph': speed_mph,
        'release_at_s': release_at, 'hysteresis_ftlb': w_ftlb, 'inertia_kgm2': J,
        'chamber': chamber_name, 'duration_s': duration, 'dt_s': dt,
        'time_to_60psi_s': float(t_hist[reached[0]]) if reached.size else None,
        'peak_torque_ftlb': float(tq_hist.max()), 'peak_torque_nm': float(tq_hist.max() * NM_PER_FTLB),
        'final_torque_ftlb': float(tq_hist[-1]), 'final_torque_nm': float(tq_hist[-1] * NM_PER_FTLB),
        'peak_chamber_psi': float(pc_hist.max()), 'final_speed_mph': float(v_hist[-1]),
        'application_speed_mph': float(bank.application_speed[0] / MPS_PER_MPH),
    }
    if series:
        out['series'] = {'t_s': t_hist, 'command_psi': cmd_hist, 'chamber_psi': pc_hist,
                         'torque_ftlb': tq_hist, 'speed_mph': v_hist}
    if plot:
        out['plot'] = _dyno_plot(plot, t_hist, cmd_hist, pc_hist, tq_hist, v_hist, brake)
    return out


def _dyno_plot(path: str, t, cmd, pc, tq, v, brake: str) -> str:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    a1.plot(t, cmd, label='command')
    a1.plot(t, pc, label='chamber')
    a1.set_ylabel('pressure, psi')
    a1.legend()
    a1.set_title(f'brake dynamometer: {brake}')
    a2.plot(t, tq, color='C3', label='torque')
    a2.set_ylabel('torque, ft·lb')
    a2.set_xlabel('time, s')
    a3 = a2.twinx()
    a3.plot(t, v, color='C2', ls='--', label='drum speed')
    a3.set_ylabel('speed, mph')
    fig.tight_layout()
    try:
        fig.savefig(path)
    except OSError as exc:
        raise CommandError(f'cannot write plot {path}: {exc}') from None
    finally:
        plt.close(fig)
    return str(Path(path))


def stop_report(vehicle: str, brakes: str, abs_mode: str, mu: float, speed_kph: float,
                series: bool = False) -> dict[str, Any]:
    """Straight-line stop of the rig; see :func:`sim_nodes.brakes.straight_stop.simulate_stop`."""
    from sim_nodes.brakes.straight_stop import simulate_stop
    from sim_nodes.brakes.config import load_brake_config

    _positive('--mu', mu)
    _positive('--speed-kph', speed_kph)
    try:
        p = load_vehicle(vehicle)
        b = load_brake_config(brakes)
        r = simulate_stop(p, b, abs_mode, abs_mode, mu=mu, speed=speed_kph / 3.6, record=series)
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    out = r.to_dict(series=series)
    out['speed_kph'] = speed_kph
    return out


def register(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser('brake-dyno', help='dynamometer experiment on one brake (spec §4–5)',
                       description='Step in chamber command pressure at t = 0 (release at --release-at), '
                                   'chamber dynamics, brake torque with latch and hysteresis, drum slowing '
                                   'with a given inertia.')
    d.add_argument('--brake', choices=tuple(DYNO_BRAKES), required=True)
    d.add_argument('--command-psi', type=float, required=True, help='chamber command pressure, psi')
    d.add_argument('--speed-mph', type=float, required=True, help='drum surface speed at t = 0, mph')
    d.add_argument('--release-at', type=float, default=None, help='release time, s')
    d.add_argument('--hysteresis-ftlb', type=float, default=None,
                   help='play width, ft·lb (default: Table 3.1 for the brake)')
    d.add_argument('--duration', type=float, default=None, help='run time, s (default max(2, release + 1))')
    d.add_argument('--inertia-kgm2', type=float, default=None,
                   help='drum inertia (default: half the static axle load at the rolling radius)')
    d.add_argument('--plot', default=None, help='write a PNG of command, chamber pressure and torque')
    d.add_argument('--series', action='store_true', help='include the time series in the result')
    add_json_flag(d)
    d.set_defaults(func=lambda a: brake_dyno(a.brake, a.command_psi, a.speed_mph, a.release_at,
                                             a.hysteresis_ftlb, a.duration, a.inertia_kgm2,
                                             series=a.series, plot=a.plot))

    s = sub.add_parser('stop', help='straight-line stop of the rig with air brakes and ABS',
                       description='Straight-line stop on a uniform surface (full treadle, 100 psi in '
                                   '0.3 s): stopping distance, time, deceleration, slip per axle, locks.')
    s.add_argument('--vehicle', default='half_gvw', help='vehicle YAML path, or half_gvw / empty')
    s.add_argument('--brakes', default='air_drum', help='air_drum | ecbs_disc (or a brakes YAML path)')
    s.add_argument('--abs', choices=('on', 'slow', 'off'), default='on', help='mode of both ECUs')
    s.add_argument('--mu', type=float, required=True, help='road friction coefficient')
    s.add_argument('--speed-kph', type=float, required=True, help='initial speed, km/h')
    s.add_argument('--series', action='store_true', help='include the time series in the result')
    add_json_flag(s)
    s.set_defaults(func=lambda a: stop_report(a.vehicle, a.brakes, a.abs, a.mu, a.speed_kph, a.series))
