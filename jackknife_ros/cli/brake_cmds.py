"""``jackknife brake-dyno`` and ``jackknife stop``: the brake system's user-facing experiments.

* ``brake-dyno`` — the dynamometer experiment of spec §4–5 on one brake: a step in chamber command
  pressure at t = 0 (released at ``--release-at``), the chamber's first-order response (Table 3.2),
  the torque fit with its application-speed latch and hysteresis, and a drum of a given inertia
  slowing under that torque.
* ``stop`` — a straight-line stop of the whole rig (:func:`sim_nodes.brakes.straight_stop.simulate_stop`).
* ``brake-report`` — the stop matrix of :mod:`sim_nodes.brakes.stop_table` written to
  ``docs/brakes.md`` with the slip-cycle figures of a dry and a wet stop.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from jackknife_ros.cli import CommandError, add_json_flag, number_arg, setting_arg
from jackknife_ros.common.config import ConfigError
from jackknife_ros.vehicle.params import GRAVITY, load_vehicle

#: Brake name -> (fit in brakes.yaml, chamber in brakes.yaml, the configuration and unit whose play
#: width is the default, axle index). The disc is the ECBS tractor brake: drive chamber, ECBS width.
DYNO_BRAKES = {
    'steer_drum': ('steer_drum', 'steer', 'air_drum', 'tractor', 0),
    'drive_drum': ('drive_drum', 'drive', 'air_drum', 'tractor', 1),
    'trailer_drum': ('trailer_drum', 'trailer', 'air_drum', 'trailer', 3),
    'disc': ('disc', 'drive', 'ecbs_disc', 'tractor', 1),
}
TARGET_PSI = 60.0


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
    from sim_nodes.brakes.config import CONFIG_FILE, read_brakes_file
    from sim_nodes.brakes.pneumatics import ChamberBank
    from sim_nodes.brakes.torque import MPS_PER_MPH, NM_PER_FTLB, PA_PER_PSI, BrakeTorqueBank, BrakeTorqueFit

    if brake not in DYNO_BRAKES:
        raise CommandError(f'unknown brake {brake!r} (choose from {", ".join(DYNO_BRAKES)})')
    fit_name, chamber_name, configuration, unit, axle = DYNO_BRAKES[brake]
    if duration is None:
        duration = max(2.0, (release_at or 0.0) + 1.0)
    try:
        brakes = read_brakes_file(config_dir() / CONFIG_FILE)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    w_ftlb = (brakes.configurations[configuration].hysteresis[unit] / NM_PER_FTLB if hysteresis_ftlb is None
              else hysteresis_ftlb)
    limits = brakes.pressure
    fit = BrakeTorqueFit(fit_name, np.array(brakes.brake_fits[fit_name]))
    chamber = ChamberBank([brakes.chambers[chamber_name]], limits.pushout, dt)
    bank = BrakeTorqueBank(fit.coeffs_si[None], w_ftlb * NM_PER_FTLB, limits, speed_scale=1.0)
    J = dyno_inertia(axle) if inertia is None else inertia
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
    from sim_nodes.brakes.config import load_brake_config
    from sim_nodes.brakes.straight_stop import simulate_stop

    try:
        p = load_vehicle(vehicle)
        b = load_brake_config(brakes)
        r = simulate_stop(p, b, abs_mode, abs_mode, mu=mu, speed=speed_kph / 3.6, record=series)
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    out = r.to_dict(series=series)
    out['speed_kph'] = speed_kph
    return out


#: The two slip-cycle figures of docs/brakes.md: file stem -> (vehicle, brakes, μ, mph).
SLIP_FIGURES = {'abs-slip-dry': ('empty', 'air_drum', 0.9, 60.0),
                'abs-slip-wet': ('empty', 'air_drum', 0.4, 30.0)}
#: Controlled axles of the figures: label, sensed hub, slaved hub (or None), channel, ECU.
_FIGURE_AXLES = (('steer (L1)', 0, None, 0, 'tractor'), ('drive (L2, slaved L3)', 2, 4, 2, 'tractor'),
                 ('trailer (L4, slaved L5)', 6, 8, 4, 'trailer'))


def brake_report(out: str, loads: list[str] | None = None, brakes: list[str] | None = None,
                 figures: bool = True) -> dict[str, Any]:
    """Run the stop matrix and write ``out/brakes.md`` (and ``out/figures/abs-slip-*.png``)."""
    from sim_nodes.brakes.config import load_brake_config
    from sim_nodes.brakes.stop_table import BRAKES, LOADS, matrix_markdown, stop_matrix

    out_dir = Path(out)
    try:
        vehicles = {n: load_vehicle(n) for n in (loads or LOADS)}
        configs = {n: load_brake_config(n) for n in (brakes or BRAKES)}
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    cells = stop_matrix(vehicles, configs)
    written = {}
    if figures:
        (out_dir / 'figures').mkdir(parents=True, exist_ok=True)
        for stem, (veh, brk, mu, mph) in SLIP_FIGURES.items():
            path = out_dir / 'figures' / f'{stem}.png'
            _slip_figure(str(path), load_vehicle(veh), load_brake_config(brk), mu, mph)
            written[stem] = str(path)
    peak = next(iter(configs.values())).tire_curve.peak_slip
    text = _REPORT_HEAD + matrix_markdown(cells, peak) + _REPORT_TAIL
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / 'brakes.md').write_text(text)
    written['brakes.md'] = str(out_dir / 'brakes.md')
    rows = [_json_safe(c.to_dict()) for c in cells]
    # The README's headline numbers are generated from this file (docs/gen_readme_results.py).
    (out_dir / 'brakes.json').write_text(json.dumps({'cells': rows}, indent=1, sort_keys=True) + '\n')
    written['brakes.json'] = str(out_dir / 'brakes.json')
    return {'cells': rows, 'written': written}


def _json_safe(x: Any) -> Any:
    """``x`` with every NaN as ``None`` (strict JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, float) and x != x:
        return None
    return x


