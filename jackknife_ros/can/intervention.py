"""Stability intervention frames (spec ``can.md`` "Stability intervention"): XBR and the axle-group
intervention, from the stability controller (0xFD) to the tractor brakes (0x0B).

* Values: :class:`ExternalBrakeRequest` (XBR, PGN 1024: an acceleration demand and how to combine it
  with the driver's) and :class:`AxleGroupIntervention` (proprietary A: per axle group the brake
  pressure allowed as a fraction of the driver's demand, and a mode none / limit / release).
* :class:`InterventionEncoder`: the controller's side; rolling counter and checksum per frame.
  A value that cannot be sent honestly (NaN, out of range, an active request without a demand)
  raises ``ValueError``: a safety frame is never sent as "whatever fits".
* :func:`parse_xbr` / :func:`parse_axle_groups`: the strict reading of one frame's raw fields,
  a value or the reason it is refused. The receiver's state (counter sequence, timeouts) is in
  :mod:`jackknife_ros.can.intervention_receiver`.

Units: m/s² (negative brakes), fractions 0–1 instead of %.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Mapping, Union

import can

from jackknife_ros.can.database import FrameLayout, J1939Database, load_database, screen
from jackknife_ros.can.groups import AXLE_GROUP_FRAME, INTERVENTION_FRAMES, XBR_FRAME
from jackknife_ros.can.health import ERROR_VALUE, NOT_AVAILABLE, RESERVED_VALUE
from jackknife_ros.can.ids import SA_STABILITY, SA_TRACTOR_ABS, pack_id, xbr_checksum

#: Priority both frames are sent with (can.md); receivers ignore it.
INTERVENTION_PRIORITY = 3


class XbrControlMode(enum.IntEnum):
    """SPN 2916: how the external demand combines with the driver's (11 is not defined)."""

    OVERRIDE_DISABLED = 0   #: no external request
    ADDITION = 1            #: the demand is added to the driver's
    MAXIMUM = 2             #: the stronger braking of driver and demand


class XbrEbiMode(enum.IntEnum):
    """SPN 2914: whether endurance brakes (retarder) may be blended in (11 is not defined)."""

    NO_ENDURANCE_BRAKE_INTEGRATION = 0
    ONLY_ENDURANCE_BRAKES = 1
    ENDURANCE_BRAKE_INTEGRATION_ALLOWED = 2


# J1939 value tables as the standard numbers them: alike in shape by design.
class XbrPriority(enum.IntEnum):
    """SPN 2915: the request's priority among external requesters (all four values valid)."""

    HIGHEST = 0
    HIGH = 1
    MEDIUM = 2
    LOW = 3


@dataclass(frozen=True, slots=True)
class ExternalBrakeRequest:
    """XBR: ``acceleration_demand`` m/s² (negative = braking; ``None`` only with override
    disabled), ``urgency`` 0–1 (how fast the brakes should follow; ``None`` only with override
    disabled)."""

    control_mode: XbrControlMode = XbrControlMode.OVERRIDE_DISABLED
    acceleration_demand: float | None = None
    urgency: float | None = None
    priority: XbrPriority = XbrPriority.HIGHEST
    ebi_mode: XbrEbiMode = XbrEbiMode.NO_ENDURANCE_BRAKE_INTEGRATION

    @property
    def active(self) -> bool:
        return self.control_mode != XbrControlMode.OVERRIDE_DISABLED


class AxleGroup(enum.IntEnum):
    """The three axle groups an intervention acts on."""

    STEER = 0     #: axle 1
    DRIVE = 1     #: drive tandem, axles 2-3
    TRAILER = 2   #: trailer tandem, axles 4-5


#: Hub indices (``ids.HUBS``) of each axle group.
AXLE_GROUP_HUBS: Mapping[AxleGroup, tuple[int, ...]] = {
    AxleGroup.STEER: (0, 1), AxleGroup.DRIVE: (2, 3, 4, 5), AxleGroup.TRAILER: (6, 7, 8, 9)}


