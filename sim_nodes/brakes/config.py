"""Brake system configuration: ``config/brakes.yaml`` declared once (:class:`BrakesFile`), read,
validated and turned into the SI objects of one selectable configuration (:class:`BrakeConfig`,
e.g. ``air_drum`` or ``ecbs_disc``).

The file's layout is its schema: the pressure regions (:class:`~sim_nodes.brakes.torque.PressureLimits`),
the torque fits by name, the treadle (:class:`~sim_nodes.brakes.pneumatics.TreadleTimes`), the
chambers by name (:class:`~sim_nodes.brakes.pneumatics.ChamberParams`), the configurations by name
(:class:`BrakeSetup`: which fit and chamber at each axle position, play widths, delays), both ABS
ECUs (:class:`~sim_nodes.brakes.abs_controller.AbsTuning`, ``abs.tractor``: 4s/4m sensing L1 R1 L2 R2;
``abs.trailer``: 2s/2m sensing L4 R4) and the tire curve the ECUs' slip
thresholds are drawn from (:class:`~sim_nodes.plant.longitudinal_tire.CurveTargets`). Every
error names the file, the key and the problem (:class:`~jackknife_ros.common.config.ConfigError`);
the README's table is generated from the same declarations.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.common.config import (
    FILE_KEY,
    Config,
    ConfigError,
    entries,
    read_config_yaml,
    required,
    section,
    setting,
)
from jackknife_ros.common.paths import config_dir
from sim_nodes.brakes.abs_controller import TRACTOR_4S4M, TRAILER_2S2M, AbsParams, AbsTopology, AbsTuning
from sim_nodes.brakes.pneumatics import HUB_POSITION, POSITIONS, ChamberParams, TreadleTimes
from sim_nodes.brakes.torque import (
    MPS_PER_MPH,
    NM_PER_FTLB,
    PA_PER_PSI,
    BrakeTorqueFit,
    PressureLimits,
    static_brake_torque,
)
from sim_nodes.plant.longitudinal_tire import CurveTargets, LongitudinalCurve, slip_at_force_fraction

CONFIG_FILE = 'brakes.yaml'
_UNIT_OF_POSITION = {'steer': 'tractor', 'drive': 'tractor', 'trailer': 'trailer'}
_UNITS = ('tractor', 'trailer')
#: The hubs each ECU senses and the modulators it drives.
TOPOLOGY = {'tractor': TRACTOR_4S4M, 'trailer': TRAILER_2S2M}


@dataclass(frozen=True, kw_only=True)
class BrakeSetup(Config):
    """One selectable configuration: ``configurations.<name>`` of the file."""

    description: str = setting('', '', 'what the configuration is, in one line')
    tractor_control: str = required('', "pneumatic: treadle lag and transport delays on the tractor; ecbs: "
                                    'neither (the trailer stays pneumatic)', kind='str', choices=('pneumatic', 'ecbs'))
    brakes: dict[str, str] = entries(required('', 'torque fit (a name in brake_fits)', kind='str'),
                                     label='position', names=POSITIONS)
    chambers: dict[str, str] = entries(required('', 'chamber dynamics (a name in chambers)', kind='str'),
                                       label='position', names=POSITIONS)
    hysteresis: dict[str, float] = entries(required('ft·lb', 'play width of the torque (Table 3.1)', ge=0,
                                                    scale=NM_PER_FTLB),
                                           key='hysteresis_ft_lb', label='unit', names=_UNITS)
    transport_delay: dict[str, float] = entries(required('s', 'treadle valve → modulator transport delay', ge=0),
                                                key='transport_delay_s', label='position', names=POSITIONS)


@dataclass(frozen=True, kw_only=True)
class BrakesFile(Config):
    """Everything a brakes file declares (:func:`load_brake_config` picks one configuration)."""

    pressure: PressureLimits = section(PressureLimits, 'pressure', 'pressure regions of the torque fits')
    brake_fits: dict[str, tuple[tuple[float, ...], ...]] = entries(
        required('ft·lb, psi, mph', 'Tb = C2·Pc² + C1·Pc + C0, Ci = ci2·V² + ci1·V + ci0: rows C2, C1, C0; '
                 'columns V², V, 1', kind='matrix', shape=(3, 3)), label='fit')
    treadle: TreadleTimes = section(TreadleTimes, 'treadle', 'control line at the treadle valve')
    chambers: dict[str, ChamberParams] = entries(ChamberParams, label='chamber')
    configurations: dict[str, BrakeSetup] = entries(BrakeSetup, label='name')
    ecus: dict[str, AbsTuning] = entries(AbsTuning, key='abs', label='ECU', names=tuple(TOPOLOGY))
    longitudinal_tire: CurveTargets = section(CurveTargets, 'longitudinal_tire', 'tire curve of the thresholds')
    source: str = '<memory>'

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        for unit, topology in TOPOLOGY.items():
            tuning = self.ecus[unit]
            positions = sorted(set(topology.channel_position))
            for which in ('hold_force_fraction', 'dump_force_fraction'):
                if sorted(getattr(tuning, which)) != positions:
                    yield f'abs.{unit}.{which}', f'needs exactly the positions {", ".join(positions)}'
            n = len(topology.sensed_hubs)
            if len(tuning.sensor_spn) != n:
                yield (f'abs.{unit}.sensor_spn',
                       f'must be a list of {n} SPNs (one per sensed wheel), got {len(tuning.sensor_spn)}')
        for name, conf in self.configurations.items():
            for which, what, table in (('brakes', 'brake fit', self.brake_fits),
                                       ('chambers', 'chamber', self.chambers)):
                for p, ref in getattr(conf, which).items():
                    if ref not in table:
                        yield (f'configurations.{name}.{which}.{p}',
                               f'unknown {what} {ref!r} (defined: {", ".join(sorted(table))})')

    def configuration(self, name: str) -> BrakeConfig:
        """Configuration ``name`` in SI, ready for :class:`~sim_nodes.brakes.system.BrakeSystem`."""
        if name not in self.configurations:
            raise ConfigError(self.source, 'configurations', f'no configuration {name!r} '
                                                             f'(available: {", ".join(sorted(self.configurations))})')
        conf = self.configurations[name]
        curve = self.longitudinal_tire.curve()
        chambers = {p: self.chambers[conf.chambers[p]] for p in POSITIONS}
        fits = {p: BrakeTorqueFit(conf.brakes[p], np.array(self.brake_fits[conf.brakes[p]]), source=self.source)
                for p in POSITIONS}
        return BrakeConfig(
            name=name, description=conf.description, source=self.source, limits=self.pressure, fits=fits,
            hysteresis_width=dict(conf.hysteresis), treadle_tau_rising=self.treadle.tau_rising,
            treadle_tau_falling=self.treadle.tau_falling, chambers=chambers,
            transport_delay=dict(conf.transport_delay), tractor_control=conf.tractor_control,
            abs_tractor=abs_params(self.ecus['tractor'], 'tractor', TOPOLOGY['tractor'], curve, chambers),
            abs_trailer=abs_params(self.ecus['trailer'], 'trailer', TOPOLOGY['trailer'], curve, chambers),
            tire_curve=curve)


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


#: Where the observer's brake-risk torques are read off the fits: full treadle (spec §9) at 40 mph.
BRAKE_RISK_PRESSURE = 100.0 * PA_PER_PSI
BRAKE_RISK_SPEED = 40.0 * MPS_PER_MPH


def brake_risk_settings(brakes: BrakeConfig) -> dict[str, Any]:
    """The observer's brake-risk settings for these brakes (fields of
    :class:`jackknife_ros.observer.brake_risk.BrakeRiskConfig`): the torque per axle (two brakes)
    of each position's fit at full treadle and 40 mph, the treadle → modulator delays and the
    push-out fraction. ``config/observer.yaml`` ships the air-drum values; an ECBS tractor with
    disc brakes puts 35.6 instead of 19.2 kN·m on its steer axle and applies its axles without the
    pneumatic delay, so the axles lock in another order."""
    torque = tuple(float(2.0 * static_brake_torque(BRAKE_RISK_PRESSURE, BRAKE_RISK_SPEED, brakes.fits[pos],
                                                   brakes.limits)) for pos in POSITIONS)
    return {'axle_torque_full': torque,
            'valve_delay': tuple(float(brakes.transport_delay[pos]) for pos in POSITIONS),
            'pushout_fraction': float(brakes.limits.pushout / brakes.limits.reservoir)}


def observer_config_for_brakes(config: Any, brakes: str | BrakeConfig) -> Any:
    """``config`` (an :class:`~jackknife_ros.observer.config.ObserverConfig`) with its brake-risk
    prediction set for ``brakes`` (a configuration name or object): how the simulator's harnesses
    set up the observer of each scenario's rig, as an installer would for the brakes fitted."""
    bc = brakes if isinstance(brakes, BrakeConfig) else load_brake_config(brakes)
    return replace(config, brake_risk=replace(config.brake_risk, **brake_risk_settings(bc)))