def _slip_figure(path: str, vehicle, brakes, mu: float, mph: float) -> None:
    """Wheel slip against time per controlled axle, with the ECU's estimate and its thresholds."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from sim_nodes.brakes.straight_stop import simulate_stop
    from sim_nodes.brakes.torque import MPS_PER_MPH

    r = simulate_stop(vehicle, brakes, mu=mu, speed=mph * MPS_PER_MPH, record=True)
    s = r.series
    t = s['t']
    sensed = {0: 0, 2: 2, 6: 4}      # hub -> index into the ECUs' slip estimates (L1 R1 L2 R2 L4 R4)
    fig, axes = plt.subplots(len(_FIGURE_AXLES), 1, sharex=True, figsize=(8, 8))
    for ax, (label, hub, slave, channel, ecu) in zip(axes, _FIGURE_AXLES):
        params = brakes.abs_tractor if ecu == 'tractor' else brakes.abs_trailer
        position = 'steer' if hub == 0 else ('drive' if ecu == 'tractor' else 'trailer')
        ax.plot(t, -100 * s['slip'][:, hub], color='C0', label='slip (true)')
        if slave is not None:
            ax.plot(t, -100 * s['slip'][:, slave], color='C0', lw=0.7, alpha=0.6, label='slaved wheel')
        ax.plot(t, -100 * s['slip_estimate'][:, sensed[hub]], color='C1', ls='--', lw=0.8,
                label='ECU estimate')
        ax.axhline(100 * params.hold_slip[position], color='C2', lw=0.8, label='hold threshold')
        ax.axhline(100 * params.dump_slip[position], color='C3', lw=0.8, label='dump threshold')
        ax.axhline(100 * brakes.tire_curve.peak_slip, color='k', ls=':', lw=0.8, label='tire peak')
        mode = s['mode'][:, channel].astype(float)
        ax.fill_between(t, 0, 4, where=mode < 0, color='C3', alpha=0.25, step='post', label='dump')
        ax.fill_between(t, 0, 4, where=mode == 0, color='C2', alpha=0.25, step='post', label='hold')
        ax.set_ylim(0, 50)
        ax.set_ylabel(f'{label}\n|κ|, %')
    axes[0].legend(ncol=4, fontsize=7, loc='upper right')
    axes[0].set_title(f'{vehicle.name}, {brakes.name}, μ {mu:g} from {mph:g} mph: '
                      f'{r.stopping_distance_m:.1f} m')
    axes[-1].set_xlabel('time, s')
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise CommandError(f'cannot write figure {path}: {exc}') from None
    finally:
        plt.close(fig)


_REPORT_HEAD = """<!-- Generated by `jackknife brake-report --out docs`; do not edit by hand. -->
# Brakes and ABS: straight stops

Full-treadle straight stops (100 psi in 0.3 s) of the rig on a uniform surface
(`sim_nodes/brakes/straight_stop.py`), every load and brake system, ABS on (both ECUs) and off.
The model choices behind the numbers, each with its source, are in `config/brakes.yaml`; the
ECUs are described in `sim_nodes/brakes/abs_controller.py`.

* **Stopping distance** from the start of the treadle ramp; FMVSS 121 S5.3.1 limits for a truck
  tractor from 60 mph: 235 ft (71.6 m) lightly loaded, 250 ft (76.2 m) loaded.