class AxleGroupMode(enum.IntEnum):
    """What an intervention does to one axle group's brake pressure."""

    NONE = 0      #: the driver's demand
    LIMIT = 1     #: at most ``allowed_fraction`` of the driver's demand
    RELEASE = 2   #: chambers exhausted


@dataclass(frozen=True, slots=True)
class AxleGroupCommand:
    """One axle group's command; ``allowed_fraction`` 0–1 of the driver's demand (``None``: no
    limit), read in :attr:`AxleGroupMode.LIMIT` only."""

    mode: AxleGroupMode = AxleGroupMode.NONE
    allowed_fraction: float | None = None

    def allowed_pressure(self, driver_pressure: float) -> float:
        """The brake pressure (Pa, gauge) this command allows when the driver asks
        ``driver_pressure``: never more than the driver's."""
        if self.mode == AxleGroupMode.RELEASE:
            return 0.0
        if self.mode == AxleGroupMode.LIMIT and self.allowed_fraction is not None:
            return self.allowed_fraction * driver_pressure
        return driver_pressure


@dataclass(frozen=True, slots=True)
class AxleGroupIntervention:
    """Per axle group command of one intervention frame."""

    steer: AxleGroupCommand = field(default_factory=AxleGroupCommand)
    drive: AxleGroupCommand = field(default_factory=AxleGroupCommand)
    trailer: AxleGroupCommand = field(default_factory=AxleGroupCommand)

    def command(self, group: AxleGroup) -> AxleGroupCommand:
        return (self.steer, self.drive, self.trailer)[group]

    @property
    def active(self) -> bool:
        return any(c.mode != AxleGroupMode.NONE for c in (self.steer, self.drive, self.trailer))


InterventionValue = Union[ExternalBrakeRequest, AxleGroupIntervention]
#: Signal-name prefix of each axle group in the DBC.
_GROUP_PREFIX = {AxleGroup.STEER: 'Steer', AxleGroup.DRIVE: 'Drive', AxleGroup.TRAILER: 'Trailer'}


def intervention_id(name: str, source: int = SA_STABILITY, brakes: int = SA_TRACTOR_ABS,
                    database: J1939Database | None = None) -> int:
    """29-bit identifier of intervention frame ``name`` from ``source`` to ``brakes``."""
    return pack_id(INTERVENTION_PRIORITY, (database or load_database()).layout(name).pgn, source, brakes)


# --------------------------------------------------------------------------------------------------
# Strict reading: a value or the reason it is refused

def _measured(lay: FrameLayout, name: str, raw: Mapping[str, int],
              required: bool) -> tuple[float | None, str | None]:
    """A measured field, or why not: error and reserved values always, "not available" when the
    request needs the value."""
    value, issue = screen(lay.by_name[name], raw[name])
    if issue in (ERROR_VALUE, RESERVED_VALUE) or (issue == NOT_AVAILABLE and required):
        return None, f'{issue}:{name}'
    return value, None


def parse_xbr(lay: FrameLayout, raw: Mapping[str, int]) -> ExternalBrakeRequest | str:
    """XBR from its raw fields (``scaling=False``), or the reason (``'reserved_value:ControlMode'``)."""
    if raw['ControlMode'] > XbrControlMode.MAXIMUM:
        return f'{RESERVED_VALUE}:ControlMode'
    if raw['EBIMode'] > XbrEbiMode.ENDURANCE_BRAKE_INTEGRATION_ALLOWED:
        return f'{RESERVED_VALUE}:EBIMode'
    mode = XbrControlMode(raw['ControlMode'])
    active = mode != XbrControlMode.OVERRIDE_DISABLED
    demand, why = _measured(lay, 'ExternalAccelerationDemand', raw, required=active)
    if why is not None:
        return why
    urgency, why = _measured(lay, 'Urgency', raw, required=active)
    if why is not None:
        return why
    return ExternalBrakeRequest(mode, demand, urgency, XbrPriority(raw['Priority']),
                                XbrEbiMode(raw['EBIMode']))