def abs_params(tuning: AbsTuning, name: str, topology: AbsTopology, curve: LongitudinalCurve,
               chambers: Mapping[str, ChamberParams]) -> AbsParams:
    """The ECU ``name`` of ``tuning``: its slip thresholds where the force on the rising side of
    ``curve`` reaches the tuning's fractions of the peak, and the time constants of the chambers
    it modulates (they set its valve timing)."""
    positions = sorted(set(topology.channel_position))
    return AbsParams(
        **{f.name: getattr(tuning, f.name) for f in fields(AbsTuning)}, name=name, topology=topology,
        hold_slip={q: slip_at_force_fraction(tuning.hold_force_fraction[q], curve) for q in positions},
        dump_slip={q: slip_at_force_fraction(tuning.dump_force_fraction[q], curve) for q in positions},
        chamber_tau={q: (chambers[q].tau_rising, chambers[q].tau_falling) for q in positions})


def parse_brakes_file(data: Any, src: str) -> BrakesFile:
    """Validate the mapping read from a brakes file (:class:`ConfigError` naming ``src`` and the key)."""
    return BrakesFile.from_mapping(data, src)


def parse_brake_config(data: Any, src: str, configuration: str) -> BrakeConfig:
    """Validate the mapping read from a brakes file and build configuration ``configuration``."""
    return parse_brakes_file(data, src).configuration(configuration)


