"""The air brake system of the rig: configuration, actuation (pneumatics + torque) and both ABS ECUs.

Composition (spec ``models.md`` §4–6), each part usable on its own:

* :class:`BrakeActuation` — treadle valve, transport delays, modulators, chambers and brake
  torque for the ten hubs. Input: the driver's reference pressure, the six modulator-channel
  commands (tractor L1, R1, L2+L3, R2+R3; trailer L4+L5, R4+R5) and the true hub speeds. This is
  what a brake node runs when the ABS commands arrive from elsewhere (over CAN).
* :class:`~sim_nodes.brakes.abs_controller.AbsController` — one per ECU (tractor 4s/4m, trailer 2s/2m).
* :class:`BrakeSystem` — both together, stepping the controllers on their own periods from the
  sensed wheel speeds; ``step(..., modulator_override=...)`` bypasses the controllers.

Torque returned is a magnitude (N·m, ≥ 0) per hub. The caller applies it opposing the hub's
rotation and must handle a stopped hub itself: at ``ω = 0`` the brake holds the wheel as long as
the other torques on it are smaller than the returned torque (stiction), which is what
:mod:`sim_nodes.brakes.straight_stop` does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from jackknife_ros.common.jit import njit
from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import (
    ConfigError,
    VehicleParams,
    _check_keys,
    _mapping,
    _number,
    read_config_yaml,
)
from jackknife_ros.can.intervention_receiver import InterventionReceiver
from sim_nodes.brakes.abs_controller import (
    ABS_MODES,
    TRACTOR_4S4M,
    TRAILER_2S2M,
    AbsController,
    AbsParams,
    FaultRecord,
)
from sim_nodes.brakes.arbitration import BrakeArbitration, make_arbitration
from sim_nodes.brakes.pneumatics import (
    HUB_POSITION,
    N_HUBS,
    POSITIONS,
    AirBrakePneumatics,
    ChamberParams,
    ModulatorMode,
)
from sim_nodes.brakes.torque import (
    MPS_PER_MPH,
    NM_PER_FTLB,
    PA_PER_PSI,
    BrakeTorqueBank,
    BrakeTorqueFit,
    PressureLimits,
)

_BUILD = int(ModulatorMode.BUILD)  # plain int: enum comparisons are slow in the per-step path

GRAVITY = 9.80665
CONFIG_FILE = 'brakes.yaml'
#: Modulator channel of each hub: tractor channels 0..3, trailer channels 4..5.
HUB_CHANNEL = np.array([0, 1, 2, 3, 2, 3, 4, 5, 4, 5])
CHANNEL_NAMES = ('L1', 'R1', 'L2+L3', 'R2+R3', 'L4+L5', 'R4+R5')
N_CHANNELS = 6
#: Sensed wheels, tractor then trailer (indices into the ten hubs).
SENSED_HUBS = TRACTOR_4S4M.sensed_hubs + TRAILER_2S2M.sensed_hubs
_UNIT_OF_POSITION = {'steer': 'tractor', 'drive': 'tractor', 'trailer': 'trailer'}


@njit
def hub_modes_from_channels(channel_modes: np.ndarray, hub_channel: np.ndarray,
                            hub_mode: np.ndarray) -> None:
    """``hub_mode[h] = channel_modes[hub_channel[h]]`` in place (one call costs less than numpy's
    ``take`` on ten elements)."""
    for h in range(hub_mode.shape[0]):
        hub_mode[h] = channel_modes[hub_channel[h]]


# ---------------------------------------------------------------------------------------- config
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

    def hub_coefficients(self) -> np.ndarray:
        """(10, 3, 3) SI torque-fit coefficients, hub order L1 … R5."""
        return np.stack([self.fits[p].coeffs_si for p in HUB_POSITION])

    def hub_hysteresis(self) -> np.ndarray:
        """(10,) play widths, N·m."""
        return np.array([self.hysteresis_width[_UNIT_OF_POSITION[p]] for p in HUB_POSITION])


def _pos(src: str, key: str, v: Any, allow_zero: bool = False) -> float:
    return _number(src, key, v, allow_zero=allow_zero)


def _flag(src: str, key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(src, key, f'must be true or false, got {v!r}')
    return v


def _abs_params(src: str, key: str, data: Any, name: str, topology) -> AbsParams:
    d = _mapping(src, key, data)
    positions = sorted(set(topology.channel_position))
    required = {'source_address', 'control_period_s', 'computation_lag_periods', 'hold_slip',
                'dump_slip', 'slow_threshold_factor', 'accel_k1', 'accel_k2_rad_s2',
                'reapply_build_s', 'reapply_hold_s', 'cycle_exit_s', 'min_speed_kph', 'reference',
                'sensor', 'sensor_spn', 'modulator_spn'}
    _check_keys(src, f'{key}.', d, required, required)
    ref = _mapping(src, f'{key}.reference', d['reference'])
    ref_keys = {'decel_min_g', 'decel_max_g', 'decel_offset_g', 'decel_window_s',
                'adapt_after_s', 'adapt_jerk_g_per_s', 'adapt_on_wheel_slope', 'decel_offset_idle_g'}
    _check_keys(src, f'{key}.reference.', ref, ref_keys, ref_keys)
    sen = _mapping(src, f'{key}.sensor', d['sensor'])
    _check_keys(src, f'{key}.sensor.', sen, {'max_speed_kph', 'max_rate_g'}, {'max_speed_kph', 'max_rate_g'})

    def slips(which: str) -> dict[str, float]:
        m = _mapping(src, f'{key}.{which}', d[which])
        _check_keys(src, f'{key}.{which}.', m, set(positions), set(positions))
        out = {}
        for p in positions:
            v = _pos(src, f'{key}.{which}.{p}', m[p])
            if v >= 1:
                raise ConfigError(src, f'{key}.{which}.{p}', f'is a slip fraction, must be < 1, got {v:g}')
            out[p] = v
        return out

    hold, dump = slips('hold_slip'), slips('dump_slip')
    for p in positions:
        if not hold[p] < dump[p]:
            raise ConfigError(src, f'{key}.hold_slip.{p}', f'must be below dump_slip.{p} '
                                                         f'({hold[p]:g} ≥ {dump[p]:g})')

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
    dmin = _pos(src, f'{key}.reference.decel_min_g', ref['decel_min_g']) * g
    dmax = _pos(src, f'{key}.reference.decel_max_g', ref['decel_max_g']) * g
    if dmin > dmax:
        raise ConfigError(src, f'{key}.reference.decel_min_g', 'must not exceed decel_max_g')
    period = _pos(src, f'{key}.control_period_s', d['control_period_s'])
    return AbsParams(
        name=name, topology=topology, source_address=sa, control_period=period,
        computation_lag_periods=lag, hold_slip=hold, dump_slip=dump,
        slow_threshold_factor=_pos(src, f'{key}.slow_threshold_factor', d['slow_threshold_factor']),
        accel_k1=_pos(src, f'{key}.accel_k1', d['accel_k1'], allow_zero=True),
        accel_k2=_pos(src, f'{key}.accel_k2_rad_s2', d['accel_k2_rad_s2'], allow_zero=True),
        reapply_build=_pos(src, f'{key}.reapply_build_s', d['reapply_build_s']),
        reapply_hold=_pos(src, f'{key}.reapply_hold_s', d['reapply_hold_s'], allow_zero=True),
        cycle_exit=_pos(src, f'{key}.cycle_exit_s', d['cycle_exit_s']),
        min_speed=_pos(src, f'{key}.min_speed_kph', d['min_speed_kph'], allow_zero=True) / 3.6,
        ref_decel_min=dmin, ref_decel_max=dmax,
        ref_decel_offset=_pos(src, f'{key}.reference.decel_offset_g', ref['decel_offset_g'],
                              allow_zero=True) * g,
        ref_decel_window=_pos(src, f'{key}.reference.decel_window_s', ref['decel_window_s']),
        ref_adapt_after=_pos(src, f'{key}.reference.adapt_after_s', ref['adapt_after_s']),
        ref_adapt_jerk=_pos(src, f'{key}.reference.adapt_jerk_g_per_s', ref['adapt_jerk_g_per_s']) * g,
        ref_adapt_wheel_slope=_flag(src, f'{key}.reference.adapt_on_wheel_slope', ref['adapt_on_wheel_slope']),
        ref_decel_offset_idle=_pos(src, f'{key}.reference.decel_offset_idle_g', ref['decel_offset_idle_g'],
                                   allow_zero=True) * g,
        sensor_max_speed=_pos(src, f'{key}.sensor.max_speed_kph', sen['max_speed_kph']) / 3.6,
        sensor_max_rate=_pos(src, f'{key}.sensor.max_rate_g', sen['max_rate_g']) * g,
        sensor_spn=spns('sensor_spn', len(topology.sensed_hubs)),
        modulator_spn=spns('modulator_spn', len(topology.channel_hubs)),
    )


_TOP = {'pressure', 'brake_fits', 'treadle', 'chambers', 'configurations', 'abs', 'longitudinal_tire'}


def parse_brake_config(data: Any, src: str, configuration: str) -> BrakeConfig:
    """Validate the mapping read from a brakes file and build configuration ``configuration``."""
    data = _mapping(src, '<root>', data)
    _check_keys(src, '', data, _TOP, _TOP - {'longitudinal_tire'})
    pr = _mapping(src, 'pressure', data['pressure'])
    pkeys = {'pushout_psi', 'linear_limit_psi', 'reservoir_psi', 'fit_speed_range_mph'}
    _check_keys(src, 'pressure.', pr, pkeys, pkeys)
    ppo = _pos(src, 'pressure.pushout_psi', pr['pushout_psi'], allow_zero=True)
    p0 = _pos(src, 'pressure.linear_limit_psi', pr['linear_limit_psi'])
    pres = _pos(src, 'pressure.reservoir_psi', pr['reservoir_psi'])
    if not ppo < p0 < pres:
        raise ConfigError(src, 'pressure', f'need pushout < linear_limit < reservoir, got '
                                           f'{ppo:g}, {p0:g}, {pres:g} psi')
    vr = pr['fit_speed_range_mph']
    if not isinstance(vr, list) or len(vr) != 2:
        raise ConfigError(src, 'pressure.fit_speed_range_mph', 'must be [min, max]')
    vmin, vmax = (_pos(src, 'pressure.fit_speed_range_mph', x) for x in vr)
    if not vmin < vmax:
        raise ConfigError(src, 'pressure.fit_speed_range_mph', f'min must be below max, got {vr}')
    limits = PressureLimits(ppo * PA_PER_PSI, p0 * PA_PER_PSI, pres * PA_PER_PSI,
                            vmin * MPS_PER_MPH, vmax * MPS_PER_MPH)

    fits_raw = _mapping(src, 'brake_fits', data['brake_fits'])
    fits: dict[str, BrakeTorqueFit] = {}
    for bname, table in fits_raw.items():
        key = f'brake_fits.{bname}'
        if (not isinstance(table, list) or len(table) != 3
                or not all(isinstance(r, list) and len(r) == 3 for r in table)):
            raise ConfigError(src, key, 'must be 3 rows (C2, C1, C0) of 3 numbers (V^2, V, 1)')
        rows = [[_number(src, f'{key}[{i}][{j}]', x, positive=False) for j, x in enumerate(r)]
                for i, r in enumerate(table)]
        fits[bname] = BrakeTorqueFit(bname, np.array(rows), source=src)

    tr = _mapping(src, 'treadle', data['treadle'])
    _check_keys(src, 'treadle.', tr, {'tau_rising_s', 'tau_falling_s'}, {'tau_rising_s', 'tau_falling_s'})
    ch_raw = _mapping(src, 'chambers', data['chambers'])
    chambers: dict[str, ChamberParams] = {}
    ckeys = {'tau_filling_s', 'tau_rising_s', 'tau_falling_s'}
    for cname, c in ch_raw.items():
        c = _mapping(src, f'chambers.{cname}', c)
        _check_keys(src, f'chambers.{cname}.', c, ckeys, ckeys)
        chambers[cname] = ChamberParams(*(_pos(src, f'chambers.{cname}.{k}', c[k])
                                          for k in ('tau_filling_s', 'tau_rising_s', 'tau_falling_s')))

    confs = _mapping(src, 'configurations', data['configurations'])
    if configuration not in confs:
        raise ConfigError(src, 'configurations', f'no configuration {configuration!r} '
                                                 f'(available: {", ".join(sorted(confs))})')
    ck = f'configurations.{configuration}'
    conf = _mapping(src, ck, confs[configuration])
    ckeys = {'description', 'tractor_control', 'brakes', 'chambers', 'hysteresis_ft_lb',
             'transport_delay_s'}
    _check_keys(src, f'{ck}.', conf, ckeys, ckeys - {'description'})
    control = conf['tractor_control']
    if control not in ('pneumatic', 'ecbs'):
        raise ConfigError(src, f'{ck}.tractor_control', f"must be 'pneumatic' or 'ecbs', got {control!r}")

    def per_position(which: str, table: Mapping[str, Any]) -> dict[str, Any]:
        m = _mapping(src, f'{ck}.{which}', conf[which])
        _check_keys(src, f'{ck}.{which}.', m, set(POSITIONS), set(POSITIONS))
        out = {}
        for p in POSITIONS:
            if m[p] not in table:
                raise ConfigError(src, f'{ck}.{which}.{p}', f'unknown {which[:-1] if which.endswith("s") else which} '
                                                            f'{m[p]!r} (defined: {", ".join(sorted(table))})')
            out[p] = table[m[p]]
        return out

    pos_fits = per_position('brakes', fits)
    pos_chambers = per_position('chambers', chambers)
    hy = _mapping(src, f'{ck}.hysteresis_ft_lb', conf['hysteresis_ft_lb'])
    _check_keys(src, f'{ck}.hysteresis_ft_lb.', hy, {'tractor', 'trailer'}, {'tractor', 'trailer'})
    hysteresis = {u: _pos(src, f'{ck}.hysteresis_ft_lb.{u}', hy[u], allow_zero=True) * NM_PER_FTLB
                  for u in ('tractor', 'trailer')}
    de = _mapping(src, f'{ck}.transport_delay_s', conf['transport_delay_s'])
    _check_keys(src, f'{ck}.transport_delay_s.', de, set(POSITIONS), set(POSITIONS))
    delays = {p: _pos(src, f'{ck}.transport_delay_s.{p}', de[p], allow_zero=True) for p in POSITIONS}

    ab = _mapping(src, 'abs', data['abs'])
    _check_keys(src, 'abs.', ab, {'tractor', 'trailer'}, {'tractor', 'trailer'})
    description = conf.get('description', '')
    if not isinstance(description, str):
        raise ConfigError(src, f'{ck}.description', 'must be a string')
    return BrakeConfig(
        name=configuration, description=description, source=src, limits=limits, fits=pos_fits,
        hysteresis_width=hysteresis,
        treadle_tau_rising=_pos(src, 'treadle.tau_rising_s', tr['tau_rising_s']),
        treadle_tau_falling=_pos(src, 'treadle.tau_falling_s', tr['tau_falling_s']),
        chambers=pos_chambers, transport_delay=delays, tractor_control=control,
        abs_tractor=_abs_params(src, 'abs.tractor', ab['tractor'], 'tractor', TRACTOR_4S4M),
        abs_trailer=_abs_params(src, 'abs.trailer', ab['trailer'], 'trailer', TRAILER_2S2M),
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


# ---------------------------------------------------------------------------------------- runtime
class BrakeActuation:
    """Pneumatics and brake torque of the ten hubs, driven by modulator commands from outside.

    ``rolling_radius`` (m) turns hub angular speeds into the surface speeds the torque fit's
    application-speed latch uses. ``dt``: step, s.
    """

    def __init__(self, config: BrakeConfig, rolling_radius: float, dt: float = 1e-3) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f'dt must be positive, got {dt!r}')
        self.config = config
        self.dt = dt
        self.pneumatics = AirBrakePneumatics(
            config.treadle_tau_rising, config.treadle_tau_falling, config.chambers,
            config.transport_delay, config.tractor_control, config.limits.pushout,
            config.limits.reservoir, dt)
        self.torque_bank = BrakeTorqueBank(config.hub_coefficients(), config.hub_hysteresis(),
                                           config.limits, speed_scale=rolling_radius)
        self.hub_mode = np.full(N_HUBS, int(ModulatorMode.BUILD), dtype=np.int8)
        #: Skip the pneumatics and torque while nothing has been applied since reset (exact: with
        #: zero demand every pressure and torque stays exactly 0; the application-speed latch is
        #: refreshed on the first real step, long before the chamber passes push-out).
        self.skip_idle = True
        self._pristine = True

    def reset(self) -> None:
        self.pneumatics.reset()
        self.torque_bank.reset()
        self.hub_mode.fill(int(ModulatorMode.BUILD))
        self._pristine = True

    @property
    def chamber_pressure(self) -> np.ndarray:
        return self.pneumatics.chamber_pressure

    @property
    def torque(self) -> np.ndarray:
        return self.torque_bank.torque

    def step(self, treadle_demand: float, channel_modes: np.ndarray | None,
             hub_speed_true: np.ndarray) -> np.ndarray:
        """Advance one step; returns the brake torque magnitudes (10,) N·m (the bank's own array).

        ``treadle_demand``: driver's reference pressure, Pa. ``channel_modes``: (6,) modulator
        commands (tractor L1, R1, L2+L3, R2+R3, trailer L4+L5, R4+R5), or ``None`` for all BUILD.
        ``hub_speed_true``: (10,) hub angular speeds, rad/s.
        """
        if not math.isfinite(treadle_demand):
            raise ValueError(f'treadle demand must be finite, got {treadle_demand!r}')
        if self._pristine:
            if treadle_demand <= 0.0 and self.skip_idle:
                return self.torque_bank.torque          # all zeros
            self._pristine = False
        if channel_modes is None:
            hub_mode = None
            self.hub_mode.fill(_BUILD)
        else:
            if channel_modes.shape != (N_CHANNELS,):
                raise ValueError(f'channel_modes must have shape ({N_CHANNELS},), got {channel_modes.shape}')
            # Every channel BUILD gives the same chamber command as no modes (the supply).
            hub_mode = self.hub_mode
            hub_modes_from_channels(channel_modes, HUB_CHANNEL, hub_mode)
        pc = self.pneumatics.step(treadle_demand, hub_mode)
        return self.torque_bank.step(pc, hub_speed_true)


class BrakeSystem:
    """The rig's whole brake system: actuation plus the tractor and trailer ABS ECUs.

    ``tractor_abs`` / ``trailer_abs``: ``'on' | 'slow' | 'off'`` for each ECU. The controllers
    run on their own control periods (``config.abs_*.control_period``) from the sensed wheels in
    ``wheel_speed`` (tractor L1 R1 L2 R2, trailer L4 R4), with their computation lag.
    """

    def __init__(self, config: BrakeConfig, vehicle: VehicleParams, tractor_abs: str = 'on',
                 trailer_abs: str = 'on', dt: float = 1e-3) -> None:
        for which, mode in (('tractor_abs', tractor_abs), ('trailer_abs', trailer_abs)):
            if mode not in ABS_MODES:
                raise ValueError(f'{which} must be one of {ABS_MODES}, got {mode!r}')
        r = vehicle.tires.rolling_radius
        self.config = config
        self.vehicle = vehicle
        self.dt = dt
        self.actuation = BrakeActuation(config, r, dt)
        self.tractor_abs = AbsController(config.abs_tractor, r, tractor_abs)
        self.trailer_abs = AbsController(config.abs_trailer, r, trailer_abs)
        self.modulator_mode = np.full(N_CHANNELS, int(ModulatorMode.BUILD), dtype=np.int8)
        #: Stability-intervention arbitration (:mod:`sim_nodes.brakes.arbitration`): ``None`` (the
        #: default) brakes on the driver's demand alone; set by :meth:`accept_interventions`.
        self.arbitration: BrakeArbitration | None = None
        self.reset()

    def accept_interventions(self, receiver: InterventionReceiver | None = None) -> BrakeArbitration:
        """Make this brake system the receiver of stability-intervention frames: returns its
        :class:`~sim_nodes.brakes.arbitration.BrakeArbitration` (frames go to its ``receive``)."""
        self.arbitration = make_arbitration(self.config, self.vehicle, receiver)
        return self.arbitration

    def reset(self) -> None:
        self.actuation.reset()
        self.tractor_abs.reset()
        self.trailer_abs.reset()
        if self.arbitration is not None:
            self.arbitration.reset()
        self.modulator_mode.fill(int(ModulatorMode.BUILD))
        self.steps = 0
        self._ticks = (-1, -1)

    # ---- readable state (SI)
    @property
    def time(self) -> float:
        """Simulation time at the end of the last step, s."""
        return self.steps * self.dt

    @property
    def chamber_pressure(self) -> np.ndarray:
        """(10,) chamber pressures, Pa."""
        return self.actuation.pneumatics.chamber_pressure

    @property
    def control_pressure(self) -> float:
        """Control-line pressure at the treadle valve, Pa."""
        return self.actuation.pneumatics.control_pressure

    @property
    def modulator_supply(self) -> np.ndarray:
        """(10,) delayed control pressure at each hub's modulator, Pa."""
        return self.actuation.pneumatics.modulator_supply

    @property
    def torque(self) -> np.ndarray:
        """(10,) applied brake torque magnitudes of the last step, N·m."""
        return self.actuation.torque

    @property
    def abs_active(self) -> np.ndarray:
        """(6,) channels inside an ABS cycle (tractor 4, trailer 2)."""
        return np.concatenate([self.tractor_abs.abs_active, self.trailer_abs.abs_active])

    @property
    def channel_failed(self) -> np.ndarray:
        """(6,) channels in the safe state after a sensor or modulator fault."""
        return np.concatenate([self.tractor_abs.channel_failed, self.trailer_abs.channel_failed])

    @property
    def faults(self) -> list[FaultRecord]:
        """Fault records of both ECUs (each carries its source address)."""
        return self.tractor_abs.faults + self.trailer_abs.faults

    @property
    def slip(self) -> np.ndarray:
        """(6,) slip estimates of the sensed wheels L1 R1 L2 R2 L4 R4 (negative braking)."""
        return np.concatenate([self.tractor_abs.slip, self.trailer_abs.slip])

    @property
    def reference_speed(self) -> np.ndarray:
        """(2,) reference speed estimates of the tractor and trailer ECUs, m/s."""
        return np.array([self.tractor_abs.reference_speed, self.trailer_abs.reference_speed])

    @property
    def reference_decel(self) -> np.ndarray:
        """(2,) vehicle deceleration estimates of the tractor and trailer ECUs, m/s² (≥ 0 braking)."""
        return np.array([self.tractor_abs.reference_decel, self.trailer_abs.reference_decel])

    # ---- step
    def step(self, treadle_demand: float, wheel_speed: np.ndarray, hub_speed_true: np.ndarray,
             modulator_override: np.ndarray | None = None) -> np.ndarray:
        """Advance one step of ``dt``; returns the brake torque magnitudes (10,) N·m (≥ 0).

        ``treadle_demand``: the driver's reference pressure, Pa. ``wheel_speed``: (10,) hub speeds
        as the ABS sensors report them, rad/s (NaN = signal lost / not available); each ECU reads
        only its own sensed wheels. ``hub_speed_true``: (10,) true hub spin, rad/s, for the torque
        fit's application speed. ``modulator_override``: (6,) modulator commands that replace the
        ECUs' outputs (the ECUs are then not stepped), e.g. commands received over CAN. With
        :attr:`arbitration` set, a valid stability request limits axle groups below the ABS and a
        valid XBR may raise the demand (see :mod:`sim_nodes.brakes.arbitration`).

        The returned array is the system's own state: copy it to keep it.
        """
        if modulator_override is None:
            t = self.steps * self.dt
            tr, tl = self.tractor_abs, self.trailer_abs
            tr.update(t, wheel_speed[0:4])
            tl.update(t, wheel_speed[6:8])
            ticks = (tr.ticks, tl.ticks)
            if ticks != self._ticks:
                self._ticks = ticks
                self.modulator_mode[0:4] = tr.commands
                self.modulator_mode[4:6] = tl.commands
        else:
            m = np.asarray(modulator_override)
            if m.shape != (N_CHANNELS,):
                raise ValueError(f'modulator_override must have shape ({N_CHANNELS},), got {m.shape}')
            self.modulator_mode[:] = m
        demand = treadle_demand
        if self.arbitration is not None:
            demand = self.arbitration.step(self.steps * self.dt, treadle_demand, hub_speed_true,
                                           self.actuation.pneumatics)
        torque = self.actuation.step(demand, self.modulator_mode, hub_speed_true)
        self.steps += 1
        return torque
