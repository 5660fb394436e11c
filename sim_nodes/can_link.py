"""The plant ↔ brake-controller exchange over the J1939-like bus (spec ``can.md``), without ROS.

Two ends of one 10 ms control period:

:class:`PlantLink` (truck_plant, source 0xFC)
    :meth:`~PlantLink.period_frames` encodes what the plant's wires would carry at the start of a
    period: the three wheel-speed-sensor frames (hub surface speed ω·r_w, m/s, 1/256 km/h; a lost
    signal, NaN, goes out as J1939 "not available") and the brake-demand frame (treadle pressure,
    brake switch, 4-bit rolling counter = the *period counter*, XBR checksum).
    :meth:`~PlantLink.on_frame` decodes the brake side's answer. The answer for the current period
    is complete (:attr:`~PlantLink.answered`) when both modulator-command frames with this period's
    counter have arrived; the applied-brake frames (chamber pressure and torque per hub) are sent
    before them. Hubs whose applied frame is missing or carries n/a/error keep their last value.

:class:`BrakeLink` (brake_controller, sources 0x0B tractor, 0xC8 trailer)
    :meth:`~BrakeLink.on_frame` decodes the plant's frames; a brake-demand frame is the period's
    trigger: the brake system is stepped ``substeps`` times at ``dt`` (1 ms) with the inputs held
    (wheel speeds and treadle as received), and the answer is returned: five applied-brake frames
    (chamber pressure at the end of the period; torque = the *mean* over the period's steps, so
    the plant, which holds one torque per period, receives the same brake impulse as with 1 ms
    coupling) and the two modulator-command frames carrying the demand's counter.
    :class:`BrakeReporter` makes the standard groups a real brake controller broadcasts (EBC1,
    HRW, EBC3, DM1, per-channel ABS status) on the brake system's clock.

Bad input never raises and never becomes a number: the :class:`~jackknife_ros.can.decoder.J1939Decoder`
counts what it rejects (``health``), a value the bus marks "not available"/"error" is replaced by
the last valid one (counted in ``held``) or, for wheel speeds whose frame has timed out (three
missed cycles), by NaN, which the ABS treats as a lost sensor. Timeouts are reported by
:meth:`PlantLink.stale` / :meth:`BrakeLink.stale` against the caller's clock (simulation time:
deterministic).

Timing differences from the in-process :func:`sim_nodes.simulation.simulate` (which steps the brakes
every 1 ms with the plant's instantaneous hub speeds): the brake side sees wheel speeds sampled at
the period start and quantised to 1/256 km/h; the plant applies the period-mean torque. The ABS
controllers tick every 10 ms at the period start in both, so their inputs agree up to quantisation.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Iterable, Sequence

import can
import numpy as np

from jackknife_ros.can.database import J1939Database, load_database
from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import (
    AbsControllerMode,
    AppliedBrakes,
    BrakeDemand,
    DiagnosticLamps,
    Dm1,
    Dtc,
    Ebc1,
    ModulatorCommand,
    ModulatorMode,
    WheelSpeeds,
)
from jackknife_ros.can.ids import (
    BRAKE_SYSTEM_HUBS,
    N_HUBS,
    SA_PLANT,
    SA_TRACTOR_ABS,
    SA_TRAILER_ABS,
    xbr_checksum,
)
from sim_nodes.brakes.pneumatics import ValveCommand

#: Frames the plant sends every period (wheel speeds first, the demand, which triggers, last).
PLANT_FRAMES = ('WheelSpeed1', 'WheelSpeed2', 'WheelSpeed3', 'BrakeDemand')
#: Frames of one brake answer: applied brakes per axle, then the two modulator commands.
APPLIED_FRAMES = ('AppliedBrake_Axle1', 'AppliedBrake_Axle2', 'AppliedBrake_Axle3',
                  'AppliedBrake_Axle4', 'AppliedBrake_Axle5')
MODULATOR_FRAMES = ('ModulatorCmd_Tractor', 'ModulatorCmd_Trailer')
ANSWER_FRAMES = APPLIED_FRAMES + MODULATOR_FRAMES
_PLANT_CONSUMES = frozenset(ANSWER_FRAMES + ('DM1', 'DM1_Trailer', 'EBC1'))
#: Brake node source addresses (own-frame filter on udp_multicast).
BRAKE_SOURCES = (SA_TRACTOR_ABS, SA_TRAILER_ABS)
#: Channels of each ECU within the six of :class:`~sim_nodes.brakes.system.BrakeSystem`.
_CHANNEL_SLICE = {SA_TRACTOR_ABS: slice(0, 4), SA_TRAILER_ABS: slice(4, 6)}
#: The one place the simulation's valve commands and the bus's modulator modes meet (their numbers
#: differ: valve BUILD 1 / HOLD 0 / DUMP −1 / FAULT −2, bus BUILD 0 / HOLD 1 / DUMP 2 / ERROR 14).
_BUS_MODE = {ValveCommand.BUILD: ModulatorMode.BUILD, ValveCommand.HOLD: ModulatorMode.HOLD,
             ValveCommand.DUMP: ModulatorMode.DUMP, ValveCommand.FAULT: ModulatorMode.ERROR}
_VALVE_COMMAND = {bus: valve for valve, bus in _BUS_MODE.items()}
_CONTROLLER_MODE = {'on': AbsControllerMode.ON, 'slow': AbsControllerMode.SLOW,
                    'off': AbsControllerMode.OFF}
#: Treadle pressure above which the brake switch reads "applied", Pa (a light-switch threshold).
BRAKE_SWITCH_PA = 1.0e3


def bus_modulator_mode(command: int) -> ModulatorMode:
    """The bus mode that reports valve command ``command`` (a :class:`ValveCommand` or its int, as
    :attr:`BrakeSystem.modulator_mode` holds them); a value that is no valve command is ERROR."""
    return _BUS_MODE.get(int(command), ModulatorMode.ERROR)


def valve_command(mode: ModulatorMode) -> ValveCommand:
    """The valve command a bus modulator mode asks for (ERROR, the controller's "fault", exhausts
    like DUMP). ``TypeError`` for anything but a bus :class:`ModulatorMode` (a bare int could be
    either numbering); ``ValueError`` for NOT_AVAILABLE, which commands nothing: the caller decides
    (a de-energised modulator passes the driver's pressure, i.e. BUILD)."""
    if not isinstance(mode, ModulatorMode):
        raise TypeError(f'expected a bus ModulatorMode, got {mode!r} ({type(mode).__qualname__})')
    if mode not in _VALVE_COMMAND:
        raise ValueError(f'bus mode {mode.name} carries no valve command')
    return _VALVE_COMMAND[mode]


def frame_counter(msg: can.Message) -> int:
    """The 4-bit rolling counter of a control frame (byte 8, bits 1–4)."""
    return msg.data[7] & 0x0F


def with_counter(msg: can.Message, counter: int) -> can.Message:
    """``msg`` (a control frame from :class:`J1939Encoder`) re-stamped with ``counter`` and its
    checksum, so an answer carries the period counter of the demand it answers."""
    data = bytearray(msg.data)
    c = counter & 0x0F
    data[7] = (xbr_checksum(data, c, msg.arbitration_id) << 4) | c
    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=True)


