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

from jackknife_ros.vehicle.load_transfer import axle_loads_pitch, load_geometry
from jackknife_ros.vehicle.params import GRAVITY, VehicleParams
from sim_nodes.brakes.abs_controller import TRACTOR_4S4M, TRAILER_2S2M
from sim_nodes.brakes.config import BrakeConfig
from sim_nodes.brakes.system import CHANNEL_NAMES, HUB_CHANNEL, SENSED_HUBS, BrakeSystem
from sim_nodes.brakes.torque import PA_PER_PSI
from sim_nodes.plant.longitudinal_tire import (
    LongitudinalCurve,
    longitudinal_force_coefficient_and_derivative,
)

HUB_AXLE = np.array([0, 0, 1, 1, 2, 2, 3, 3, 4, 4])
AXLE_LABELS = ('steer', 'lead_drive', 'trailing_drive', 'lead_trailer', 'trailing_trailer')
V_LOW = 0.5            # m/s, slip-ratio denominator floor
V_STOP = 0.05          # m/s, end of the stop
LOCK_SLIP = -0.95      # a hub turning at under 5 % of the vehicle speed counts as locked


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
    # Statistics accumulators.
    slip_sum = np.zeros(10)
    active_slip_sum = np.zeros(10)     # slip while the hub's channel is in an ABS cycle
    active_steps = np.zeros(10)
    slip_max = np.zeros(10)
    n_stat = 0
    lock_run = np.zeros(10)
    lock_longest = np.zeros(10)
    lock_steps = np.zeros(10)
    ch_active_steps = np.zeros(6)
    ch_in_band = np.zeros(6)
    ch_below_dump = np.zeros(6)
    hold = np.array([brakes.abs_tractor.hold_slip[pos] for pos in TRACTOR_4S4M.channel_position]
                    + [brakes.abs_trailer.hold_slip[pos] for pos in TRAILER_2S2M.channel_position])
    dump = np.array([brakes.abs_tractor.dump_slip[pos] for pos in TRACTOR_4S4M.channel_position]
                    + [brakes.abs_trailer.dump_slip[pos] for pos in TRAILER_2S2M.channel_position])
    sensed = np.array(SENSED_HUBS)
    mfdd_marks: dict[str, tuple[float, float]] = {}
    rec: dict[str, list] = {k: [] for k in ('t', 'speed', 'distance', 'demand', 'omega', 'slip',
                                            'chamber', 'torque', 'mode', 'fx', 'reference_speed',
                                            'reference_decel', 'slip_estimate')} if record else {}
    stopped = False
    for _ in range(n_max):
        demand = treadle_ramp(t, treadle_pressure, ramp_time)
        axle, _kz = axle_loads_pitch(p, ax, ax, kingpin_fx, geometry)
        fz = np.maximum(0.5 * axle[HUB_AXLE], 0.0)
        torque = bs.step(demand, omega, omega)
        vd = V if V > V_LOW else V_LOW
        kappa = (r * omega - V) / vd
        mux, dmux = longitudinal_force_coefficient_and_derivative(kappa, curve)
        fx = mu * fz * mux
        stiff = (r * r * mu / vd) * fz * dmux / J
        f = (-torque - r * fx) / J
        omega = np.maximum(omega + dt * f / (1.0 + dt * np.maximum(stiff, 0.0)), 0.0)
        F = float(fx.sum())
        ax = F / M
        f_trailer = float(fx[6:].sum())
        kingpin_fx = p.m2 * ax - f_trailer
        if record:
            for k, v in (('t', t), ('speed', V), ('distance', x), ('demand', demand),
                         ('omega', omega.copy()), ('slip', kappa), ('chamber', bs.chamber_pressure.copy()),
                         ('torque', torque.copy()), ('mode', bs.modulator_mode.copy()), ('fx', fx),
                         ('reference_speed', bs.reference_speed), ('reference_decel', bs.reference_decel),
                         ('slip_estimate', bs.slip)):
                rec[k].append(v)
        if V > stat_speed:
            n_stat += 1
            a = -kappa
            slip_sum += a
            np.maximum(slip_max, a, out=slip_max)
            locked = kappa <= LOCK_SLIP
            lock_steps += locked
            lock_run = np.where(locked, lock_run + dt, 0.0)
            np.maximum(lock_longest, lock_run, out=lock_longest)
            active = bs.abs_active
            s_ch = a[sensed]
            act_hub = active[HUB_CHANNEL]
            active_slip_sum += np.where(act_hub, a, 0.0)
            active_steps += act_hub
            ch_active_steps += active
            ch_in_band += active & (s_ch >= hold) & (s_ch <= dump)
            ch_below_dump += active & (s_ch <= dump)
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
