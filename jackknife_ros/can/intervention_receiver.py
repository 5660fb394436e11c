"""The tractor brake controller's view of the stability intervention (no ROS import): is there a
valid request right now, and if not, why.

:class:`InterventionReceiver` takes the XBR and axle-group frames addressed to the brakes from the
configured stability controller and accepts a frame only if everything in it is right: length,
checksum, rolling counter in sequence (+1 modulo 16 on the previous frame; a restart is allowed
after a timeout), and every field valid (:func:`~jackknife_ros.can.intervention.parse_xbr`,
:func:`~jackknife_ros.can.intervention.parse_axle_groups`). A refused frame is counted by reason
and withdraws the current request until a valid frame comes; a request that misses three cycles
(60 ms) times out. Either is a fault, reported by :meth:`InterventionStatus.dtcs` for DM1.

A controller ends an intervention by sending its frames with everything off (XBR override
disabled, every axle group mode none) and then falling silent: that silence is ``idle``, not a
timeout.

Use from a brake controller, once per control period::

    rx = InterventionReceiver()
    for msg in frames:
        if rx.handles(msg.arbitration_id, msg.is_extended_id):
            rx.receive(msg, now)
    st = rx.status(now)
    limits = st.axle_groups.request      # AxleGroupIntervention or None: driver's demand
    xbr = st.xbr.request                 # ExternalBrakeRequest or None: no external braking
    dm1_faults = st.dtcs()

Times are the caller's (simulation time works); nothing here reads the wall clock.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Callable, Mapping

import can

from jackknife_ros.can.database import FrameLayout, J1939Database, load_database
from jackknife_ros.can.groups import AXLE_GROUP_FRAME, XBR_FRAME, Dtc
from jackknife_ros.can.health import BAD_CHECKSUM, COUNTER_REPEAT, COUNTER_SKIP, WRONG_DLC
from jackknife_ros.can.ids import MISSED_CYCLES_FOR_TIMEOUT, SA_STABILITY, SA_TRACTOR_ABS, xbr_checksum
from jackknife_ros.can.intervention import (
    AxleGroupIntervention,
    ExternalBrakeRequest,
    InterventionValue,
    intervention_id,
    parse_axle_groups,
    parse_xbr,
)

# States of one frame's request.
ACTIVE = 'active'        #: a valid request that asks for something
IDLE = 'idle'            #: no request, and that is fine (none sent, or withdrawn)
TIMEOUT = 'timeout'      #: an active request (or a refused frame) was not followed up in 3 cycles
REJECTED = 'rejected'    #: the last frame was refused; no request until a valid one
FAULT_STATES = frozenset({TIMEOUT, REJECTED})
NEVER_RECEIVED = 'never_received'
WITHDRAWN = 'withdrawn'

#: DM1 SPN of each frame's faults: XBR's external acceleration demand, and the first SPN J1939
#: leaves to manufacturers for the project's axle-group frame.
FRAME_SPN = {XBR_FRAME: 2920, AXLE_GROUP_FRAME: 520192}
FMI_ABNORMAL_UPDATE_RATE = 9     #: J1939 FMI for a timeout
FMI_NETWORK_DATA_IN_ERROR = 19   #: J1939 FMI for a refused frame


@dataclass(frozen=True, slots=True)
class Verdict:
    """What became of one received frame: accepted with its value, or refused and why."""

    frame: str
    accepted: bool
    value: InterventionValue | None = None
    reason: str = ''


@dataclass(frozen=True, slots=True)
class FrameStatus:
    """One frame's request at a given time. ``request`` is set only in state :data:`ACTIVE`."""

    frame: str
    state: str
    reason: str = ''
    request: InterventionValue | None = None
    last_valid: float = math.nan
    occurrences: int = 0

    @property
    def fault(self) -> bool:
        return self.state in FAULT_STATES

    def dtc(self) -> Dtc | None:
        """The DM1 trouble code of a fault (SPN per :data:`FRAME_SPN`), else ``None``."""
        if not self.fault:
            return None
        fmi = FMI_ABNORMAL_UPDATE_RATE if self.state == TIMEOUT else FMI_NETWORK_DATA_IN_ERROR
        return Dtc(FRAME_SPN[self.frame], fmi, min(max(self.occurrences, 1), 126))


@dataclass(frozen=True, slots=True)
class InterventionStatus:
    """Both frames' requests at a given time."""

    xbr: FrameStatus
    axle_groups: FrameStatus

    @property
    def xbr_request(self) -> ExternalBrakeRequest | None:
        r = self.xbr.request
        return r if isinstance(r, ExternalBrakeRequest) else None

    @property
    def axle_group_request(self) -> AxleGroupIntervention | None:
        r = self.axle_groups.request
        return r if isinstance(r, AxleGroupIntervention) else None

    @property
    def faults(self) -> tuple[FrameStatus, ...]:
        return tuple(s for s in (self.xbr, self.axle_groups) if s.fault)

    def dtcs(self) -> tuple[Dtc, ...]:
        return tuple(d for d in (s.dtc() for s in self.faults) if d is not None)