* **MFDD**, mean fully developed deceleration (between 80 % and 10 % of the initial speed), and
  **ε = MFDD / (μ·g)**, the adhesion utilisation (UN ECE R13 Annex 13 asks ε ≥ 0.75 of an ABS).
  On the dry surface the rig's brakes, not the road, limit the deceleration (the steer drums are
  torque-limited at 60 mph), so ε there says little.
* **Longest lock**: the longest time any wheel spends at |κ| ≥ 95 % while its ECU controls it
  (ABS on: the ECU's reference speed above its 7 km/h cut-out; ABS off: vehicle above 7 km/h).
* **Reference above true**: the largest excess of each ECU's reference speed over the true speed,
  after the first 0.2 s of the stop, while the ECU controls (negative: it never got above it).

No load-dependent brake balance: every axle gets the treadle pressure whatever the load, as on US
air-braked rigs (`config/brakes.yaml`). The ECUs' slip thresholds come from the tire curve
(`longitudinal_tire`): steer hold/dump at 90 %/98 % of the peak force on its stable side, drive
80 %/90 % (its lateral force keeps the tractor from jackknifing), trailer 85 %/95 % (the slowest
exhaust, the widest play).

"""

_REPORT_TAIL = """
Slip cycles of a dry and a wet stop (true slip of the sensed and the slaved wheel, the ECU's
estimate, its hold and dump thresholds, the tire curve's peak, and the modulator commands):

![dry](figures/abs-slip-dry.png)

![wet](figures/abs-slip-wet.png)
"""


def register(sub: argparse._SubParsersAction) -> None:
    from sim_nodes.scenarios import RoadSpec, Scenario

    d = sub.add_parser('brake-dyno', help='dynamometer experiment on one brake (spec §4–5)',
                       description='Step in chamber command pressure at t = 0 (release at --release-at), '
                                   'chamber dynamics, brake torque with latch and hysteresis, drum slowing '
                                   'with a given inertia.')
    d.add_argument('--brake', choices=tuple(DYNO_BRAKES), required=True)
    d.add_argument('--command-psi', type=number_arg(ge=0, le=130, unit='psi'), required=True,
                   help='chamber command pressure, psi (0 … 130)')
    d.add_argument('--speed-mph', type=number_arg(ge=0, le=120, unit='mph'), required=True,
                   help='drum surface speed at t = 0, mph (0 … 120)')
    d.add_argument('--release-at', type=number_arg(ge=0, le=600, unit='s'), default=None, help='release time, s')
    d.add_argument('--hysteresis-ftlb', type=number_arg(ge=0, le=10000, unit='ft·lb'), default=None,
                   help='play width, ft·lb (default: Table 3.1 for the brake)')
    d.add_argument('--duration', type=number_arg(gt=0, le=600, unit='s'), default=None,
                   help='run time, s (default max(2, release + 1))')
    d.add_argument('--inertia-kgm2', type=number_arg(gt=0, le=1e5, unit='kg·m²'), default=None,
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
    s.add_argument('--vehicle', default='half_gvw', help='vehicle YAML path, or empty / half_gvw / gvw')
    s.add_argument('--brakes', default='air_drum', help='air_drum | ecbs_disc (or a brakes YAML path)')
    s.add_argument('--abs', choices=('on', 'slow', 'off'), default='on', help='mode of both ECUs')
    s.add_argument('--mu', type=setting_arg(RoadSpec.setting('mu')), required=True,
                   help='road friction coefficient (0 < μ ≤ 1.5)')
    s.add_argument('--speed-kph', type=setting_arg(Scenario.setting('speed')), required=True,
                   help='initial speed, km/h (0 < v ≤ 200)')
    s.add_argument('--series', action='store_true', help='include the time series in the result')
    add_json_flag(s)
    s.set_defaults(func=lambda a: stop_report(a.vehicle, a.brakes, a.abs, a.mu, a.speed_kph, a.series))

    b = sub.add_parser('brake-report', help='stop matrix and slip-cycle figures (docs/brakes.md)',
                       description='Straight stops of every load and brake system on dry, wet and snow, '
                                   'ABS on and off; writes OUT/brakes.md and OUT/figures/abs-slip-*.png.')
    b.add_argument('--out', default='docs', help='output directory (default docs)')
    b.add_argument('--vehicle', action='append', default=None,
                   help='restrict to this vehicle (repeatable; default empty, half_gvw, gvw)')
    b.add_argument('--brakes', action='append', default=None,
                   help='restrict to this brake system (repeatable; default air_drum, ecbs_disc)')
    b.add_argument('--no-figures', action='store_true', help='tables only')
    add_json_flag(b)
    b.set_defaults(func=lambda a: brake_report(a.out, a.vehicle, a.brakes, not a.no_figures))
