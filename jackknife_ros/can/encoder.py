"""Frames from SI values: :class:`J1939Encoder` (rolling counters, checksums, saturation, TP.BAM).

Encoders raise ``ValueError`` for a programming error (wrong number of hubs, unknown source); bus
values never raise: ``None`` goes out as "not available", NaN/inf as the J1939 error indicator, and
finite values outside a signal's range saturate (a sensor's range), counted in ``saturated``.
"""
from __future__ import annotations

import enum
import math
from collections import Counter
from typing import Any, Mapping, Sequence

import can

from jackknife_ros.can.database import (
    MEASURED,
    STATE,
    FrameLayout,
    J1939Database,
    SignalLayout,
    load_database,
)
# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.can.groups import (
    ABS_STATUS_FRAMES,
    APPLIED_FRAMES,
    DM1_FRAMES,
    EBC2_WHEELS,
    EBC3_WHEELS,
    HRW_FRAMES,
    MODULATOR_COMMAND_FRAMES,
    WHEEL_SPEED_FRAMES,
    AbsControllerMode,
    DiagnosticLamps,
    Dtc,
    ModulatorMode,
)
from jackknife_ros.can.ids import (
    ABS_CHANNELS,
    ADDRESS_GLOBAL,
    BAM_MAX_SIZE,
    BRAKE_SYSTEM_HUBS,
    HUBS,
    N_HUBS,
    PGN_DM1,
    PGN_TP_CM,
    PGN_TP_DT,
    TP_BAM,
    TP_PRIORITY,
    pack_id,
    xbr_checksum,
)


def _na_raw(sig: SignalLayout) -> int:
    return (1 << sig.length) - 1


def _error_raw(sig: SignalLayout) -> int:
    if sig.kind == MEASURED:
        return (0xFE << (sig.length - 8)) | ((1 << (sig.length - 8)) - 1)
    return (1 << sig.length) - 2


