"""The air brake system of the rig at run time: actuation (pneumatics + torque) and both ABS ECUs.

Composition (spec ``models.md`` §4–6), each part usable on its own; the configuration they are
built from is :class:`sim_nodes.brakes.config.BrakeConfig`:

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
from typing import Sequence

import numpy as np

from jackknife_ros.can.intervention_receiver import InterventionReceiver
from jackknife_ros.common.jit import njit
from jackknife_ros.vehicle.params import VehicleParams
from sim_nodes.brakes.abs_controller import (
    ABS_MODES,
    TRACTOR_4S4M,
    TRAILER_2S2M,
    AbsController,
    FaultRecord,
)
from sim_nodes.brakes.abs_kernel import CompiledAbsController
from sim_nodes.brakes.arbitration import BrakeArbitration, make_arbitration
from sim_nodes.brakes.config import BrakeConfig
from sim_nodes.brakes.pneumatics import N_HUBS, AirBrakePneumatics, ValveCommand
from sim_nodes.brakes.torque import BrakeTorqueBank

_BUILD = int(ValveCommand.BUILD)  # plain int: enum comparisons are slow in the per-step path

#: Modulator channel of each hub: tractor channels 0..3, trailer channels 4..5.
HUB_CHANNEL = np.array([0, 1, 2, 3, 2, 3, 4, 5, 4, 5])
CHANNEL_NAMES = ('L1', 'R1', 'L2+L3', 'R2+R3', 'L4+L5', 'R4+R5')
N_CHANNELS = 6
#: Sensed wheels, tractor then trailer (indices into the ten hubs).
SENSED_HUBS = TRACTOR_4S4M.sensed_hubs + TRAILER_2S2M.sensed_hubs


@njit
def hub_modes_from_channels(channel_modes: np.ndarray, hub_channel: np.ndarray,
                            hub_mode: np.ndarray) -> None:
    """``hub_mode[h] = channel_modes[hub_channel[h]]`` in place (one call costs less than numpy's
    ``take`` on ten elements)."""
    for h in range(hub_mode.shape[0]):
        hub_mode[h] = channel_modes[hub_channel[h]]



def checked_valve_commands(commands: Sequence[ValveCommand]) -> list[int]:
    """The six channel commands as plain ints; ``TypeError`` unless each is a :class:`ValveCommand`
    (a bus ``ModulatorMode`` is an ``IntEnum`` too, with BUILD 0 = our HOLD and DUMP 2 = nothing)."""
    if len(commands) != N_CHANNELS:
        raise ValueError(f'need {N_CHANNELS} channel commands, got {len(commands)}')
    for c in commands:
        if not isinstance(c, ValveCommand):
            raise TypeError(f'channel commands must be ValveCommand members, got {c!r} '
                            f'({type(c).__qualname__}); convert bus modes with '
                            f'sim_nodes.can_link.valve_command')
    return [int(c) for c in commands]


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
        self.hub_mode = np.full(N_HUBS, int(ValveCommand.BUILD), dtype=np.int8)
        #: Skip the pneumatics and torque while nothing has been applied since reset (exact: with
        #: zero demand every pressure and torque stays exactly 0; the application-speed latch is
        #: refreshed on the first real step, long before the chamber passes push-out).
        self.skip_idle = True
        self._pristine = True

    def reset(self) -> None:
        self.pneumatics.reset()
        self.torque_bank.reset()
        self.hub_mode.fill(int(ValveCommand.BUILD))
        self._pristine = True

    @property
    def chamber_pressure(self) -> np.ndarray:
        return self.pneumatics.chamber_pressure

    def idle(self, treadle_demand: float) -> bool:
        """Whether a step with ``treadle_demand`` (Pa) is skipped: nothing applied since reset and
        no demand now. A demand ends the idle state for good; a non-finite one is an error."""
        if not math.isfinite(treadle_demand):
            raise ValueError(f'treadle demand must be finite, got {treadle_demand!r}')
        if self._pristine:
            if treadle_demand <= 0.0 and self.skip_idle:
                return True
            self._pristine = False
        return False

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
        if self.idle(treadle_demand):
            return self.torque_bank.torque          # all zeros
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
    ``compiled_abs``: the ECUs are :class:`~sim_nodes.brakes.abs_kernel.CompiledAbsController`
    (the same ECU, its tick compiled) instead of the plain-Python :class:`AbsController`.
    """

    def __init__(self, config: BrakeConfig, vehicle: VehicleParams, tractor_abs: str = 'on',
                 trailer_abs: str = 'on', dt: float = 1e-3, compiled_abs: bool = False) -> None:
        for which, mode in (('tractor_abs', tractor_abs), ('trailer_abs', trailer_abs)):
            if mode not in ABS_MODES:
                raise ValueError(f'{which} must be one of {ABS_MODES}, got {mode!r}')
        r = vehicle.tires.rolling_radius
        self.config = config
        self.vehicle = vehicle
        self.dt = dt
        self.actuation = BrakeActuation(config, r, dt)
        ecu = CompiledAbsController if compiled_abs else AbsController
        self.tractor_abs = ecu(config.abs_tractor, r, tractor_abs)
        self.trailer_abs = ecu(config.abs_trailer, r, trailer_abs)
        self.modulator_mode = np.full(N_CHANNELS, int(ValveCommand.BUILD), dtype=np.int8)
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
        self.modulator_mode.fill(int(ValveCommand.BUILD))
        self.steps = 0
        self._ticks = (-1, -1)

    # One read-only property per state array, tractor and trailer ECUs joined (alike by design).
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
    def controllers_due(self, steps_ahead: int = 0) -> bool:
        """Whether either ECU computes at the step ``steps_ahead`` steps from now (between their
        ticks :meth:`update_controllers` changes nothing)."""
        t = (self.steps + steps_ahead) * self.dt
        return self.tractor_abs.due(t) or self.trailer_abs.due(t)

    def update_controllers(self, wheel_speed: np.ndarray) -> None:
        """Present ``wheel_speed`` ((10,) rad/s, as in :meth:`step`) to both ECUs at the present step
        and take their commands when either has ticked."""
        t = self.steps * self.dt
        tr, tl = self.tractor_abs, self.trailer_abs
        tr.update(t, wheel_speed[0:4])
        tl.update(t, wheel_speed[6:8])
        ticks = (tr.ticks, tl.ticks)
        if ticks != self._ticks:
            self._ticks = ticks
            self.modulator_mode[0:4] = tr.commands
            self.modulator_mode[4:6] = tl.commands

    def step(self, treadle_demand: float, wheel_speed: np.ndarray, hub_speed_true: np.ndarray,
             modulator_override: Sequence[ValveCommand] | None = None) -> np.ndarray:
        """Advance one step of ``dt``; returns the brake torque magnitudes (10,) N·m (≥ 0).

        ``treadle_demand``: the driver's reference pressure, Pa. ``wheel_speed``: (10,) hub speeds
        as the ABS sensors report them, rad/s (NaN = signal lost / not available); each ECU reads
        only its own sensed wheels. ``hub_speed_true``: (10,) true hub spin, rad/s, for the torque
        fit's application speed. ``modulator_override``: six :class:`ValveCommand` members that
        replace the ECUs' outputs (the ECUs are then not stepped), e.g. commands received over CAN
        after :func:`sim_nodes.can_link.valve_command`. Anything else — a bus
        ``ModulatorMode``, whose numbers mean other commands, or bare integers — is refused with a
        ``TypeError`` rather than read as a valve command. With :attr:`arbitration` set, a valid
        stability request limits axle groups below the ABS and a valid XBR may raise the demand
        (see :mod:`sim_nodes.brakes.arbitration`).

        The returned array is the system's own state: copy it to keep it.
        """
        if modulator_override is None:
            self.update_controllers(wheel_speed)
        else:
            self.modulator_mode[:] = checked_valve_commands(modulator_override)
        demand = treadle_demand
        if self.arbitration is not None:
            demand = self.arbitration.step(self.steps * self.dt, treadle_demand, hub_speed_true,
                                           self.actuation.pneumatics)
        torque = self.actuation.step(demand, self.modulator_mode, hub_speed_true)
        self.steps += 1
        return torque