def read_brakes_file(path: str | Path) -> BrakesFile:
    """A brakes file read and validated; a read, parse or value failure is a :class:`ConfigError`."""
    return parse_brakes_file(read_config_yaml(path), str(path))


#: Configurations built, by (file, its text, configuration asked for): a study builds hundreds of
#: brake systems from the same few (the configuration is frozen, so one object serves them all).
_LOADED: dict[tuple[str, str, str | None], BrakeConfig] = {}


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
            raise ConfigError(str(path), FILE_KEY, 'no such file')
    else:
        path = config_dir() / CONFIG_FILE
        if configuration is not None and configuration != str(name_or_path):
            raise ConfigError(str(path), 'configurations', f'give a name or a file with a configuration, '
                                                           f'not both ({name_or_path!r}, {configuration!r})')
        configuration = str(name_or_path)
    try:
        key = (str(path.resolve()), path.read_text(encoding='utf-8'), configuration)
    except (OSError, UnicodeDecodeError):
        key = None                      # read_brakes_file reports it
    if key in _LOADED:
        return _LOADED[key]
    brakes = read_brakes_file(path)
    if configuration is None:
        if len(brakes.configurations) != 1:
            raise ConfigError(str(path), 'configurations', f'choose one configuration (available: '
                                                           f'{", ".join(sorted(brakes.configurations))})')
        configuration = next(iter(brakes.configurations))
    config = brakes.configuration(configuration)
    if key is not None:
        if len(_LOADED) >= 64:
            _LOADED.clear()
        _LOADED[key] = config
    return config



def brake_configuration_names() -> list[str]:
    """Configuration names defined in the package's ``config/brakes.yaml``."""
    return sorted(read_brakes_file(config_dir() / CONFIG_FILE).configurations)
