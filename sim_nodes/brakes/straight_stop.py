"""Straight-line stop of the whole rig on a uniform surface: the model behind ``jackknife stop``.

The rig is one longitudinal mass (tractor + trailer, no pitch or suspension dynamics) on ten
spinning hubs (L1 … R5, spec §0):

* Vehicle: ``M·V̇ = ΣFx`` (no aerodynamic drag, no rolling resistance, level road).
* Loads: quasi-static pitch transfer, :func:`jackknife_ros.vehicle.load_transfer.axle_loads_pitch`, with
  the previous step's deceleration and kingpin force (the force the tractor must put through the
  fifth wheel, ``m2·ax − F_trailer``); each axle's load split equally between its two hubs.
* Hubs: ``J·ω̇ = −Tb − r·Fx`` with ``Fx = μ·Fz·μx(κ)`` the ground force on the vehicle
  (negative braking; a backward ground force spins the wheel up), ``κ = (r·ω − V)/max(V, v_low)``
  and ``μx`` from :mod:`sim_nodes.plant.longitudinal_tire`. The hub never turns backwards: a brake that
  can hold the hub keeps it at ``ω = 0`` (stiction; the ``max(0, ·)`` below).
* Brakes and ABS: :class:`sim_nodes.brakes.system.BrakeSystem`, fed with the true hub speeds as
  the sensed wheel speeds.

Integration (1 ms by default): the hub equations are stiff (time constant
``J·V/(r²·μ·Fz·μx')``, about 1.5 ms for a steer wheel at 13 m/s and far less near standstill), so
each hub takes a linearly implicit Euler step on its tire torque,
``ω⁺ = ω + dt·f/(1 + dt·max(0, r²μFzμx'/(J·V)))``, which is stable for any step on the stable side
of the tire curve and equals explicit Euler beyond the peak, where the wheel dynamics are
genuinely unstable and slow. The vehicle speed (a large mass) takes an explicit Euler step with
the same forces, position the trapezoidal rule. ``v_low`` = 0.5 m/s keeps ``κ`` finite at
standstill; the stop ends when ``V ≤ 0.05 m/s`` (less than 1 mm of travel left at any realistic
deceleration).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jackknife_ros.common.jit import njit
from jackknife_ros.vehicle.load_transfer import load_geometry, pitch_kernel
from jackknife_ros.vehicle.params import GRAVITY, VehicleParams
from sim_nodes.brakes.abs_controller import TRACTOR_4S4M, TRAILER_2S2M
from sim_nodes.brakes.config import BrakeConfig
from sim_nodes.brakes.system import CHANNEL_NAMES, HUB_CHANNEL, SENSED_HUBS, BrakeSystem
from sim_nodes.brakes.torque import PA_PER_PSI
from sim_nodes.plant.longitudinal_tire import LongitudinalCurve, magic_formula_slope, magic_formula_terms

HUB_AXLE = np.array([0, 0, 1, 1, 2, 2, 3, 3, 4, 4])
AXLE_LABELS = ('steer', 'lead_drive', 'trailing_drive', 'lead_trailer', 'trailing_trailer')
V_LOW = 0.5            # m/s, slip-ratio denominator floor
V_STOP = 0.05          # m/s, end of the stop
LOCK_SLIP = -0.95      # a hub turning at under 5 % of the vehicle speed counts as locked


_terms = njit(magic_formula_terms)
_slope = njit(magic_formula_slope)


@njit
def hub_step(omega: np.ndarray, V: float, ax: float, kingpin_fx: float, torque: np.ndarray, geo: np.ndarray,
             J: np.ndarray, r: float, mu: float, B: float, C: float, E: float, mass: float, dt: float,
             kappa: np.ndarray, fx: np.ndarray) -> tuple[float, float]:
    """One step of the ten hubs (``omega`` rad/s, updated in place) under brake ``torque`` (N·m) at
    vehicle speed ``V`` (m/s) of the rig of ``mass`` (kg), on the loads of the previous step's
    deceleration ``ax`` (m/s²) and kingpin force (N); fills the slip ratios ``kappa`` and ground
    forces ``fx`` (N) and returns the new (deceleration, kingpin force). Scalar code, compiled; the
    module docstring has the model."""
    w_steer, w_drive, w_trailer, _kz = pitch_kernel(geo, ax, ax, kingpin_fx)
    m2 = geo[1]
    vd = V if V > V_LOW else V_LOW
    force, f_trailer = 0.0, 0.0
    for i in range(10):
        axle = i // 2
        if axle == 0:
            fz = 0.5 * w_steer
        elif axle < 3:
            fz = 0.25 * w_drive
        else:
            fz = 0.25 * w_trailer
        fz = max(fz, 0.0)
        k = (r * omega[i] - V) / vd
        x, xe, phi = _terms(k, B, C, E)
        f = mu * fz * np.sin(phi)
        stiff = (r * r * mu / vd) * fz * _slope(B, C, E, x, xe, phi) / J[i]
        acc = (-torque[i] - r * f) / J[i]
        omega[i] = max(omega[i] + dt * acc / (1.0 + dt * max(stiff, 0.0)), 0.0)
        kappa[i] = k
        fx[i] = f
        force += f
        if axle >= 3:
            f_trailer += f
    ax_new = force / mass
    return ax_new, m2 * ax_new - f_trailer


@njit
def accumulate_slip_statistics(kappa: np.ndarray, active: np.ndarray, sensed: np.ndarray,
                               hub_channel: np.ndarray, hold: np.ndarray, dump: np.ndarray, dt: float,
                               hub_stats: np.ndarray, channel_stats: np.ndarray) -> None:
    """Add one step to the stop's statistics. ``hub_stats`` (7, 10): slip sum, slip max, locked
    steps, current lock run (s), longest lock (s), slip sum while the hub's channel cycles, its
    steps; ``channel_stats`` (3, 6): steps in an ABS cycle, of them in the hold–dump band, at or
    beyond dump. Slip counts positive braking."""
    for i in range(10):
        a = -kappa[i]
        hub_stats[0, i] += a
        hub_stats[1, i] = max(hub_stats[1, i], a)
        if kappa[i] <= LOCK_SLIP:
            hub_stats[2, i] += 1.0
            hub_stats[3, i] += dt
        else:
            hub_stats[3, i] = 0.0
        hub_stats[4, i] = max(hub_stats[4, i], hub_stats[3, i])
        if active[hub_channel[i]]:
            hub_stats[5, i] += a
            hub_stats[6, i] += 1.0
    for j in range(sensed.size):
        if active[j]:
            s_ch = -kappa[sensed[j]]
            channel_stats[0, j] += 1.0
            if s_ch <= dump[j]:
                channel_stats[2, j] += 1.0
                if s_ch >= hold[j]:
                    channel_stats[1, j] += 1.0


def treadle_ramp(t: float, pressure: float, ramp_time: float) -> float:
    """Driver's reference pressure: a ramp from 0 at ``t = 0`` to ``pressure`` at ``ramp_time`` (Pa)."""
    if t <= 0.0:
        return 0.0
    if ramp_time <= 0.0 or t >= ramp_time:
        return pressure
    return pressure * t / ramp_time