def _opt(x: float) -> float | None:
    """NaN/inf → None (not available) for the encoder; finite floats pass."""
    return float(x) if math.isfinite(x) else None


# --------------------------------------------------------------------------------------------------
# Plant side

class PlantLink:
    """The plant's end: period frames out, brake answers in.

    :param rolling_radius: tyre rolling radius, m (hub rad/s → surface m/s on the wheel-speed frames).
    :param database: the DBC (default the project's).

    State read by the plant: :attr:`torque` (10,) N·m and :attr:`chamber_pressure` (10,) Pa — the
    newest valid values per hub (zero before the first answer, which is also what a released
    brake applies); :attr:`modes` (6,) bus modulator modes; :attr:`abs_active` (6,).
    """

    def __init__(self, rolling_radius: float, database: J1939Database | None = None) -> None:
        if not (math.isfinite(rolling_radius) and rolling_radius > 0):
            raise ValueError(f'rolling radius must be positive, got {rolling_radius!r}')
        self.radius = float(rolling_radius)
        db = database or load_database()
        self.encoder = J1939Encoder(db)
        self.decoder = J1939Decoder(db)
        self.torque = np.zeros(N_HUBS)
        self.chamber_pressure = np.zeros(N_HUBS)
        self.modes: list[ModulatorMode] = [ModulatorMode.NOT_AVAILABLE] * 6
        self.abs_active = np.zeros(6, dtype=bool)
        #: Newest DM1 of each brake ECU (source address → active faults), as broadcast.
        self.dm1: dict[int, Dm1] = {}
        #: Newest EBC1 of the tractor brake controller (None before the first).
        self.ebc1: Ebc1 | None = None
        #: Counter of the period whose frames were sent last (None before the first).
        self.counter: int | None = None
        self.periods = 0
        #: Periods whose answer was complete / had hubs missing or n/a / had not come when the
        #: next period began (``unanswered``) / came complete during the next period (``late``);
        #: modulator commands not for the current period (``answer_other_period``).
        self.counts: Counter[str] = Counter()
        self._answered: set[int] = set()
        self._previous: int | None = None
        self._late: set[int] = set()
        self._applied_seen: set[str] = set()
        self._monitoring = False

    # -- out
    def period_frames(self, now: float, wheel_speed: np.ndarray | Sequence[float],
                      treadle_pressure: float) -> list[can.Message]:
        """Frames for the period starting at ``now`` (s): wheel speeds (rad/s, NaN = lost) and the
        driver's treadle pressure (Pa). Closes the previous period's bookkeeping."""
        if self.counter is not None:
            self._close_period()
        w = np.asarray(wheel_speed, dtype=float)
        if w.shape != (N_HUBS,):
            raise ValueError(f'wheel speeds must have shape ({N_HUBS},), got {w.shape}')
        surface = [_opt(x * self.radius) for x in w]
        tp = float(treadle_pressure)
        if not math.isfinite(tp):
            raise ValueError(f'treadle pressure must be finite, got {treadle_pressure!r}')
        frames = self.encoder.encode_wheel_speeds(surface)
        frames += self.encoder.encode_brake_demand(max(tp, 0.0), tp > BRAKE_SWITCH_PA)
        self._previous = self.counter if not self.answered else None
        self._late.clear()
        self.counter = frame_counter(frames[-1])
        self.periods += 1
        self._answered.clear()
        self._applied_seen.clear()
        if not self._monitoring:
            self.decoder.health.expect(ANSWER_FRAMES, now)
            self._monitoring = True
        return frames

    def _close_period(self) -> None:
        if len(self._answered) == len(MODULATOR_FRAMES):
            if len(self._applied_seen) == len(APPLIED_FRAMES):
                self.counts['complete'] += 1
            else:
                self.counts['applied_missing'] += 1
        else:
            self.counts['unanswered'] += 1

    # -- in
    def on_frame(self, msg: can.Message, now: float) -> None:
        """Take one received frame. Frames of the DBC the plant does not consume (the brake
        controller's EBC1, HRW, ... broadcasts) are skipped undecoded, so their by-design
        "not available" fields are not counted as the plant's problems; unknown ids are counted."""
        lay = self.decoder.database.lookup(msg.arbitration_id) if msg.is_extended_id else None
        if lay is not None and lay.name not in _PLANT_CONSUMES:
            self.counts['ignored_frames'] += 1
            return
        d = self.decoder.decode(msg, now)
        if d is None:
            return
        v = d.value
        if isinstance(v, AppliedBrakes):
            for h, p, tq in zip(v.hubs, v.chamber_pressure, v.brake_torque):
                if p is not None:
                    self.chamber_pressure[h] = p
                else:
                    self.counts['held_pressure'] += 1
                if tq is not None:
                    self.torque[h] = tq
                else:
                    self.counts['held_torque'] += 1
            self._applied_seen.add(d.name)
        elif isinstance(v, ModulatorCommand):
            sl = _CHANNEL_SLICE[v.source]
            self.modes[sl] = list(v.modes)
            self.abs_active[sl] = [bool(a) for a in v.abs_active]
            c = frame_counter(msg)
            if self.counter is not None and c == self.counter:
                self._answered.add(v.source)
            else:
                self.counts['answer_other_period'] += 1
                if c == self._previous:
                    self._late.add(v.source)
                    if len(self._late) == len(MODULATOR_FRAMES):
                        self.counts['late'] += 1
        elif isinstance(v, Dm1):
            self.dm1[v.source] = v
        elif isinstance(v, Ebc1):
            self.ebc1 = v

    def abs_operational(self) -> tuple[bool, bool]:
        """(tractor, trailer) ABS fully operational, as far as the bus says: the tractor's from
        EBC1 (SPN 1243; assumed until the first EBC1), the trailer's from its DM1 (no active fault)
        and EBC1's trailer ABS status (SPN 1836 "not available": no trailer ABS reports to the
        tractor, the trailer's wheels are unsupervised)."""
        tractor = self.ebc1 is None or self.ebc1.abs_fully_operational is not False
        dm = self.dm1.get(SA_TRAILER_ABS)
        trailer = (dm is None or not dm.faults) and (self.ebc1 is None or self.ebc1.trailer_abs_active is not None)
        return tractor, trailer

    @property
    def answered(self) -> bool:
        """Both ECUs have answered the current period (lockstep may advance)."""
        return len(self._answered) == len(MODULATOR_FRAMES)

    def stale(self, now: float) -> tuple[str, ...]:
        """Answer frames with no valid copy for three periods at ``now`` (each new timeout is
        counted in ``decoder.health.timeouts``)."""
        return self.decoder.health.stale(now) if self._monitoring else ()

    def summary(self, now: float | None = None) -> dict:
        return {'periods': self.periods, 'answers': dict(self.counts),
                'saturated': dict(self.encoder.saturated), **self.decoder.health.summary(now)}


