"""Domain values of the J1939 frames (SI units; ``None`` = "not available" or "error" on the bus),
and which DBC messages carry them.

A frame value is what a consumer uses: m/s, rad, rad/s, m/s², Pa, N·m, fractions instead of %.
The DBC's own units are converted at the codec boundary (:mod:`jackknife_ros.can.database`).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Union

from jackknife_ros.can.ids import SA_TRACTOR_ABS, SA_TRAILER_ABS

# Message names the code relies on (the DBC may add frames, but must keep these), with the hubs,
# roles and signal-name parts they carry.
WHEEL_SPEED_FRAMES = {'WheelSpeed1': (0, 1, 2, 3), 'WheelSpeed2': (4, 5, 6, 7),
                      'WheelSpeed3': (8, 9)}
APPLIED_FRAMES = {'AppliedBrake_Axle1': (0, 1), 'AppliedBrake_Axle2': (2, 3),
                  'AppliedBrake_Axle3': (4, 5), 'AppliedBrake_Axle4': (6, 7),
                  'AppliedBrake_Axle5': (8, 9)}
MODULATOR_COMMAND_FRAMES = {SA_TRACTOR_ABS: 'ModulatorCmd_Tractor',
                            SA_TRAILER_ABS: 'ModulatorCmd_Trailer'}
ABS_STATUS_FRAMES = {SA_TRACTOR_ABS: 'AbsStatus_Tractor', SA_TRAILER_ABS: 'AbsStatus_Trailer'}
HRW_FRAMES = {SA_TRACTOR_ABS: 'HRW', SA_TRAILER_ABS: 'HRW_Trailer'}
DM1_FRAMES = {SA_TRACTOR_ABS: 'DM1', SA_TRAILER_ABS: 'DM1_Trailer'}
DM1_NAMES = frozenset(DM1_FRAMES.values())
SINGLE_FRAMES = ('BrakeDemand', 'EBC1', 'EBC2', 'EBC3', 'VDC2', 'CCVS1')
#: The stability controller's frames (:mod:`jackknife_ros.can.intervention`), with counter and checksum.
XBR_FRAME = 'XBR'
AXLE_GROUP_FRAME = 'AxleGroupIntervention'
INTERVENTION_FRAMES = (XBR_FRAME, AXLE_GROUP_FRAME)
EBC2_WHEELS = ('FrontLeft', 'FrontRight', 'Rear1Left', 'Rear1Right', 'Rear2Left', 'Rear2Right')
EBC3_WHEELS = EBC2_WHEELS + ('Rear3Left', 'Rear3Right')
DM1_LAMPS = ('ProtectLampStatus', 'AmberWarningLampStatus', 'RedStopLampStatus',
             'MalfunctionIndicatorLampStatus')


class ModulatorMode(enum.IntEnum):
    """ABS modulator (solenoid) state per channel, as sent on the bus (models.md §6).

    BUILD follows the treadle (+1), HOLD keeps the chamber (0), DUMP exhausts it (−1); ERROR is the
    controller's "fault" (−2, mutually exclusive inputs: dump anyway) or a broken/reserved value.
    """

    BUILD = 0
    HOLD = 1
    DUMP = 2
    ERROR = 14
    NOT_AVAILABLE = 15


# J1939 value tables as the standard numbers them: alike in shape by design.
class AbsControllerMode(enum.IntEnum):
    """Operating mode of one ABS controller (models.md §6: on, slow, off)."""

    OFF = 0
    ON = 1
    SLOW = 2
    ERROR = 14
    NOT_AVAILABLE = 15


@dataclass(frozen=True, slots=True)
class WheelSpeeds:
    """Simulated wheel-speed sensors of one frame: ``speed[i]`` (m/s) is hub ``HUBS[hubs[i]]``."""

    hubs: tuple[int, ...]
    speed: tuple[float | None, ...]


@dataclass(frozen=True, slots=True)
class BrakeDemand:
    """Driver's demand: treadle (reference) pressure in Pa (gauge) and the brake switch."""

    treadle_pressure: float | None
    brake_switch: bool | None