@dataclass(slots=True)
class _Track:
    """What one frame's receiver remembers."""

    layout: FrameLayout
    parse: Callable[[FrameLayout, Mapping[str, int]], InterventionValue | str]
    window: float
    value: InterventionValue | None = None
    value_time: float = math.nan
    rejection: str = ''
    rejection_time: float = math.nan
    counter: int | None = None
    counter_time: float = math.nan
    timed_out: bool = False
    faults: int = 0


class InterventionReceiver:
    """Strict receiver of the intervention frames ``source`` → ``brakes`` (priority ignored).

    :attr:`counts` holds ``'<frame>.accepted'``, ``'<frame>.<reason>'`` (reason without the
    field, e.g. ``'XBR.reserved_value'``) and ``'<frame>.timeout'``.
    """

    def __init__(self, database: J1939Database | None = None, *, source: int = SA_STABILITY,
                 brakes: int = SA_TRACTOR_ABS) -> None:
        db = database or load_database()
        self.counts: Counter[str] = Counter()
        self._tracks: dict[int, _Track] = {}
        for name, parse in ((XBR_FRAME, parse_xbr), (AXLE_GROUP_FRAME, parse_axle_groups)):
            lay = db.layout(name)
            if lay.period is None:
                raise ValueError(f'{name} needs a cycle time in {db.path}')
            key = intervention_id(name, source, brakes, db) & 0x03FFFFFF
            self._tracks[key] = _Track(lay, parse, MISSED_CYCLES_FOR_TIMEOUT * lay.period)

    def handles(self, arbitration_id: int, is_extended_id: bool = True) -> bool:
        """True for an intervention frame from the configured controller to these brakes."""
        return is_extended_id and (arbitration_id & 0x03FFFFFF) in self._tracks

    def receive(self, msg: can.Message, now: float) -> Verdict | None:
        """Take a python-can message at caller time ``now`` (s); ``None`` if it is not ours."""
        if msg.is_error_frame or msg.is_remote_frame or not self.handles(msg.arbitration_id,
                                                                          msg.is_extended_id):
            return None
        return self.receive_frame(msg.arbitration_id, bytes(msg.data), now)

    def receive_frame(self, arbitration_id: int, data: bytes, now: float) -> Verdict | None:
        """Take raw id + payload at caller time ``now`` (s); ``None`` if it is not ours."""
        track = self._tracks.get(arbitration_id & 0x03FFFFFF)
        if track is None:
            return None
        lay = track.layout
        if len(data) != lay.length:
            return self._refuse(track, WRONG_DLC, now)
        raw = lay.unpack(data)
        counter = raw[lay.counter]
        if raw[lay.checksum] != xbr_checksum(data, counter, arbitration_id):
            return self._refuse(track, BAD_CHECKSUM, now)   # its counter cannot be trusted either
        out_of_sequence = self._sequence(track, counter, now)
        if out_of_sequence:
            return self._refuse(track, out_of_sequence, now)
        value = track.parse(lay, raw)
        if isinstance(value, str):
            return self._refuse(track, value, now)
        track.value, track.value_time = value, now
        track.rejection, track.timed_out = '', False
        self.counts[f'{lay.name}.accepted'] += 1
        return Verdict(lay.name, True, value)

    def status(self, now: float) -> InterventionStatus:
        """Both frames' requests at ``now`` (s); counts each new timeout."""
        xbr, axle = (self._status(t, now) for t in self._tracks.values())
        return InterventionStatus(xbr, axle)

    # -- internals ---------------------------------------------------------------------------
    @staticmethod
    def _sequence(track: _Track, counter: int, now: float) -> str:
        """'' if ``counter`` follows the previous frame's (or a sequence may restart)."""
        prev, t_prev = track.counter, track.counter_time
        track.counter, track.counter_time = counter, now
        if prev is None or now - t_prev > track.window:
            return ''
        if counter == prev:
            return COUNTER_REPEAT
        return '' if counter == (prev + 1) & 0x0F else COUNTER_SKIP

    def _refuse(self, track: _Track, reason: str, now: float) -> Verdict:
        track.rejection, track.rejection_time = reason, now
        track.faults += 1
        self.counts[f'{track.layout.name}.{reason.split(":")[0]}'] += 1
        return Verdict(track.layout.name, False, reason=reason)

    def _status(self, track: _Track, now: float) -> FrameStatus:
        name, value = track.layout.name, track.value
        if track.rejection and now - track.rejection_time <= track.window:
            return FrameStatus(name, REJECTED, track.rejection, None, track.value_time, track.faults)
        silent = math.isnan(track.value_time) or now - track.value_time > track.window
        if track.rejection or (silent and value is not None and value.active):
            if not track.timed_out:
                track.timed_out = True
                track.faults += 1
                self.counts[f'{name}.{TIMEOUT}'] += 1
            return FrameStatus(name, TIMEOUT, TIMEOUT, None, track.value_time, track.faults)
        if value is None:
            return FrameStatus(name, IDLE, NEVER_RECEIVED)
        if silent or not value.active:
            return FrameStatus(name, IDLE, WITHDRAWN, None, track.value_time, track.faults)
        return FrameStatus(name, ACTIVE, '', value, track.value_time, track.faults)
