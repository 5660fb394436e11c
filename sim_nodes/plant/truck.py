"""The truck plant: the compiled equations of motion with the road, as an object that steps.

:class:`TruckPlant` owns the state vector of :mod:`sim_nodes.plant.dynamics`, looks up each hub's
road friction, advances by RK4 steps, and exposes the quantities sensors and recorders need in SI.
It knows nothing about brakes, ABS or the driver: it takes steer, brake torque and drive torque
as inputs, which is what lets the ROS plant node receive brake torque over CAN.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from jackknife_ros.vehicle.params import VehicleParams
from sim_nodes.plant import dynamics as pd
from sim_nodes.plant.config import PlantConfig
from sim_nodes.world.road import FrictionField, LanePath

#: Hub index → side (0 left, 1 right).
HUB_SIDE = np.array([0, 1] * 5)


@dataclass(frozen=True)
class BodyOutline:
    """Plan-view rectangles used to decide when a jackknife makes the bodies touch."""

    cab_back: float        # m ahead of the kingpin
    cab_length: float
    cab_half_width: float
    trailer_front: float   # m ahead of the kingpin
    trailer_length: float
    trailer_half_width: float

    def corners(self, gamma: float) -> tuple[np.ndarray, np.ndarray]:
        cab = np.array([[self.cab_back, -self.cab_half_width], [self.cab_back + self.cab_length, -self.cab_half_width],
                        [self.cab_back + self.cab_length, self.cab_half_width], [self.cab_back, self.cab_half_width]])
        tf, tl, tw = self.trailer_front, self.trailer_length, self.trailer_half_width
        tr = np.array([[tf - tl, -tw], [tf, -tw], [tf, tw], [tf - tl, tw]])
        c, s = math.cos(gamma), math.sin(gamma)
        return cab, tr @ np.array([[c, s], [-s, c]])

    def touching(self, gamma: float) -> bool:
        """True if the trailer body overlaps the tractor cab at hitch angle ``gamma`` (separating axes)."""
        a, b = self.corners(gamma)
        for poly in (a, b):
            for i in range(4):
                edge = poly[(i + 1) % 4] - poly[i]
                axis = np.array([-edge[1], edge[0]])
                pa, pb = a @ axis, b @ axis
                if pa.max() < pb.min() or pb.max() < pa.min():
                    return False
        return True

    def contact_angle(self) -> float:
        """Smallest |γ| (rad) at which the bodies touch (π if they never do)."""
        return _contact_angle(self)


@lru_cache(maxsize=32)
def _contact_angle(outline: BodyOutline) -> float:
    # A search over 720 angles, the same for every run of a rig: once per outline and process.
    for deg in np.arange(0.0, 180.01, 0.25):
        g = math.radians(deg)
        if outline.touching(g) or outline.touching(-g):
            return g
    return math.pi


class TruckPlant:
    """Nonlinear tractor-semitrailer on a road; call :meth:`step` with the inputs of each step."""

    def __init__(self, vehicle: VehicleParams, cfg: PlantConfig, path: LanePath, friction: FrictionField,
                 speed: float) -> None:
        self.vehicle = vehicle
        self.cfg = cfg
        self.path = path
        self.friction = friction
        self.dt = cfg.dt
        self.prm = pd.pack_parameters(vehicle, relaxation_long=cfg.relaxation_long,
                                      relaxation_lat=cfg.relaxation_lat,
                                      rolling_resistance=cfg.rolling_resistance,
                                      aero_drag_coeff=cfg.aero_drag_coeff, long_B=cfg.long_B,
                                      long_C=cfg.long_C, long_E=cfg.long_E,
                                      friction_slip_exponent=cfg.friction_slip_exponent)
        self.geo = pd.make_geometry(vehicle)
        self.fits = pd.tire_fit_table()
        self.y = pd.initial_state(speed, rolling_radius=vehicle.tires.rolling_radius)
        self.load = np.array(vehicle.static_axle_loads).repeat(2) / 2.0
        self.shape = np.zeros((pd.N_HUBS, pd.N_SHAPE))
        self.aux = np.zeros(pd.N_AUX)
        self._work = np.zeros((5, pd.N_STATE))
        self.kingpin_load = vehicle.kingpin_load
        self.mu = np.full(pd.N_HUBS, friction.mean_left)
        p = vehicle
        # Distance of each hub behind the steer axle along the rig (for the road profile delay).
        axle_back = np.array([0.0, p.b1, p.b2, p.c + p.f1, p.c + p.f2])
        self._hub_back = axle_back.repeat(2)
        self._cg_back = p.a
        self.outline = BodyOutline(cab_back=cfg.cab_back_ahead_of_kingpin, cab_length=cfg.cab_length,
                                   cab_half_width=cfg.cab_half_width, trailer_front=cfg.trailer_front_overhang,
                                   trailer_length=cfg.trailer_length, trailer_half_width=cfg.trailer_half_width)
        self.contact_angle = self.outline.contact_angle()
        self.t = 0.0

    # One read-only property per state component (alike by design; named access for callers).
    # ---- state in SI
    @property
    def X(self) -> float:
        return float(self.y[pd.IX])

    @property
    def Y(self) -> float:
        return float(self.y[pd.IY])

    @property
    def yaw(self) -> float:
        return float(self.y[pd.IPSI])

    @property
    def hitch_angle(self) -> float:
        return float(self.y[pd.IGAM])

    @property
    def hitch_rate(self) -> float:
        return float(self.y[pd.IQ])

    @property
    def speed(self) -> float:
        """Tractor forward speed u, m/s."""
        return float(self.y[pd.IU])

    @property
    def lateral_velocity(self) -> float:
        """Tractor lateral speed v at the CG, m/s, left positive."""
        return float(self.y[pd.IV])

    @property
    def yaw_rate(self) -> float:
        return float(self.y[pd.IR])

    @property
    def omega(self) -> np.ndarray:
        return self.y[pd.IOMEGA:pd.IOMEGA + pd.N_HUBS]

    @property
    def lateral_accel(self) -> float:
        return float(self.aux[pd.A_AY1])

    @property
    def longitudinal_accel(self) -> float:
        return float(self.aux[pd.A_AX1])

    def trailer_axle_position(self) -> tuple[float, float]:
        """Road-frame position of the trailer tandem centre, m."""
        p = self.vehicle
        psi, g = self.yaw, self.hitch_angle
        kx = self.X - p.h * math.cos(psi)
        ky = self.Y - p.h * math.sin(psi)
        ft = p.trailer_wheelbase
        return kx - ft * math.cos(psi + g), ky - ft * math.sin(psi + g)

    def update_friction(self, s_steer_axle: float) -> None:
        """Look up μ under every hub, each delayed by its distance behind the steer axle."""
        self.mu = self.friction.mu(s_steer_axle - self._hub_back, HUB_SIDE)

    def step(self, steer: float, brake_torque: np.ndarray, drive_torque: np.ndarray) -> None:
        """One RK4 step of ``dt`` with road-wheel steer (rad) and per-hub torques (N·m) held."""
        self.kingpin_load = pd.plant_step(self.y, self.dt, steer, brake_torque, drive_torque,
                                          *self.kernel_arguments())
        self.t += self.dt

    def kernel_arguments(self) -> tuple:
        """The arguments of :func:`~sim_nodes.plant.dynamics.plant_step` after the inputs: friction
        under each hub, parameters, and the load, tire-shape, output and work arrays it fills."""
        return self.mu, self.prm, self.geo, self.fits, self.load, self.shape, self.aux, self._work

    def lifted_wheels(self) -> np.ndarray:
        """(10,) hubs whose vertical load is zero in the last step."""
        return self.load <= 0.0