def hub_inertias(p: VehicleParams) -> np.ndarray:
    """(10,) spin inertia per hub, kg·m²: single-tire hubs on axles with 2 tires, dual hubs otherwise."""
    t = p.tires
    per_axle = [t.hub_inertia_single if n == 2 else t.hub_inertia_dual for n in t.tires_per_axle]
    return np.array(per_axle)[HUB_AXLE]


@dataclass
class StopResult:
    """Outcome of one straight-line stop (SI)."""

    stopping_distance_m: float
    stop_time_s: float
    mean_decel_mps2: float
    mfdd_mps2: float
    initial_speed_mps: float
    mu: float
    friction_limit_distance_m: float
    stopped: bool
    any_wheel_locked: bool
    locked_hubs: list[str]
    longest_lock_s: np.ndarray            # (10,)
    axle_slip: dict[str, dict[str, float]]
    channels: dict[str, dict[str, float]]
    settings: dict[str, Any]
    series: dict[str, np.ndarray] = field(default_factory=dict)

    def to_dict(self, series: bool = False) -> dict[str, Any]:
        from sim_nodes.brakes.abs_controller import WHEEL_NAMES
        out = {k: getattr(self, k) for k in (
            'stopping_distance_m', 'stop_time_s', 'mean_decel_mps2', 'mfdd_mps2',
            'initial_speed_mps', 'mu', 'friction_limit_distance_m', 'stopped', 'any_wheel_locked',
            'locked_hubs', 'axle_slip', 'channels', 'settings')}
        out['longest_lock_s'] = dict(zip(WHEEL_NAMES, self.longest_lock_s.tolist()))
        if series:
            out['series'] = self.series
        return out