# --------------------------------------------------------------------------------------------------
# Brake side

@dataclass
class BrakePeriod:
    """What the brake side did for one demand: the counter it answered and the held inputs."""

    counter: int
    treadle_pressure: float     # Pa
    wheel_speed: np.ndarray     # (10,) rad/s as the ABS saw them (NaN = lost / timed out)


class BrakeLink:
    """The brake controller's end: plant frames in, brake system stepped per demand, answer out.

    :param brakes: a :class:`~sim_nodes.brakes.system.BrakeSystem` (its ``dt`` is the step).
    :param rolling_radius: m, wheel-speed frames (m/s) → hub spin (rad/s).
    :param substeps: brake steps per period (10 × 1 ms).

    The brake system's own time (``brakes.time``) is a good ``now`` for :meth:`on_frame` in lockstep
    (deterministic); any monotonic clock works.
    """

    def __init__(self, brakes, rolling_radius: float, substeps: int = 10,
                 database: J1939Database | None = None) -> None:
        if not (math.isfinite(rolling_radius) and rolling_radius > 0):
            raise ValueError(f'rolling radius must be positive, got {rolling_radius!r}')
        if substeps < 1:
            raise ValueError(f'substeps must be >= 1, got {substeps!r}')
        self.brakes = brakes
        self.radius = float(rolling_radius)
        self.substeps = int(substeps)
        db = database or load_database()
        self.encoder = J1939Encoder(db)
        self.decoder = J1939Decoder(db)
        #: Newest valid surface speed per hub, m/s (NaN before the first).
        self._speed = np.full(N_HUBS, math.nan)
        self._speed_frame = ('WheelSpeed1',) * 4 + ('WheelSpeed2',) * 4 + ('WheelSpeed3',) * 2
        self._true_speed = np.zeros(N_HUBS)   # rad/s, fit speed (last finite per hub)
        self._treadle = 0.0
        self.treadle_valid = False
        self.counts: Counter[str] = Counter()
        self.last: BrakePeriod | None = None
        #: Period-mean torque of the last answer, N·m.
        self.mean_torque = np.zeros(N_HUBS)
        self._monitoring = False

    def on_frame(self, msg: can.Message, now: float) -> list[can.Message]:
        """Take one received frame; returns the answer frames when it was a valid brake demand
        (the brake system has then advanced one period), else ``[]``."""
        if not self._monitoring:
            self.decoder.health.expect(PLANT_FRAMES, now)
            self._monitoring = True
        arb = self.brakes.arbitration
        if arb is not None and arb.handles(msg):
            # A stability request: the arbitration's strict receiver judges it (counted there).
            arb.receive(msg, now)
            return []
        d = self.decoder.decode(msg, now)
        if d is None:
            return []
        v = d.value
        if isinstance(v, WheelSpeeds):
            for h, s in zip(v.hubs, v.speed):
                if s is None:
                    self._speed[h] = math.nan   # the sensor says lost: the ABS must see it lost
                    self.counts['wheel_speed_not_available'] += 1
                else:
                    self._speed[h] = s
            return []
        if isinstance(v, BrakeDemand):
            if v.treadle_pressure is None:
                self.counts['treadle_held'] += 1   # keep the last valid demand, never invent one
            else:
                self._treadle = v.treadle_pressure
                self.treadle_valid = True
            return self._run_period(frame_counter(msg), now)
        return []

    def _wheel_inputs(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        sensed = self._speed / self.radius
        health = self.decoder.health
        for h, name in enumerate(self._speed_frame):
            if health.is_stale(name, now):
                sensed[h] = math.nan
        finite = np.isfinite(sensed)
        self._true_speed[finite] = sensed[finite]
        fit = self._true_speed.copy()
        if not finite.all() and finite.any():
            # A hub without a signal: the torque fit's speed dependence takes the rig's median
            # wheel speed rather than a stale or zero one.
            fit[~finite] = float(np.median(sensed[finite]))
        return sensed, fit

    def _run_period(self, counter: int, now: float) -> list[can.Message]:
        sensed, fit = self._wheel_inputs(now)
        b = self.brakes
        acc = self.mean_torque
        acc.fill(0.0)
        for _ in range(self.substeps):
            acc += b.step(self._treadle, sensed, fit)
        acc /= self.substeps
        self.last = BrakePeriod(counter, self._treadle, sensed)
        self.counts['periods'] += 1
        return self.answer_frames(counter)

    def answer_frames(self, counter: int) -> list[can.Message]:
        """Applied brakes (5 frames) then the modulator commands with ``counter``."""
        b = self.brakes
        enc = self.encoder
        out: list[can.Message] = []
        for sa in BRAKE_SOURCES:
            hubs = BRAKE_SYSTEM_HUBS[sa]
            out += enc.encode_applied_brakes([_opt(b.chamber_pressure[h]) for h in hubs],
                                             [_opt(self.mean_torque[h]) for h in hubs], source=sa)
        modes = [bus_modulator_mode(m) for m in b.modulator_mode]
        active = [bool(a) for a in b.abs_active]
        for sa in BRAKE_SOURCES:
            sl = _CHANNEL_SLICE[sa]
            msg = enc.encode_modulator_command(sa, modes[sl], active[sl])[0]
            out.append(with_counter(msg, counter))
        return out

    def stale(self, now: float) -> tuple[str, ...]:
        """Plant frames with no valid copy for three periods at ``now``."""
        return self.decoder.health.stale(now) if self._monitoring else ()

    def summary(self, now: float | None = None) -> dict:
        return {'counts': dict(self.counts), 'saturated': dict(self.encoder.saturated),
                **self.decoder.health.summary(now)}


# --------------------------------------------------------------------------------------------------
# Standard groups a brake controller broadcasts

#: Period of each group the reporter sends, s (DBC GenMsgCycleTime; DM1 1 s).
REPORT_PERIODS = {'HRW': 0.02, 'AbsStatus': 0.02, 'EBC1': 0.1, 'EBC3': 0.1, 'DM1': 1.0}


class BrakeReporter:
    """EBC1 (100 ms), HRW (20 ms, tractor and trailer), per-channel ABS status (20 ms), EBC3
    (100 ms) and DM1 (1 s, both ECUs) from a brake system's state.

    :meth:`due` returns the frames due at ``now`` (s, e.g. ``brakes.time``); call it once per
    control period. ``abs_modes``: the ECUs' configured modes ('on'/'slow'/'off').
    """

    def __init__(self, brakes, link: BrakeLink, tractor_abs: str, trailer_abs: str,
                 database: J1939Database | None = None) -> None:
        self.brakes, self.link = brakes, link
        self.encoder = J1939Encoder(database or load_database())
        self.modes = {SA_TRACTOR_ABS: tractor_abs, SA_TRAILER_ABS: trailer_abs}
        self._next = {k: 0.0 for k in REPORT_PERIODS}
        self.sent: Counter[str] = Counter()

    def due(self, now: float) -> list[can.Message]:
        out: list[can.Message] = []
        for name, period in REPORT_PERIODS.items():
            if now + 1e-9 >= self._next[name]:
                # Next slot on the grid (a late call does not make a burst).
                self._next[name] = (math.floor((now + 1e-9) / period) + 1) * period
                frames = getattr(self, f'_{name.lower()}')()
                self.sent[name] += 1
                out += frames
        return out

    # -- groups
    def _speed(self, h: int) -> float | None:
        last = self.link.last
        if last is None:
            return None
        return _opt(last.wheel_speed[h] * self.link.radius)

    def _hrw(self) -> list[can.Message]:
        s = self._speed
        return (self.encoder.encode_hrw(SA_TRACTOR_ABS, s(0), s(1), s(2), s(3))
                + self.encoder.encode_hrw(SA_TRAILER_ABS, s(6), s(7)))

    def _channel_state(self, sa: int):
        b = self.brakes
        sl = _CHANNEL_SLICE[sa]
        modes = [bus_modulator_mode(m) for m in b.modulator_mode[sl]]
        return modes, [bool(a) for a in b.abs_active[sl]], [bool(f) for f in b.channel_failed[sl]]

    def _absstatus(self) -> list[can.Message]:
        b = self.brakes
        out = []
        for sa in BRAKE_SOURCES:
            modes, active, _ = self._channel_state(sa)
            slip = [_opt(min(0.0, x)) if math.isfinite(x) else None for x in b.slip[_CHANNEL_SLICE[sa]]]
            out += self.encoder.encode_abs_status(sa, slip, modes, active,
                                                  _CONTROLLER_MODE[self.modes[sa]])
        return out

    def _ebc1(self) -> list[can.Message]:
        b = self.brakes
        _, active, failed = self._channel_state(SA_TRACTOR_ABS)
        _, tr_active, _ = self._channel_state(SA_TRAILER_ABS)
        on = self.modes[SA_TRACTOR_ABS] != 'off'
        pedal = None
        if self.link.treadle_valid:
            pedal = min(max(self.link.last.treadle_pressure / b.config.limits.reservoir, 0.0), 1.0) \
                if self.link.last is not None else 0.0
        amber = (not on) or any(failed) or any(f.active for f in b.tractor_abs.faults)
        # SPN 1836 relays the trailer ABS's own status (ISO 11992); without a trailer ABS there is
        # nothing to relay and the state is "not available" (11), never "available, not active".
        trailer = any(tr_active) if self.modes[SA_TRAILER_ABS] != 'off' else None
        return self.encoder.encode_ebc1(abs_active=any(active), brake_pedal_position=pedal,
                                        abs_fully_operational=on and not any(failed),
                                        amber_warning=amber, trailer_abs_active=trailer)

    def _ebc3(self) -> list[can.Message]:
        p = self.brakes.chamber_pressure
        return self.encoder.encode_ebc3([_opt(p[h]) for h in range(6)] + [None, None])

    def _dm1(self) -> list[can.Message]:
        out = []
        for sa, ecu in ((SA_TRACTOR_ABS, self.brakes.tractor_abs), (SA_TRAILER_ABS, self.brakes.trailer_abs)):
            active = [f for f in ecu.faults if f.active]
            dtcs = [Dtc(f.spn, f.fmi, min(max(f.occurrence_count, 0), 126)) for f in active]
            arb = self.brakes.arbitration
            if sa == SA_TRACTOR_ABS and arb is not None:
                dtcs += list(arb.state.dtcs)      # a refused or timed-out stability request
            out += self.encoder.encode_dm1(sa, DiagnosticLamps(amber_warning=bool(dtcs)), dtcs)
        return out


def plant_addresses() -> frozenset[int]:
    """Source addresses the plant sends as (own-frame filter)."""
    return frozenset({SA_PLANT})


def drain_into(link: PlantLink | BrakeLink, msgs: Iterable[can.Message], now: float) -> list[can.Message]:
    """Feed frames to a link end; returns whatever it answered (brake side), in order."""
    out: list[can.Message] = []
    for m in msgs:
        r = link.on_frame(m, now)
        if r:
            out += r
    return out


def simulate_over_can(sc, seed: int = 0, plant_cfg=None, vehicle=None, record_frames: bool = False):
    """:func:`sim_nodes.simulation.simulate` with the brakes behind the CAN link: every period the
    plant's frames are encoded, decoded by the brake end, answered, and the answer decoded by the
    plant end — exactly what the ``truck_plant``/``brake_controller`` nodes do in lockstep over a
    reliable bus, without the bus. Returns ``(SimResult, PlantLink, BrakeLink)``."""
    from sim_nodes.brakes.config import load_brake_config
    from sim_nodes.brakes.system import BrakeSystem
    from sim_nodes.simulation import ScenarioRun

    run = ScenarioRun(sc, seed, plant_cfg, vehicle, record_frames)
    brakes = BrakeSystem(load_brake_config(sc.brakes), run.vehicle, sc.tractor_abs, sc.trailer_abs,
                         run.cfg.dt)
    r = run.vehicle.tires.rolling_radius
    plant, brake = PlantLink(r), BrakeLink(brakes, r, run.substeps)
    answered = False
    while (cmd := run.begin_period(plant if answered else None)) is not None:
        frames = plant.period_frames(cmd.t, run.abs_wheel_speeds(), cmd.treadle)
        drain_into(plant, drain_into(brake, frames, brakes.time), cmd.t)
        answered = answered or plant.answered
        for _ in range(run.substeps):
            run.step(plant.torque)
        run.end_period()
    return run.finish(brakes.faults), plant, brake
