"""Brake system configuration: ``config/brakes.yaml`` read, validated and turned into SI dataclasses.

One selectable configuration (:class:`BrakeConfig`, e.g. ``air_drum`` or ``ecbs_disc``) holds the
torque fits per axle position, pneumatic time constants and delays, play widths and the tuning of
both ABS ECUs (:class:`~sim_nodes.brakes.abs_controller.AbsParams`). Every error names the file, the
key and the problem (:class:`~jackknife_ros.common.config.ConfigError`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from jackknife_ros.common.config import ConfigError, check_keys, mapping, number, read_config_yaml
from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import GRAVITY
from sim_nodes.brakes.abs_controller import TRACTOR_4S4M, TRAILER_2S2M, AbsParams
from sim_nodes.brakes.pneumatics import HUB_POSITION, POSITIONS, ChamberParams
from sim_nodes.brakes.torque import MPS_PER_MPH, NM_PER_FTLB, PA_PER_PSI, BrakeTorqueFit, PressureLimits
from sim_nodes.plant.longitudinal_tire import LongitudinalCurve, slip_at_force_fraction

CONFIG_FILE = 'brakes.yaml'
_UNIT_OF_POSITION = {'steer': 'tractor', 'drive': 'tractor', 'trailer': 'trailer'}


@dataclass(frozen=True)
class BrakeConfig:
    """One selectable brake configuration, SI throughout (Pa, s, N·m, m/s)."""

    name: str
    description: str
    source: str
    limits: PressureLimits
    fits: dict[str, BrakeTorqueFit]          # per position: steer, drive, trailer
    hysteresis_width: dict[str, float]       # per unit: tractor, trailer; N·m
    treadle_tau_rising: float
    treadle_tau_falling: float
    chambers: dict[str, ChamberParams]       # per position
    transport_delay: dict[str, float]        # per position, s
    tractor_control: str                     # 'pneumatic' | 'ecbs'
    abs_tractor: AbsParams
    abs_trailer: AbsParams
    tire_curve: LongitudinalCurve            # the tire the ECUs' slip thresholds are drawn from

    def hub_coefficients(self) -> np.ndarray:
        """(10, 3, 3) SI torque-fit coefficients, hub order L1 … R5."""
        return np.stack([self.fits[p].coeffs_si for p in HUB_POSITION])

    def hub_hysteresis(self) -> np.ndarray:
        """(10,) play widths, N·m."""
        return np.array([self.hysteresis_width[_UNIT_OF_POSITION[p]] for p in HUB_POSITION])


def _abs_params(src: str, key: str, data: Any, name: str, topology, curve: LongitudinalCurve,
                chambers: Mapping[str, ChamberParams]) -> AbsParams:
    d = mapping(src, key, data)
    positions = sorted(set(topology.channel_position))
    required = {'source_address', 'control_period_s', 'computation_lag_periods', 'hold_force_fraction',
                'dump_force_fraction', 'slow_threshold_factor', 'accel_k1', 'accel_k2_rad_s2',
                'reapply_build_s', 'reapply_hold_s', 'cycle_exit_s', 'min_speed_kph', 'reference',
                'sensor', 'sensor_spn'}
    check_keys(src, f'{key}.', d, required, required)
    ref = mapping(src, f'{key}.reference', d['reference'])
    ref_keys = {'decel_min_g', 'decel_max_g', 'decel_offset_g', 'decel_offset_idle_g', 'decel_window_s',
                'release_pressure_fraction', 'top_window_s', 'decel_rise_g_per_s'}
    check_keys(src, f'{key}.reference.', ref, ref_keys, ref_keys)
    sen = mapping(src, f'{key}.sensor', d['sensor'])
    check_keys(src, f'{key}.sensor.', sen, {'max_speed_kph', 'max_rate_g'}, {'max_speed_kph', 'max_rate_g'})

    def per_position(which: str) -> dict[str, float]:
        m = mapping(src, f'{key}.{which}', d[which])
        check_keys(src, f'{key}.{which}.', m, set(positions), set(positions))
        return {p: number(src, f'{key}.{which}.{p}', m[p], gt=0) for p in positions}

    # Slip thresholds from the tire curve: where the force on its rising side reaches these
    # fractions of the peak.
    hold, dump = {}, {}
    fractions = per_position('hold_force_fraction'), per_position('dump_force_fraction')
    for q in positions:
        for which, table, out in (('hold', fractions[0], hold), ('dump', fractions[1], dump)):
            f = table[q]
            if not f <= 1:
                raise ConfigError(src, f'{key}.{which}_force_fraction.{q}', f'must not exceed 1 (the peak), got {f:g}')
            out[q] = slip_at_force_fraction(f, curve)
        if not hold[q] < dump[q]:
            raise ConfigError(src, f'{key}.hold_force_fraction.{q}',
                              f'must be below dump_force_fraction.{q} ({fractions[0][q]:g} ≥ {fractions[1][q]:g})')

    def spns(which: str, n: int) -> tuple[int, ...]:
        v = d[which]
        if (not isinstance(v, list) or len(v) != n
                or not all(isinstance(x, int) and not isinstance(x, bool) and 0 < x < 2 ** 19 for x in v)):
            raise ConfigError(src, f'{key}.{which}', f'must be a list of {n} SPNs (integers below 2^19)')
        return tuple(v)

    lag = d['computation_lag_periods']
    if not isinstance(lag, int) or isinstance(lag, bool) or lag < 0:
        raise ConfigError(src, f'{key}.computation_lag_periods', f'must be a non-negative integer, got {lag!r}')
    sa = d['source_address']
    if not isinstance(sa, int) or isinstance(sa, bool) or not 0 <= sa <= 253:
        raise ConfigError(src, f'{key}.source_address', f'must be an integer 0..253, got {sa!r}')
    g = GRAVITY
    dmin = number(src, f'{key}.reference.decel_min_g', ref['decel_min_g'], gt=0) * g
    dmax = number(src, f'{key}.reference.decel_max_g', ref['decel_max_g'], gt=0) * g
    if dmin > dmax:
        raise ConfigError(src, f'{key}.reference.decel_min_g', 'must not exceed decel_max_g')
    period = number(src, f'{key}.control_period_s', d['control_period_s'], gt=0)
    # The ECU knows the chambers it modulates (their time constants set its valve timing).
    chamber_tau = {q: (chambers[q].tau_rising, chambers[q].tau_falling) for q in positions}
    return AbsParams(
        name=name, topology=topology, source_address=sa, control_period=period,
        computation_lag_periods=lag, hold_slip=hold, dump_slip=dump,
        slow_threshold_factor=number(src, f'{key}.slow_threshold_factor', d['slow_threshold_factor'], gt=0),
        accel_k1=number(src, f'{key}.accel_k1', d['accel_k1'], ge=0),
        accel_k2=number(src, f'{key}.accel_k2_rad_s2', d['accel_k2_rad_s2'], ge=0),
        reapply_build=number(src, f'{key}.reapply_build_s', d['reapply_build_s'], gt=0),
        reapply_hold=number(src, f'{key}.reapply_hold_s', d['reapply_hold_s'], ge=0),
        cycle_exit=number(src, f'{key}.cycle_exit_s', d['cycle_exit_s'], gt=0),
        min_speed=number(src, f'{key}.min_speed_kph', d['min_speed_kph'], ge=0) / 3.6,
        ref_decel_min=dmin, ref_decel_max=dmax,
        ref_decel_offset=number(src, f'{key}.reference.decel_offset_g', ref['decel_offset_g'],
                              ge=0) * g,
        ref_decel_window=number(src, f'{key}.reference.decel_window_s', ref['decel_window_s'], gt=0),
        ref_decel_offset_idle=number(src, f'{key}.reference.decel_offset_idle_g', ref['decel_offset_idle_g'],
                                      ge=0) * g,
        ref_release=number(src, f'{key}.reference.release_pressure_fraction', ref['release_pressure_fraction'], gt=0),
        ref_top_window=number(src, f'{key}.reference.top_window_s', ref['top_window_s'], gt=0),
        chamber_tau=chamber_tau,
        ref_decel_rise=number(src, f'{key}.reference.decel_rise_g_per_s', ref['decel_rise_g_per_s'], gt=0) * g,
        sensor_max_speed=number(src, f'{key}.sensor.max_speed_kph', sen['max_speed_kph'], gt=0) / 3.6,
        sensor_max_rate=number(src, f'{key}.sensor.max_rate_g', sen['max_rate_g'], gt=0) * g,
        sensor_spn=spns('sensor_spn', len(topology.sensed_hubs)),
    )


def _tire_curve(src: str, section: Any) -> LongitudinalCurve:
    sec = mapping(src, 'longitudinal_tire', section)
    keys = {'peak_slip', 'sliding_ratio', 'slip_stiffness'}
    check_keys(src, 'longitudinal_tire.', sec, keys, keys)
    try:
        return LongitudinalCurve.from_targets(**{k: number(src, f'longitudinal_tire.{k}', sec[k], gt=0) for k in keys})
    except ValueError as exc:
        raise ConfigError(src, 'longitudinal_tire', str(exc)) from None


_TOP = {'pressure', 'brake_fits', 'treadle', 'chambers', 'configurations', 'abs', 'longitudinal_tire'}


def parse_brake_config(data: Any, src: str, configuration: str) -> BrakeConfig:
    """Validate the mapping read from a brakes file and build configuration ``configuration``."""
    data = mapping(src, '<root>', data)
    check_keys(src, '', data, _TOP, _TOP)
    curve = _tire_curve(src, data['longitudinal_tire'])
    pr = mapping(src, 'pressure', data['pressure'])
    pkeys = {'pushout_psi', 'linear_limit_psi', 'reservoir_psi', 'fit_speed_range_mph'}
    check_keys(src, 'pressure.', pr, pkeys, pkeys)
    ppo = number(src, 'pressure.pushout_psi', pr['pushout_psi'], ge=0)
    p0 = number(src, 'pressure.linear_limit_psi', pr['linear_limit_psi'], gt=0)
    pres = number(src, 'pressure.reservoir_psi', pr['reservoir_psi'], gt=0)
    if not ppo < p0 < pres:
        raise ConfigError(src, 'pressure', f'need pushout < linear_limit < reservoir, got '
                                           f'{ppo:g}, {p0:g}, {pres:g} psi')
    vr = pr['fit_speed_range_mph']
    if not isinstance(vr, list) or len(vr) != 2:
        raise ConfigError(src, 'pressure.fit_speed_range_mph', 'must be [min, max]')
    vmin, vmax = (number(src, 'pressure.fit_speed_range_mph', x, gt=0) for x in vr)
    if not vmin < vmax:
        raise ConfigError(src, 'pressure.fit_speed_range_mph', f'min must be below max, got {vr}')
    limits = PressureLimits(ppo * PA_PER_PSI, p0 * PA_PER_PSI, pres * PA_PER_PSI,
                            vmin * MPS_PER_MPH, vmax * MPS_PER_MPH)

    fits_raw = mapping(src, 'brake_fits', data['brake_fits'])
    fits: dict[str, BrakeTorqueFit] = {}
    for bname, table in fits_raw.items():
        key = f'brake_fits.{bname}'
        if (not isinstance(table, list) or len(table) != 3
                or not all(isinstance(r, list) and len(r) == 3 for r in table)):
            raise ConfigError(src, key, 'must be 3 rows (C2, C1, C0) of 3 numbers (V^2, V, 1)')
        rows = [[number(src, f'{key}[{i}][{j}]', x) for j, x in enumerate(r)]
                for i, r in enumerate(table)]
        fits[bname] = BrakeTorqueFit(bname, np.array(rows), source=src)

    tr = mapping(src, 'treadle', data['treadle'])
    check_keys(src, 'treadle.', tr, {'tau_rising_s', 'tau_falling_s'}, {'tau_rising_s', 'tau_falling_s'})
    ch_raw = mapping(src, 'chambers', data['chambers'])
    chambers: dict[str, ChamberParams] = {}
    ckeys = {'tau_filling_s', 'tau_rising_s', 'tau_falling_s'}
    for cname, c in ch_raw.items():
        c = mapping(src, f'chambers.{cname}', c)
        check_keys(src, f'chambers.{cname}.', c, ckeys, ckeys)
        chambers[cname] = ChamberParams(*(number(src, f'chambers.{cname}.{k}', c[k], gt=0)
                                          for k in ('tau_filling_s', 'tau_rising_s', 'tau_falling_s')))

    confs = mapping(src, 'configurations', data['configurations'])
    if configuration not in confs:
        raise ConfigError(src, 'configurations', f'no configuration {configuration!r} '
                                                 f'(available: {", ".join(sorted(confs))})')
    ck = f'configurations.{configuration}'
    conf = mapping(src, ck, confs[configuration])
    ckeys = {'description', 'tractor_control', 'brakes', 'chambers', 'hysteresis_ft_lb',
             'transport_delay_s'}
    check_keys(src, f'{ck}.', conf, ckeys, ckeys - {'description'})
    control = conf['tractor_control']
    if control not in ('pneumatic', 'ecbs'):
        raise ConfigError(src, f'{ck}.tractor_control', f"must be 'pneumatic' or 'ecbs', got {control!r}")

    def per_position(which: str, table: Mapping[str, Any]) -> dict[str, Any]:
        m = mapping(src, f'{ck}.{which}', conf[which])
        check_keys(src, f'{ck}.{which}.', m, set(POSITIONS), set(POSITIONS))
        out = {}
        for p in POSITIONS:
            if m[p] not in table:
                raise ConfigError(src, f'{ck}.{which}.{p}', f'unknown {which[:-1] if which.endswith("s") else which} '
                                                            f'{m[p]!r} (defined: {", ".join(sorted(table))})')
            out[p] = table[m[p]]
        return out

    pos_fits = per_position('brakes', fits)
    pos_chambers = per_position('chambers', chambers)
    hy = mapping(src, f'{ck}.hysteresis_ft_lb', conf['hysteresis_ft_lb'])
    check_keys(src, f'{ck}.hysteresis_ft_lb.', hy, {'tractor', 'trailer'}, {'tractor', 'trailer'})
    hysteresis = {u: number(src, f'{ck}.hysteresis_ft_lb.{u}', hy[u], ge=0) * NM_PER_FTLB
                  for u in ('tractor', 'trailer')}
    de = mapping(src, f'{ck}.transport_delay_s', conf['transport_delay_s'])
    check_keys(src, f'{ck}.transport_delay_s.', de, set(POSITIONS), set(POSITIONS))
    delays = {p: number(src, f'{ck}.transport_delay_s.{p}', de[p], ge=0) for p in POSITIONS}

    ab = mapping(src, 'abs', data['abs'])
    check_keys(src, 'abs.', ab, {'tractor', 'trailer'}, {'tractor', 'trailer'})
    description = conf.get('description', '')
    if not isinstance(description, str):
        raise ConfigError(src, f'{ck}.description', 'must be a string')
    return BrakeConfig(
        name=configuration, description=description, source=src, limits=limits, fits=pos_fits,
        hysteresis_width=hysteresis,
        treadle_tau_rising=number(src, 'treadle.tau_rising_s', tr['tau_rising_s'], gt=0),
        treadle_tau_falling=number(src, 'treadle.tau_falling_s', tr['tau_falling_s'], gt=0),
        chambers=pos_chambers, transport_delay=delays, tractor_control=control,
        abs_tractor=_abs_params(src, 'abs.tractor', ab['tractor'], 'tractor', TRACTOR_4S4M, curve, pos_chambers),
        abs_trailer=_abs_params(src, 'abs.trailer', ab['trailer'], 'trailer', TRAILER_2S2M, curve, pos_chambers),
        tire_curve=curve,
    )


def read_brakes_file(path: str | Path) -> Any:
    """Parsed YAML of a brakes file; a read or parse failure is a :class:`ConfigError`."""
    return read_config_yaml(path)


def load_brake_config(name_or_path: str | Path, configuration: str | None = None) -> BrakeConfig:
    """Load a brake configuration.

    ``name_or_path``: a configuration name in the package's ``config/brakes.yaml``
    (``'air_drum'``, ``'ecbs_disc'``), or the path of a brakes file laid out like it. For a file,
    ``configuration`` selects the entry; it may be omitted when the file defines only one.
    """
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') or p.exists():
        path = p
        if not path.is_file():
            raise ConfigError(str(path), '<file>', 'no such file')
    else:
        path = config_dir() / CONFIG_FILE
        if configuration is not None and configuration != str(name_or_path):
            raise ConfigError(str(path), 'configurations', f'give a name or a file with a configuration, '
                                                           f'not both ({name_or_path!r}, {configuration!r})')
        configuration = str(name_or_path)
    data = read_brakes_file(path)
    if configuration is None:
        confs = data.get('configurations') if isinstance(data, Mapping) else None
        if isinstance(confs, Mapping) and len(confs) == 1:
            configuration = next(iter(confs))
        else:
            names = ', '.join(sorted(confs)) if isinstance(confs, Mapping) else 'none'
            raise ConfigError(str(path), 'configurations', f'choose one configuration (available: {names})')
    return parse_brake_config(data, str(path), configuration)


def brake_configuration_names() -> list[str]:
    """Configuration names defined in the package's ``config/brakes.yaml``."""
    data = read_brakes_file(config_dir() / CONFIG_FILE)
    return sorted(data.get('configurations', {}))