class J1939Encoder:
    """Builds frames from SI values; keeps the rolling counters of the frames it sends.

    Every ``encode_*`` method returns a list of :class:`can.Message` (29-bit ids, 8 data bytes,
    unused bits ones). ``None`` in a value means "not available"; NaN/inf go out as the J1939
    error indicator; finite values outside a signal's range saturate, counted in ``saturated``.
    """

    def __init__(self, database: J1939Database | None = None) -> None:
        self.database = database or load_database()
        self._counters: dict[str, int] = {}
        #: Saturations on encode, by ``<frame>.<signal>``.
        self.saturated: Counter[str] = Counter()

    # -- generic -----------------------------------------------------------------------------
    def _raw(self, lay: FrameLayout, sig: SignalLayout, value: Any) -> int:
        if value is None:
            return _na_raw(sig)
        if sig.kind == MEASURED:
            v = float(value)
            if not math.isfinite(v):
                return _error_raw(sig)
            x = (v / sig.si - sig.offset) / sig.scale  # may overflow to inf for huge v
            if not sig.raw_min - 0.5 <= x < sig.raw_max + 0.5:
                self.saturated[f'{lay.name}.{sig.name}'] += 1
                return sig.raw_min if x < sig.raw_min else sig.raw_max
            return min(max(round(x), sig.raw_min), sig.raw_max)
        if sig.kind == STATE:
            if not isinstance(value, (bool, int)) or value not in (0, 1, True, False):
                raise ValueError(f'{lay.name}.{sig.name}: expected a bool or None, got {value!r}')
            return int(bool(value))
        raw = int(value)
        if not 0 <= raw < (1 << sig.length):
            raise ValueError(f'{lay.name}.{sig.name}: raw value {raw} does not fit {sig.length} bits')
        return raw

    def _frame(self, name: str, values: Mapping[str, Any]) -> can.Message:
        lay = self.database.layout(name)
        raw = {s.name: self._raw(lay, s, values.get(s.name)) for s in lay.signals
               if s.name not in (lay.counter, lay.checksum)}
        counter = 0
        if lay.counter is not None:
            counter = (self._counters.get(name, -1) + 1) & 0x0F
            self._counters[name] = counter
            raw[lay.counter] = counter
            raw[lay.checksum] = 0
        data = bytearray(lay.message.encode(raw, scaling=False, padding=True, strict=False))
        if lay.checksum is not None:
            data[7] = (xbr_checksum(data, counter, lay.frame_id) << 4) | counter
        return can.Message(arbitration_id=lay.frame_id, data=data, is_extended_id=True)

    @staticmethod
    def _check_len(what: str, values: Sequence[Any], n: int) -> None:
        if len(values) != n:
            raise ValueError(f'{what}: expected {n} values, got {len(values)}')

    # -- plant I/O -----------------------------------------------------------------------------
    def encode_wheel_speeds(self, speeds: Sequence[float | None]) -> list[can.Message]:
        """Wheel-speed sensor frames (3) for the 10 hubs in :data:`HUBS` order, m/s (≥ 0)."""
        self._check_len('wheel speeds', speeds, N_HUBS)
        return [self._frame(name, {f'WheelSpeed{HUBS[h]}': speeds[h] for h in hubs})
                for name, hubs in WHEEL_SPEED_FRAMES.items()]

    def encode_brake_demand(self, treadle_pressure: float | None,
                            brake_switch: bool | None) -> list[can.Message]:
        """Brake demand frame: treadle pressure in Pa (gauge, 0–1.255 MPa), brake switch."""
        values = {'TreadlePressure': treadle_pressure, 'BrakeSwitch': brake_switch}
        return [self._frame('BrakeDemand', values)]

    def encode_modulator_command(self, source: int, modes: Sequence[ModulatorMode | None],
                                 abs_active: Sequence[bool | None]) -> list[can.Message]:
        """Modulator commands of the ABS at ``source`` (4 channels tractor, 2 trailer)."""
        n = self._channels(source)
        self._check_len('modulator modes', modes, n)
        self._check_len('ABS active flags', abs_active, n)
        values: dict[str, Any] = {}
        for i in range(n):
            values[f'ModeChannel{i + 1}'] = self._mode(modes[i], ModulatorMode)
            values[f'ABSActiveChannel{i + 1}'] = abs_active[i]
        return [self._frame(MODULATOR_COMMAND_FRAMES[source], values)]

    def encode_applied_brakes(self, chamber_pressure: Sequence[float | None],
                              brake_torque: Sequence[float | None],
                              source: int | None = None) -> list[can.Message]:
        """Applied chamber pressure (Pa) and brake torque (N·m, 0–32 kN·m) per hub.

        With ``source=None`` give all 10 hubs and get all 5 frames (a brake node that simulates
        both brake systems). With ``source`` = 0x0B or 0xC8 give only that system's hubs
        (:data:`BRAKE_SYSTEM_HUBS`: 6 tractor, 4 trailer) and get its frames.
        """
        hubs = tuple(range(N_HUBS)) if source is None else BRAKE_SYSTEM_HUBS.get(source)
        if hubs is None:
            raise ValueError(f'no brake system at source address {source:#04x}')
        self._check_len('chamber pressures', chamber_pressure, len(hubs))
        self._check_len('brake torques', brake_torque, len(hubs))
        pos = {h: i for i, h in enumerate(hubs)}
        out = []
        for name, frame_hubs in APPLIED_FRAMES.items():
            if frame_hubs[0] not in pos:
                continue
            values: dict[str, Any] = {}
            for h in frame_hubs:
                values[f'ChamberPressure{HUBS[h]}'] = chamber_pressure[pos[h]]
                values[f'BrakeTorque{HUBS[h]}'] = brake_torque[pos[h]]
            out.append(self._frame(name, values))
        return out

    def encode_abs_status(self, source: int, slip: Sequence[float | None],
                          modes: Sequence[ModulatorMode | None], abs_active: Sequence[bool | None],
                          controller_mode: AbsControllerMode | None) -> list[can.Message]:
        """Per-channel ABS status: slip ratio κ of each sensed wheel (−1…0), mode, active flag."""
        n = self._channels(source)
        for what, seq in (('slips', slip), ('modes', modes), ('ABS active flags', abs_active)):
            self._check_len(what, seq, n)
        values: dict[str, Any] = {'ControllerMode': self._mode(controller_mode, AbsControllerMode)}
        for i in range(n):
            values[f'SlipChannel{i + 1}'] = slip[i]
            values[f'ModeChannel{i + 1}'] = self._mode(modes[i], ModulatorMode)
            values[f'ABSActiveChannel{i + 1}'] = abs_active[i]
        return [self._frame(ABS_STATUS_FRAMES[source], values)]

    # -- standard groups ---------------------------------------------------------------------
    def encode_ebc1(self, *, abs_active: bool | None, brake_pedal_position: float | None,
                    abs_fully_operational: bool | None, amber_warning: bool | None,
                    trailer_abs_active: bool | None) -> list[can.Message]:
        """EBC1 from the tractor ABS; brake pedal position as a fraction 0–1."""
        return [self._frame('EBC1', {
            'ABSActive': abs_active, 'BrakePedalPosition': brake_pedal_position,
            'ABSFullyOperational': abs_fully_operational, 'ABSAmberWarning': amber_warning,
            'TrailerABSStatus': trailer_abs_active})]

    def encode_hrw(self, source: int, front_left: float | None, front_right: float | None,
                   rear_left: float | None = None, rear_right: float | None = None
                   ) -> list[can.Message]:
        """HRW wheel speeds (m/s). The trailer ABS has one sensed axle: give it as front, no rear."""
        name = HRW_FRAMES.get(source)
        if name is None:
            raise ValueError(f'no HRW sender at source address {source:#04x}')
        lay = self.database.layout(name)
        values = {'FrontAxleLeftWheelSpeed': front_left, 'FrontAxleRightWheelSpeed': front_right,
                  'RearAxleLeftWheelSpeed': rear_left, 'RearAxleRightWheelSpeed': rear_right}
        for k in ('RearAxleLeftWheelSpeed', 'RearAxleRightWheelSpeed'):
            if k not in lay.by_name and values[k] is not None:
                raise ValueError(f'{name} carries no {k} (one sensed axle)')
        return [self._frame(name, values)]

    def encode_ebc2(self, front_axle_speed: float | None,
                    relative_speed: Sequence[float | None]) -> list[can.Message]:
        """EBC2: front axle speed and 6 relative speeds (wheel − front axle, saturate ±2.17 m/s)."""
        self._check_len('relative speeds', relative_speed, len(EBC2_WHEELS))
        values: dict[str, Any] = {'FrontAxleSpeed': front_axle_speed}
        values.update({f'RelativeSpeed{w}': v for w, v in zip(EBC2_WHEELS, relative_speed)})
        return [self._frame('EBC2', values)]

    def encode_ebc3(self, application_pressure: Sequence[float | None]) -> list[can.Message]:
        """EBC3: 8 brake application pressures, Pa (front L/R, rear 1 L/R, rear 2 L/R, rear 3 L/R)."""
        self._check_len('application pressures', application_pressure, len(EBC3_WHEELS))
        return [self._frame('EBC3', {f'ApplicationPressure{w}': v
                                     for w, v in zip(EBC3_WHEELS, application_pressure)})]

    def encode_vdc2(self, steering_wheel_angle: float | None, yaw_rate: float | None,
                    lateral_acceleration: float | None,
                    longitudinal_acceleration: float | None) -> list[can.Message]:
        """VDC2 from the sensor cluster: rad, rad/s, m/s², m/s² (ISO axes, left positive)."""
        return [self._frame('VDC2', {
            'SteeringWheelAngle': steering_wheel_angle, 'YawRate': yaw_rate,
            'LateralAcceleration': lateral_acceleration,
            'LongitudinalAcceleration': longitudinal_acceleration})]

    def encode_ccvs1(self, wheel_based_vehicle_speed: float | None) -> list[can.Message]:
        """CCVS1 wheel-based vehicle speed, m/s."""
        return [self._frame('CCVS1', {'WheelBasedVehicleSpeed': wheel_based_vehicle_speed})]

    def encode_dm1(self, source: int, lamps: DiagnosticLamps,
                   faults: Sequence[Dtc] = ()) -> list[can.Message]:
        """DM1: one frame for ≤ 1 fault, else a TP.BAM announcement plus its data packets.

        J1939-21 wants 50–200 ms between BAM packets on a real bus; the returned frames are meant
        to be sent in order, and the pacing is the sender's business (the decoder here accepts
        back-to-back packets).
        """
        name = DM1_FRAMES.get(source)
        if name is None:
            raise ValueError(f'no DM1 sender at source address {source:#04x}')
        for d in faults:
            if not (0 <= d.spn < 1 << 19 and 0 <= d.fmi < 32
                    and (d.occurrence_count is None or 0 <= d.occurrence_count < 127)):
                raise ValueError(f'DTC out of range (SPN 19 bit, FMI 0-31, count 0-126): {d}')
        lamp_values = {'ProtectLampStatus': lamps.protect, 'AmberWarningLampStatus': lamps.amber_warning,
                       'RedStopLampStatus': lamps.red_stop,
                       'MalfunctionIndicatorLampStatus': lamps.malfunction}
        # J1939-73: no active fault is sent as SPN 0, FMI 0, count 0.
        dtcs = list(faults) or [Dtc(0, 0, 0)]
        frames = [self._frame(name, {**lamp_values, **_dtc_signals(d)}) for d in dtcs]
        if len(frames) == 1:
            return frames
        payload = bytes(frames[0].data[:2]) + b''.join(bytes(f.data[2:6]) for f in frames)
        return self._bam(source, PGN_DM1, payload)

    def _bam(self, source: int, pgn: int, payload: bytes) -> list[can.Message]:
        size = len(payload)
        if size > BAM_MAX_SIZE:
            raise ValueError(f'{size} bytes do not fit one BAM transfer (max {BAM_MAX_SIZE})')
        n = -(-size // 7)
        cm = bytes([TP_BAM, size & 0xFF, size >> 8, n, 0xFF]) + pgn.to_bytes(3, 'little')
        cm_id = pack_id(TP_PRIORITY, PGN_TP_CM, source, ADDRESS_GLOBAL)
        dt_id = pack_id(TP_PRIORITY, PGN_TP_DT, source, ADDRESS_GLOBAL)
        out = [can.Message(arbitration_id=cm_id, data=cm, is_extended_id=True)]
        for seq in range(1, n + 1):
            chunk = payload[(seq - 1) * 7:seq * 7].ljust(7, b'\xff')
            out.append(can.Message(arbitration_id=dt_id, data=bytes([seq]) + chunk,
                                   is_extended_id=True))
        return out

    @staticmethod
    def _channels(source: int) -> int:
        n = ABS_CHANNELS.get(source)
        if n is None:
            raise ValueError(f'no ABS controller at source address {source:#04x}')
        return n

    @staticmethod
    def _mode(value: Any, enum_type: type[enum.IntEnum]) -> int | None:
        if value is None:
            return None
        return int(enum_type(value))


def _dtc_signals(d: Dtc) -> dict[str, int | None]:
    return {'DTC1_SPN': d.spn & 0xFFFF, 'DTC1_SPN_High': d.spn >> 16, 'DTC1_FMI': d.fmi,
            'DTC1_OccurrenceCount': 127 if d.occurrence_count is None else d.occurrence_count,
            'DTC1_ConversionMethod': 0}