def simulate_stop(vehicle: VehicleParams, brakes: BrakeConfig, tractor_abs: str = 'on',
                  trailer_abs: str = 'on', mu: float = 0.4, speed: float = 30 * 0.44704,
                  treadle_pressure: float = 100 * PA_PER_PSI, ramp_time: float = 0.3,
                  dt: float = 1e-3, curve: LongitudinalCurve | None = None,
                  max_time: float = 60.0, record: bool = False) -> StopResult:
    """Brake the rig to a standstill from ``speed`` (m/s) on a surface of friction ``mu``.

    The driver's reference pressure ramps from 0 at ``t = 0`` to ``treadle_pressure`` (Pa) in
    ``ramp_time`` (s) and is held (spec §9: full treadle 100 psi in 0.3 s). ``record`` keeps the
    time series (every step). Raises ``ValueError`` on non-physical arguments.
    """
    for name, v in (('mu', mu), ('speed', speed), ('treadle_pressure', treadle_pressure),
                    ('dt', dt), ('max_time', max_time)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f'{name} must be a positive finite number, got {v!r}')
    if not (math.isfinite(ramp_time) and ramp_time >= 0):
        raise ValueError(f'ramp_time must be non-negative, got {ramp_time!r}')
    if mu > 1.5:
        raise ValueError(f'mu = {mu} is not a road surface (expected ≤ 1.5)')
    curve = curve or brakes.tire_curve
    p = vehicle
    r = p.tires.rolling_radius
    J = hub_inertias(p)
    M = p.total_mass
    bs = BrakeSystem(brakes, p, tractor_abs, trailer_abs, dt)
    geometry = load_geometry(p)
    omega = np.full(10, speed / r)
    V, x, t, ax, kingpin_fx = float(speed), 0.0, 0.0, 0.0, 0.0
    n_max = int(math.ceil(max_time / dt))
    stat_speed = max(brakes.abs_tractor.min_speed, brakes.abs_trailer.min_speed)
    hub_stats = np.zeros((7, 10))      # accumulate_slip_statistics
    channel_stats = np.zeros((3, 6))
    n_stat = 0
    hold = np.array([brakes.abs_tractor.hold_slip[pos] for pos in TRACTOR_4S4M.channel_position]
                    + [brakes.abs_trailer.hold_slip[pos] for pos in TRAILER_2S2M.channel_position])
    dump = np.array([brakes.abs_tractor.dump_slip[pos] for pos in TRACTOR_4S4M.channel_position]
                    + [brakes.abs_trailer.dump_slip[pos] for pos in TRAILER_2S2M.channel_position])
    sensed = np.array(SENSED_HUBS)
    hub_channel = np.asarray(HUB_CHANNEL)
    kappa, fx = np.zeros(10), np.zeros(10)
    mfdd_marks: dict[str, tuple[float, float]] = {}
    rec: dict[str, list] = {k: [] for k in ('t', 'speed', 'distance', 'demand', 'omega', 'slip',
                                            'chamber', 'torque', 'mode', 'fx', 'reference_speed',
                                            'reference_decel', 'slip_estimate')} if record else {}
    stopped = False
    for _ in range(n_max):
        demand = treadle_ramp(t, treadle_pressure, ramp_time)
        torque = bs.step(demand, omega, omega)
        ax, kingpin_fx = hub_step(omega, V, ax, kingpin_fx, torque, geometry, J, r, mu, curve.B, curve.C,
                                  curve.E, M, dt, kappa, fx)
        if record:
            for k, v in (('t', t), ('speed', V), ('distance', x), ('demand', demand),
                         ('omega', omega.copy()), ('slip', kappa.copy()), ('chamber', bs.chamber_pressure.copy()),
                         ('torque', torque.copy()), ('mode', bs.modulator_mode.copy()), ('fx', fx.copy()),
                         ('reference_speed', bs.reference_speed), ('reference_decel', bs.reference_decel),
                         ('slip_estimate', bs.slip)):
                rec[k].append(v)
        if V > stat_speed:
            n_stat += 1
            accumulate_slip_statistics(kappa, bs.abs_active, sensed, hub_channel, hold, dump, dt, hub_stats,
                                       channel_stats)
        v_new = max(V + dt * ax, 0.0)
        x += 0.5 * dt * (V + v_new)
        for tag, frac in (('b', 0.8), ('e', 0.1)):
            if tag not in mfdd_marks and v_new <= frac * speed:
                mfdd_marks[tag] = (v_new, x)
        V = v_new
        t += dt
        if V <= V_STOP:
            stopped = True
            break
    slip_sum, slip_max, lock_steps, _run, lock_longest, active_slip_sum, active_steps = hub_stats
    ch_active_steps, ch_in_band, ch_below_dump = channel_stats
    if 'b' in mfdd_marks and 'e' in mfdd_marks:
        (vb, sb), (ve, se) = mfdd_marks['b'], mfdd_marks['e']
        mfdd = (vb * vb - ve * ve) / (2.0 * (se - sb))
    else:
        mfdd = math.nan
    from sim_nodes.brakes.abs_controller import WHEEL_NAMES
    axle_slip = {}
    for a_i, label in enumerate(AXLE_LABELS):
        hubs = [2 * a_i, 2 * a_i + 1]
        axle_slip[label] = {
            'mean_slip': float(slip_sum[hubs].mean() / n_stat) if n_stat else math.nan,
            'mean_slip_in_abs_cycle': (float(active_slip_sum[hubs].sum() / active_steps[hubs].sum())
                                       if active_steps[hubs].sum() else math.nan),
            'max_slip': float(slip_max[hubs].max()),
            'locked_fraction': float(lock_steps[hubs].mean() / n_stat) if n_stat else math.nan,
            'longest_lock_s': float(lock_longest[hubs].max()),
        }
    controllers = (bs.tractor_abs, bs.trailer_abs)
    dumps = np.concatenate([c.dump_counts for c in controllers])
    channels = {}
    for j, name in enumerate(CHANNEL_NAMES):
        act_t = ch_active_steps[j] * dt
        channels[name] = {
            'sensed_wheel': WHEEL_NAMES[SENSED_HUBS[j]],
            'hold_slip': float(hold[j]), 'dump_slip': float(dump[j]),
            'dumps': int(dumps[j]),
            'abs_active_s': float(act_t),
            'cycle_hz': float(dumps[j] / act_t) if act_t > 0 else 0.0,
            'fraction_in_band': float(ch_in_band[j] / ch_active_steps[j]) if act_t > 0 else math.nan,
            'fraction_at_or_below_dump': float(ch_below_dump[j] / ch_active_steps[j]) if act_t > 0 else math.nan,
            'longest_lock_s': float(lock_longest[SENSED_HUBS[j]]),
        }
    locked_hubs = [WHEEL_NAMES[i] for i in range(10) if lock_longest[i] > 0]
    series = {k: np.array(v) for k, v in rec.items()} if record else {}
    return StopResult(
        stopping_distance_m=x, stop_time_s=t, mean_decel_mps2=speed / t if t > 0 else math.nan,
        mfdd_mps2=mfdd, initial_speed_mps=speed, mu=mu,
        friction_limit_distance_m=speed * speed / (2.0 * mu * GRAVITY), stopped=stopped,
        any_wheel_locked=bool(locked_hubs), locked_hubs=locked_hubs, longest_lock_s=lock_longest,
        axle_slip=axle_slip, channels=channels,
        settings={'vehicle': p.name, 'brakes': brakes.name, 'tractor_abs': tractor_abs,
                  'trailer_abs': trailer_abs, 'treadle_pressure_pa': treadle_pressure,
                  'ramp_time_s': ramp_time, 'dt_s': dt, 'statistics_above_speed_mps': stat_speed,
                  'lock_slip': LOCK_SLIP,
                  'control_period_s': {'tractor': brakes.abs_tractor.control_period,
                                       'trailer': brakes.abs_trailer.control_period}},
        series=series)


__all__ = ['simulate_stop', 'StopResult', 'treadle_ramp', 'hub_inertias']