def parse_axle_groups(lay: FrameLayout, raw: Mapping[str, int]) -> AxleGroupIntervention | str:
    """Axle-group intervention from its raw fields, or the reason (``'error_value:DriveMode'``)."""
    commands = []
    for group, prefix in _GROUP_PREFIX.items():
        mode = raw[f'{prefix}Mode']
        if mode > AxleGroupMode.RELEASE:
            issue = {14: ERROR_VALUE, 15: NOT_AVAILABLE}.get(mode, RESERVED_VALUE)
            return f'{issue}:{prefix}Mode'
        fraction, why = _measured(lay, f'{prefix}AllowedFraction', raw, required=False)
        if why is not None:
            return why
        commands.append(AxleGroupCommand(AxleGroupMode(mode), fraction))
    return AxleGroupIntervention(*commands)


# --------------------------------------------------------------------------------------------------
# The stability controller's side

class InterventionEncoder:
    """Builds the two intervention frames from ``source`` to the tractor brakes; keeps one rolling
    counter per frame. Unused bits go out as ones."""

    def __init__(self, database: J1939Database | None = None, *, source: int = SA_STABILITY,
                 brakes: int = SA_TRACTOR_ABS) -> None:
        self.database = database or load_database()
        self._ids = {n: intervention_id(n, source, brakes, self.database) for n in INTERVENTION_FRAMES}
        self._counters = {n: -1 for n in INTERVENTION_FRAMES}

    def encode_xbr(self, request: ExternalBrakeRequest) -> can.Message:
        """:raises ValueError: an active request without a finite demand in ±15.687 m/s² and an
            urgency in 0–1, or a value out of range."""
        lay = self.database.layout(XBR_FRAME)
        raw = {'ControlMode': int(XbrControlMode(request.control_mode)),
               'EBIMode': int(XbrEbiMode(request.ebi_mode)),
               'Priority': int(XbrPriority(request.priority)),
               'ExternalAccelerationDemand': self._raw(lay, 'ExternalAccelerationDemand',
                                                       request.acceleration_demand, request.active),
               'Urgency': self._raw(lay, 'Urgency', request.urgency, request.active)}
        return self._frame(lay, raw)

    def encode_axle_groups(self, intervention: AxleGroupIntervention) -> can.Message:
        """:raises ValueError: a fraction outside 0–1."""
        lay = self.database.layout(AXLE_GROUP_FRAME)
        raw = {}
        for group, prefix in _GROUP_PREFIX.items():
            cmd = intervention.command(group)
            raw[f'{prefix}Mode'] = int(AxleGroupMode(cmd.mode))
            raw[f'{prefix}AllowedFraction'] = self._raw(lay, f'{prefix}AllowedFraction',
                                                        cmd.allowed_fraction, False)
        return self._frame(lay, raw)

    @staticmethod
    def _raw(lay: FrameLayout, name: str, value: float | None, required: bool) -> int:
        sig = lay.by_name[name]
        if value is None:
            if required:
                raise ValueError(f'{lay.name}.{name}: an active request needs a value')
            return (1 << sig.length) - 1
        x = (float(value) / sig.si - sig.offset) / sig.scale
        if not (math.isfinite(x) and sig.raw_min - 0.5 <= x < sig.raw_max + 0.5):
            lo, hi = ((r * sig.scale + sig.offset) * sig.si for r in (sig.raw_min, sig.raw_max))
            raise ValueError(f'{lay.name}.{name}: {value!r} outside {lo:g}..{hi:g}')
        return min(max(round(x), sig.raw_min), sig.raw_max)

    def _frame(self, lay: FrameLayout, raw: dict[str, int]) -> can.Message:
        counter = self._counters[lay.name] = (self._counters[lay.name] + 1) & 0x0F
        raw.update({lay.counter: counter, lay.checksum: 0})
        data = bytearray(lay.message.encode(raw, scaling=False, padding=True, strict=False))
        ident = self._ids[lay.name]
        data[7] = (xbr_checksum(data, counter, ident) << 4) | counter
        return can.Message(arbitration_id=ident, data=data, is_extended_id=True)
