"""``jackknife linear`` and ``jackknife tire``: the foundation model reports."""
from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from jackknife_ros.cli import CommandError, add_json_flag, number_arg
from jackknife_ros.common.config import ConfigError
from jackknife_ros.vehicle.linear_model import kinematic_hitch_gain, steady_state_gains
from jackknife_ros.vehicle.params import load_vehicle
from jackknife_ros.vehicle.tire import (
    DRIVE_TIRE_COEFFS,
    LB_PER_N,
    N_PER_LB,
    STEER_TIRE_COEFFS,
    peak_slip_angle_deg,
    shape_parameters,
    tire_lateral_force,
)


def load_vehicle_or_fail(path: str):
    try:
        return load_vehicle(path)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None


def linear_report(vehicle: str, speed: float, axles: int) -> dict[str, Any]:
    """Eigenvalues and steady-state gains of the linear model (per radian of road-wheel steer)."""
    p = load_vehicle_or_fail(vehicle)
    rep = steady_state_gains(p, speed, axles)
    eig = sorted(rep.eigenvalues, key=lambda z: (z.real, z.imag))
    return {
        'vehicle': p.name, 'speed_mps': speed, 'axles': axles,
        'eigenvalues': [[float(z.real), float(z.imag)] for z in eig],
        'stable': rep.stable,
        'yaw_rate_gain': rep.yaw_rate_gain,
        'hitch_angle_gain': rep.hitch_angle_gain,
        'lateral_velocity_gain': rep.lateral_velocity_gain,
        'lateral_accel_gain': rep.lateral_accel_gain,
        'kinematic_hitch_angle_gain': kinematic_hitch_gain(p),
    }


def tire_report(tire: str, load_lb: float, slip_deg: float) -> dict[str, Any]:
    """Lateral force of one tire and its Magic-Formula shape parameters (SAE units, as published)."""
    coeffs = STEER_TIRE_COEFFS if tire == 'steer' else DRIVE_TIRE_COEFFS
    load_n = load_lb * N_PER_LB
    s = shape_parameters(load_n, coeffs)
    fy = float(tire_lateral_force(np.radians(slip_deg), load_n, coeffs))
    return {
        'tire': tire, 'load_lb': load_lb, 'slip_deg': slip_deg,
        'lateral_force_n': fy, 'lateral_force_lb': fy * LB_PER_N,
        'shape': {'D_lb': float(s.D), 'St_lb_per_deg': float(s.St), 'B_per_deg': float(s.B),
                  'C': float(s.C), 'E': float(s.E), 'load_scale': float(s.scale),
                  'peak_slip_deg': float(peak_slip_angle_deg(s)),
                  'peak_mu': float(s.D * s.scale / load_lb) if load_lb > 0 else 0.0},
    }


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('linear', help='eigenvalues and steady-state gains of the linear model',
                       description='Linear 3- or 5-axle tractor-semitrailer model (spec §3): '
                                   'eigenvalues and steady-state gains per radian of road-wheel steer.')
    p.add_argument('--vehicle', default='half_gvw', help='vehicle YAML (path or name in config/)')
    p.add_argument('--speed', type=number_arg(gt=0, le=60, unit='m/s'), required=True,
                   help='forward speed, m/s (0 < v ≤ 60)')
    p.add_argument('--axles', type=int, choices=(3, 5), default=5)
    add_json_flag(p)
    p.set_defaults(func=lambda a: linear_report(a.vehicle, a.speed, a.axles))

    t = sub.add_parser('tire', help='lateral force of one tire (Pottinger Magic Formula)',
                       description='Pottinger Magic-Formula truck tire (spec §2): force at a load and '
                                   'slip angle, and the load-dependent shape parameters.')
    t.add_argument('--tire', choices=('steer', 'drive'), required=True)
    # Pottinger's fits cover a truck tire's loads; 20000 lb is twice a tire's rating.
    t.add_argument('--load-lb', type=number_arg(ge=0, le=20000, unit='lb'), required=True,
                   help='vertical load on the tire, lb (0 … 20000)')
    t.add_argument('--slip-deg', type=number_arg(ge=-90, le=90, unit='deg'), required=True,
                   help='ISO slip angle, degrees (−90 … 90)')
    add_json_flag(t)
    t.set_defaults(func=lambda a: tire_report(a.tire, a.load_lb, a.slip_deg))
