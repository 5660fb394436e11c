"""Received frames to domain values: :class:`J1939Decoder` (checks, screening, TP.BAM reassembly).

The decoder never raises on bus input: a frame it cannot trust is counted in its
:class:`~jackknife_ros.can.health.FrameHealth` by reason and ``decode`` returns ``None``. It is not
thread-safe; use one per thread.

Typical node code::

    dec = J1939Decoder()
    dec.health.expect(frames_from(SA_PLANT), now=t)
    for msg in endpoint.drain():
        d = dec.decode(msg, now=t)
        if d is not None and isinstance(d.value, BrakeDemand):
            ...
    stale = dec.health.stale(now=t)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import can
from cantools.database.errors import DecodeError

from jackknife_ros.can.database import FrameLayout, J1939Database, load_database, screen
# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.can.groups import (
    ABS_STATUS_FRAMES,
    APPLIED_FRAMES,
    DM1_LAMPS,
    DM1_NAMES,
    EBC2_WHEELS,
    EBC3_WHEELS,
    HRW_FRAMES,
    MODULATOR_COMMAND_FRAMES,
    WHEEL_SPEED_FRAMES,
    AbsControllerMode,
    AbsStatus,
    AppliedBrakes,
    BrakeDemand,
    Ccvs1,
    Decoded,
    DiagnosticLamps,
    Dm1,
    Dtc,
    Ebc1,
    Ebc2,
    Ebc3,
    FrameValue,
    Hrw,
    ModulatorCommand,
    ModulatorMode,
    Vdc2,
    WheelSpeeds,
)
from jackknife_ros.can.health import (
    BAD_CHECKSUM,
    BUS,
    COUNTER_REPEAT,
    COUNTER_SKIP,
    ERROR_FRAME,
    NOT_AVAILABLE,
    TRANSPORT_ERROR,
    WRONG_DLC,
    FrameHealth,
)
from jackknife_ros.can.ids import (
    ABS_CHANNELS,
    ADDRESS_GLOBAL,
    ADDRESS_MAX,
    BAM_MAX_SIZE,
    BAM_PACKET_TIMEOUT,
    HUBS,
    MISSED_CYCLES_FOR_TIMEOUT,
    PGN_DM1,
    PGN_TP_CM,
    PGN_TP_DT,
    TP_BAM,
    group_key,
    xbr_checksum,
)


def _id_key(arbitration_id: int, is_extended_id: bool = True) -> str:
    """Identifier as tallied: ``0x18FEF100`` (29 bit) or ``0x123`` (11 bit)."""
    return f'0x{arbitration_id:08X}' if is_extended_id else f'0x{arbitration_id:03X}'


@dataclass(slots=True)
class _BamSession:
    pgn: int
    size: int
    packets: int
    next_seq: int
    last_time: float
    data: bytearray


Builder = Callable[[Mapping[str, Any], int], FrameValue]


def _builder(lay: FrameLayout) -> Builder | None:
    """The function that turns one frame's screened signals and its sender's address into its
    domain value (None: no domain type for this frame).

    Signal names are resolved here, once per frame type, not on every frame. The role (tractor or
    trailer ABS: how many channels, which hubs) is the DBC message's; the address is the sender's.
    """
    name, role = lay.name, lay.source

    def pick(*keys: str) -> Callable[[Mapping[str, Any]], tuple[Any, ...]]:
        return lambda v: tuple(v[k] for k in keys)

    if name in WHEEL_SPEED_FRAMES:
        hubs = WHEEL_SPEED_FRAMES[name]
        speed = pick(*(f'WheelSpeed{HUBS[h]}' for h in hubs))
        return lambda v, sa: WheelSpeeds(hubs, speed(v))
    if name in APPLIED_FRAMES:
        hubs = APPLIED_FRAMES[name]
        pressure = pick(*(f'ChamberPressure{HUBS[h]}' for h in hubs))
        torque = pick(*(f'BrakeTorque{HUBS[h]}' for h in hubs))
        return lambda v, sa: AppliedBrakes(hubs, pressure(v), torque(v))
    if name == 'BrakeDemand':
        return lambda v, sa: BrakeDemand(v['TreadlePressure'], v['BrakeSwitch'])
    channels = range(1, ABS_CHANNELS.get(role, 0) + 1)
    modes = pick(*(f'ModeChannel{i}' for i in channels))
    active = pick(*(f'ABSActiveChannel{i}' for i in channels))
    if name == MODULATOR_COMMAND_FRAMES.get(role):
        return lambda v, sa: ModulatorCommand(sa, tuple(map(ModulatorMode, modes(v))), active(v))
    if name == ABS_STATUS_FRAMES.get(role):
        slip = pick(*(f'SlipChannel{i}' for i in channels))
        return lambda v, sa: AbsStatus(sa, slip(v), tuple(map(ModulatorMode, modes(v))), active(v),
                                       AbsControllerMode(v['ControllerMode']))
    if name == HRW_FRAMES.get(role):
        return lambda v, sa: Hrw(sa, v['FrontAxleLeftWheelSpeed'], v['FrontAxleRightWheelSpeed'],
                                 v.get('RearAxleLeftWheelSpeed'), v.get('RearAxleRightWheelSpeed'))
    if name == 'EBC1':
        return lambda v, sa: Ebc1(v['ABSActive'], v['BrakePedalPosition'], v['ABSFullyOperational'],
                                  v['ABSAmberWarning'], v['TrailerABSStatus'])
    if name == 'EBC2':
        relative = pick(*(f'RelativeSpeed{w}' for w in EBC2_WHEELS))
        return lambda v, sa: Ebc2(v['FrontAxleSpeed'], relative(v))
    if name == 'EBC3':
        pressures = pick(*(f'ApplicationPressure{w}' for w in EBC3_WHEELS))
        return lambda v, sa: Ebc3(pressures(v))
    if name == 'VDC2':
        return lambda v, sa: Vdc2(v['SteeringWheelAngle'], v['YawRate'], v['LateralAcceleration'],
                                  v['LongitudinalAcceleration'])
    if name == 'CCVS1':
        return lambda v, sa: Ccvs1(v['WheelBasedVehicleSpeed'])
    return None


def readable_frames(database: J1939Database) -> tuple[str, ...]:
    """Names of the DBC frames :class:`J1939Decoder` turns into domain values."""
    return tuple(n for n in database.frame_names
                 if n in DM1_NAMES or _builder(database.layout(n)) is not None)


def bind_sources(database: J1939Database,
                 sources: Mapping[str, Sequence[int]] | None = None) -> dict[str, tuple[int, ...]]:
    """Accepted source addresses per readable frame: the DBC's sender unless ``sources`` names
    others (most preferred first; empty: the frame is not read).

    :raises ValueError: an unknown or unreadable frame name, an address outside 0–253 (0xFE is the
        null address, 0xFF global), or one address bound to two frames of the same PGN.
    """
    readable = readable_frames(database)
    given = dict(sources or {})
    for name in given:
        if name not in readable:
            raise ValueError(f'frame {name!r} is not one the decoder reads '
                             f'(known: {", ".join(readable)})')
    bound: dict[str, tuple[int, ...]] = {}
    owner: dict[int, str] = {}
    for name in readable:
        lay = database.layout(name)
        sas = tuple(given.get(name, (lay.source,)))
        for sa in sas:
            if isinstance(sa, bool) or not isinstance(sa, int) or not 0 <= sa <= ADDRESS_MAX:
                raise ValueError(f'{name}: source address must be an integer 0-{ADDRESS_MAX}, '
                                 f'got {sa!r}')
            key = group_key(lay.frame_id) | sa
            if owner.setdefault(key, name) != name:
                raise ValueError(f'source address {sa:#04x} is given to both {owner[key]} and '
                                 f'{name} (same PGN {lay.pgn:#06x})')
        if len(set(sas)) != len(sas):
            raise ValueError(f'{name}: source address listed twice in {[hex(a) for a in sas]}')
        bound[name] = sas
    return bound


class J1939Decoder:
    """Turns received frames into :class:`Decoded` values; never raises on bus input.

    A frame is matched by its parameter group (PGN, and destination for PDU1) and its sender's
    source address, never by priority: ``sources`` maps a frame name to the addresses accepted for
    it (see :func:`bind_sources`; default the DBC's sender), as a J1939 consumer takes a group's
    sender from configuration. Traffic it does not read goes to ``health.unknown``, not to the
    problems.

    Checks in order: error/remote frame, 29-bit id, bound id, DLC, checksum, rolling counter, raw
    value screening. A counter *repeat* (same counter twice: a stuck sender) drops the frame; a
    *skip* (frames lost) keeps it and flags ``counter_skip``. The counter check runs per sender and
    restarts after a timeout, so the first frame after a gap is not a skip.
    """

    def __init__(self, database: J1939Database | None = None,
                 sources: Mapping[str, Sequence[int]] | None = None) -> None:
        self.database = database or load_database()
        self.health = FrameHealth({n: self.database.period(n) for n in self.database.frame_names})
        #: Accepted source addresses per frame name, most preferred first.
        self.sources = bind_sources(self.database, sources)
        self._counters: dict[tuple[str, int], tuple[int, float]] = {}
        self._bam: dict[int, _BamSession] = {}
        self._foreign_bam: set[int] = set()
        self._builders: dict[str, Builder] = {}
        self._bound: dict[int, FrameLayout] = {}
        self._dm1: dict[int, FrameLayout] = {}
        for name, sas in self.sources.items():
            lay = self.database.layout(name)
            build = _builder(lay)
            if build is not None:
                self._builders[name] = build
            for sa in sas:
                self._bound[group_key(lay.frame_id) | sa] = lay
                if name in DM1_NAMES:
                    self._dm1[sa] = lay

    def decode(self, msg: can.Message, now: float) -> Decoded | None:
        """Decode a python-can message received at caller time ``now`` (s)."""
        if msg.is_error_frame:
            self.health.count(BUS, ERROR_FRAME)
            return None
        if msg.is_remote_frame:   # J1939 requests data with the request PGN, not remote frames
            self.health.unknown.add(f'{_id_key(msg.arbitration_id, msg.is_extended_id)} RTR')
            return None
        return self.decode_frame(msg.arbitration_id, bytes(msg.data), now,
                                 is_extended_id=msg.is_extended_id)

    def decode_frame(self, arbitration_id: int, data: bytes, now: float, *,
                     is_extended_id: bool = True) -> Decoded | None:
        """Decode raw id + payload (e.g. read from a log) at caller time ``now`` (s)."""
        if not is_extended_id or not 0 <= arbitration_id <= 0x1FFFFFFF:
            self.health.unknown.add(_id_key(arbitration_id, is_extended_id))
            return None
        pf = (arbitration_id >> 16) & 0xFF
        if pf in (PGN_TP_CM >> 8, PGN_TP_DT >> 8):
            return self._transport(arbitration_id, data, now)
        lay = self._bound.get(arbitration_id & 0x03FFFFFF)
        if lay is None:
            self.health.unknown.add(_id_key(arbitration_id))
            return None
        if len(data) != lay.length:
            self.health.count(lay.name, WRONG_DLC)
            return None
        try:
            raw = lay.message.decode(data, decode_choices=False, scaling=False)
        except (DecodeError, ValueError):
            self.health.count(lay.name, WRONG_DLC)
            return None
        source = arbitration_id & 0xFF
        issues: list[str] = []
        if lay.checksum is not None:
            counter = raw[lay.counter]
            if raw[lay.checksum] != xbr_checksum(data, counter, arbitration_id):
                self.health.count(lay.name, BAD_CHECKSUM)
                return None
            verdict = self._check_counter(lay, source, counter, now)
            if verdict == COUNTER_REPEAT:
                self.health.count(lay.name, COUNTER_REPEAT)
                return None
            if verdict is not None:
                self.health.count(lay.name, verdict)
                issues.append(verdict)
        if lay.name in DM1_NAMES:
            value = self._dm1_value(lay, source, data, issues)
        else:
            value = self._builders[lay.name](self._screen_all(lay, raw, issues), source)
        self.health.seen(lay.name, now)
        return Decoded(lay.name, source, lay.pgn, now, value, tuple(issues))

    # -- helpers -----------------------------------------------------------------------------
    def _screen_all(self, lay: FrameLayout, raw: Mapping[str, int], issues: list[str]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for sig in lay.signals:
            value, issue = screen(sig, raw[sig.name])
            out[sig.name] = value
            if issue is not None:
                self.health.count(lay.name, issue)
                issues.append(f'{issue}:{sig.name}')
        return out

    def _check_counter(self, lay: FrameLayout, source: int, counter: int, now: float) -> str | None:
        prev = self._counters.get((lay.name, source))
        self._counters[lay.name, source] = (counter, now)
        if prev is None:
            return None
        last, t_last = prev
        if lay.period is not None and now - t_last > MISSED_CYCLES_FOR_TIMEOUT * lay.period:
            return None
        if counter == last:
            return COUNTER_REPEAT
        if counter != (last + 1) & 0x0F:
            return COUNTER_SKIP
        return None

    def _dm1_value(self, lay: FrameLayout, source: int, payload: bytes, issues: list[str]) -> Dm1:
        """DM1 from a single frame (8 bytes) or a reassembled BAM payload (2 + 4·n bytes)."""
        n = max(1, (len(payload) - 2) // 4)
        faults = []
        lamps: DiagnosticLamps | None = None
        for i in range(n):
            window = payload[:2] + payload[2 + 4 * i:6 + 4 * i] + b'\xff\xff'
            raw = lay.message.decode(window, decode_choices=False, scaling=False)
            if lamps is None:
                states = [self._screen_lamp(lay, raw, k, issues) for k in DM1_LAMPS]
                lamps = DiagnosticLamps(*states)
            spn = raw['DTC1_SPN'] | raw['DTC1_SPN_High'] << 16
            fmi, oc = raw['DTC1_FMI'], raw['DTC1_OccurrenceCount']
            if spn == 0 and fmi == 0 and oc == 0:
                continue  # "no active fault" pattern
            if spn == (1 << 19) - 1:
                self.health.count(lay.name, NOT_AVAILABLE)
                issues.append(f'{NOT_AVAILABLE}:DTC{i + 1}')
                continue
            faults.append(Dtc(spn, fmi, None if oc == 127 else oc))
        assert lamps is not None
        return Dm1(source, lamps, tuple(faults))

    def _screen_lamp(self, lay: FrameLayout, raw: Mapping[str, int], name: str,
                     issues: list[str]) -> bool | None:
        value, issue = screen(lay.by_name[name], raw[name])
        if issue is not None:
            self.health.count(lay.name, issue)
            issues.append(f'{issue}:{name}')
        return value

    def _transport(self, arbitration_id: int, data: bytes, now: float) -> Decoded | None:
        """TP.BAM reassembly of the DM1s this decoder reads.

        Connection-mode sessions (RTS/CTS, addressed: between other nodes, as this decoder claims
        no address) and broadcasts of other groups or from other senders are foreign traffic.
        """
        pf = (arbitration_id >> 16) & 0xFF
        da = (arbitration_id >> 8) & 0xFF
        sa = arbitration_id & 0xFF
        if da != ADDRESS_GLOBAL or sa not in self._dm1:
            self.health.unknown.add(_id_key(arbitration_id))
            return None
        frame = 'TP.CM' if pf == PGN_TP_CM >> 8 else 'TP.DT'
        if len(data) != 8:
            self.health.count(frame, WRONG_DLC)
            return None
        if frame == 'TP.CM':
            return self._announce(arbitration_id, data, now)
        session = self._bam.get(sa)
        if session is None:
            if sa in self._foreign_bam:
                self.health.unknown.add(_id_key(arbitration_id))
            else:
                self.health.count(frame, TRANSPORT_ERROR)  # data without an announcement
            return None
        if data[0] != session.next_seq or now - session.last_time > BAM_PACKET_TIMEOUT:
            self.health.count(frame, TRANSPORT_ERROR)
            del self._bam[sa]
            return None
        session.data += data[1:]
        session.next_seq += 1
        session.last_time = now
        if data[0] < session.packets:
            return None
        del self._bam[sa]
        payload = bytes(session.data[:session.size])
        lay = self._dm1[sa]
        if (len(payload) - 2) % 4:
            self.health.count(lay.name, TRANSPORT_ERROR)
            return None
        issues: list[str] = []
        value = self._dm1_value(lay, sa, payload, issues)
        self.health.seen(lay.name, now)
        return Decoded(lay.name, sa, PGN_DM1, now, value, tuple(issues))

    def _announce(self, arbitration_id: int, data: bytes, now: float) -> None:
        """A TP.CM broadcast from a DM1 sender: opens a session if it announces a DM1."""
        sa = arbitration_id & 0xFF
        self._foreign_bam.discard(sa)
        if data[0] != TP_BAM:   # the only connection-management message sent to global
            self.health.count('TP.CM', TRANSPORT_ERROR)
            return None
        size, packets = data[1] | data[2] << 8, data[3]
        pgn = data[5] | data[6] << 8 | data[7] << 16
        if sa in self._bam:
            self.health.count('TP.CM', TRANSPORT_ERROR)  # previous transfer never completed
            del self._bam[sa]
        if not (8 < size <= BAM_MAX_SIZE and packets == -(-size // 7)):
            self.health.count('TP.CM', TRANSPORT_ERROR)
            return None
        if pgn != PGN_DM1:
            self._foreign_bam.add(sa)
            self.health.unknown.add(f'{_id_key(arbitration_id)} BAM PGN 0x{pgn:05X}')
            return None
        self._bam[sa] = _BamSession(pgn, size, packets, 1, now, bytearray())
        return None