@dataclass(frozen=True, slots=True)
class ModulatorCommand:
    """One ABS controller's modulator commands; channel order as :data:`ABS_CHANNELS`."""

    source: int
    modes: tuple[ModulatorMode, ...]
    abs_active: tuple[bool | None, ...]


@dataclass(frozen=True, slots=True)
class AppliedBrakes:
    """Chamber pressure (Pa) and brake torque (N·m, ≥ 0, opposing rotation) at ``HUBS[hubs[i]]``."""

    hubs: tuple[int, ...]
    chamber_pressure: tuple[float | None, ...]
    brake_torque: tuple[float | None, ...]


@dataclass(frozen=True, slots=True)
class AbsStatus:
    """Per-channel ABS status: slip ratio of the sensed wheel (κ ≤ 0, −1 locked), mode, active."""

    source: int
    slip: tuple[float | None, ...]
    modes: tuple[ModulatorMode, ...]
    abs_active: tuple[bool | None, ...]
    controller_mode: AbsControllerMode


@dataclass(frozen=True, slots=True)
class Ebc1:
    """EBC1 subset: brake pedal position as a fraction 0–1; the rest are on/off states."""

    abs_active: bool | None
    brake_pedal_position: float | None
    abs_fully_operational: bool | None
    amber_warning: bool | None
    trailer_abs_active: bool | None


@dataclass(frozen=True, slots=True)
class Hrw:
    """High-resolution wheel speeds, m/s. From the trailer ABS, *front* is its sensed axle (axle 4)."""

    source: int
    front_left: float | None
    front_right: float | None
    rear_left: float | None
    rear_right: float | None


@dataclass(frozen=True, slots=True)
class Ebc2:
    """Front axle speed and relative wheel speeds (wheel − front axle; ±2.17 m/s range), m/s.

    ``relative_speed`` order: front L, front R, rear axle 1 L, R, rear axle 2 L, R.
    """

    front_axle_speed: float | None
    relative_speed: tuple[float | None, ...]


@dataclass(frozen=True, slots=True)
class Ebc3:
    """Brake application pressure per wheel, Pa: front L/R, rear axle 1 L/R, 2 L/R, 3 L/R."""

    application_pressure: tuple[float | None, ...]


@dataclass(frozen=True, slots=True)
class Vdc2:
    """Vehicle dynamics: hand-wheel angle (rad), yaw rate (rad/s), accelerations (m/s²); ISO, left +."""

    steering_wheel_angle: float | None
    yaw_rate: float | None
    lateral_acceleration: float | None
    longitudinal_acceleration: float | None


@dataclass(frozen=True, slots=True)
class Ccvs1:
    """Wheel-based vehicle speed, m/s."""

    wheel_based_vehicle_speed: float | None


@dataclass(frozen=True, slots=True)
class DiagnosticLamps:
    """DM1 lamp states (None = not available)."""

    protect: bool | None = False
    amber_warning: bool | None = False
    red_stop: bool | None = False
    malfunction: bool | None = False


@dataclass(frozen=True, slots=True)
class Dtc:
    """One diagnostic trouble code: SPN (19 bit), FMI (5 bit), occurrence count (0–126, None = n/a)."""

    spn: int
    fmi: int
    occurrence_count: int | None = 1


@dataclass(frozen=True, slots=True)
class Dm1:
    """Active diagnostic trouble codes of one controller."""

    source: int
    lamps: DiagnosticLamps
    faults: tuple[Dtc, ...]


FrameValue = Union[WheelSpeeds, BrakeDemand, ModulatorCommand, AppliedBrakes, AbsStatus, Ebc1, Hrw,
                   Ebc2, Ebc3, Vdc2, Ccvs1, Dm1]


@dataclass(frozen=True, slots=True)
class Decoded:
    """A frame the decoder accepted.

    ``name`` is the DBC message name (also the key of :class:`FrameHealth` counts); ``issues`` lists
    what was flagged but not fatal, e.g. ``'not_available:WheelSpeedL5'`` or ``'counter_skip'``.
    """

    name: str
    source: int
    pgn: int
    time: float
    value: FrameValue
    issues: tuple[str, ...] = ()

