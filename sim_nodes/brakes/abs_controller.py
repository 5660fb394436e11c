"""ABS controllers: tractor 4s/4m and trailer 2s/2m (spec ``models.md`` §6; Dunn 2003 §3.8, 3.11, Table 3.3).

Each :class:`AbsController` is an autonomous ECU. It sees only the wheel speeds of its own sensed
wheels, sampled at its own control period, and outputs one :class:`ValveCommand` per modulator
channel. It knows nothing of the true vehicle speed: it estimates a reference speed and the
vehicle deceleration from its wheels, then runs the truth table of spec §6 on each channel.

Per control tick (period ``T``):

1. **Sensor check** per sensed wheel (J1939 SPN per wheel, ECU-local axle numbering):
   NaN (signal lost / "not available") → FMI 5 (open circuit); infinite or above the plausible
   speed → FMI 2 (data erratic); a change between samples faster than the plausible wheel
   acceleration → FMI 10 (abnormal rate of change). A faulted wheel's channel goes to the safe
   state for the rest of the run (no modulation: BUILD, the driver's pressure passes) and leaves
   the reference-speed estimate. The fault record is *active* while the condition is present on
   the latest sample; each new onset adds one to its occurrence count (7-bit, saturating at 126).
2. **Reference speed** ``Vref = max(fastest valid wheel, Vref − a_lim·T)``, falling no faster than
   ``a_lim = clip(â + offset, a_min, a_max)`` (a wide ``offset_idle`` until a channel of the ECU
   is in an ABS cycle). The vehicle deceleration ``â`` is measured on wheels that roll at the
   vehicle's speed, never on the ramp itself (fed by its own slope the ramp runs away):

   * the fastest wheel whose channel is outside any ABS cycle: the slope of its speed over
     ``decel_window`` (it runs at a steady working slip). When that channel starts a cycle, its
     wheel was already sliding away (e.g. both trailer wheels creeping past the peak together):
     its samples are dropped and ``â`` returns to its value of one window earlier;
   * with every channel cycling, a wheel held for a whole window whose deceleration has not grown
     meanwhile (on the stable side a held wheel settles; beyond the peak it slows ever faster);
   * a *released* wheel: the ECU models each chamber from its own valve timing (first order,
     the chambers' time constants) and calls a dip released once the model has exhausted it to
     ``release_pressure_fraction`` of the pressure it slipped at. The top of that wheel's recovery
     is the vehicle speed: a reference above it is pulled down to it, and the slope between two
     such tops of one wheel is ``â``;
   * any two tops of one wheel's recoveries: their slope may only lower ``â`` (their slip shrinks
     as the reference falls too fast, so raised on them the estimate runs away).

   ``â`` rises no faster than ``decel_rise`` (the vehicle's deceleration builds with its brakes; a
   wheel falling faster is diving into lock before its first dump).
3. **Slip and wheel deceleration**: ``κ = (v − Vref)/Vref`` (negative braking);
   ``α = −dω/dt`` from successive samples (rad/s², positive decelerating).
4. **Truth table** on ``(slip_high, slip_optimum, alpha_high)`` with ``slip_high = |κ| > dump``,
   ``slip_optimum = hold < |κ| ≤ dump``, ``alpha_high = α > K1·â/r + K2`` (eq. 3.11):
   000 → BUILD, 001 → HOLD, 010 → HOLD, 011 → DUMP, 100 → DUMP, 101 → DUMP, 110/111 → FAULT
   (exhausts, like DUMP). The hold and dump slips come from the tire curve
   (``config/brakes.yaml``). **Decision** (differs from spec §6, which dumps on 001): a wheel
   decelerating fast with its slip still below the optimum band only holds, as the published
   ABS cycle does on its deceleration threshold (pressure held on −a, reduced on slip:
   Bosch Automotive Handbook, "ABS control cycle"); a dump there fired on the push-out torque
   step of each application and started every stop with a needless exhaust.
5. **Recovery**: once a channel has dumped in the present ABS cycle, its pressure is held while
   the wheel speeds up again, until the top of its recovery (exhausting further only deepens the
   dip; building earlier cuts the recovery short of the vehicle speed, and the tops are what the
   reference stands on). A BUILD from the table then becomes build–hold–build steps
   (``reapply_build`` then ``reapply_hold``, ≈ 60 ms period). The cycle starts with the first
   dump and ends ``cycle_exit`` after the last HOLD/DUMP/FAULT from the table, or below the
   cut-out speed, where the driver's pressure passes.
6. **Computation lag**: the command computed at a tick is output ``computation_lag_periods``
   ticks later; between ticks the output is held.

Failure modes: ``'on'``; ``'slow'`` (partial failure: hold and dump thresholds multiplied by
``slow_threshold_factor``); ``'off'`` (no ECU: every channel BUILD, nothing monitored).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Iterator, NamedTuple

import numpy as np

from jackknife_ros.common.config import Config, entries, required
from jackknife_ros.vehicle.params import GRAVITY
from sim_nodes.brakes.pneumatics import ValveCommand

BUILD, HOLD, DUMP, FAULT = (int(ValveCommand.BUILD), int(ValveCommand.HOLD),
                            int(ValveCommand.DUMP), int(ValveCommand.FAULT))

#: Truth table of spec §6 (with 001 → HOLD, see the module docstring), indexed by
#: 4·slip_high + 2·slip_optimum + alpha_high.
TRUTH_TABLE = (BUILD, HOLD, HOLD, DUMP, DUMP, DUMP, FAULT, FAULT)

#: J1939 failure mode identifiers used by the sensor checks.
FMI_ERRATIC = 2
FMI_OPEN_CIRCUIT = 5
FMI_ABNORMAL_RATE = 10
FMI_TEXT = {FMI_ERRATIC: 'data erratic, intermittent or incorrect',
            FMI_OPEN_CIRCUIT: 'current below normal or open circuit (signal lost / not available)',
            FMI_ABNORMAL_RATE: 'abnormal rate of change'}

ABS_MODES = ('on', 'slow', 'off')


def truth_table_command(slip_high: bool, slip_optimum: bool, alpha_high: bool) -> int:
    """Modulator command from the three truth-table inputs (spec §6)."""
    return TRUTH_TABLE[4 * bool(slip_high) + 2 * bool(slip_optimum) + bool(alpha_high)]


@dataclass(frozen=True)
class AbsTopology:
    """Which hubs an ECU senses and which hubs each of its modulator channels drives.

    Channel ``i`` is controlled from sensed wheel ``i`` (true for 4s/4m and 2s/2m).
    Hub indices follow spec §0: 0..9 = L1 R1 L2 R2 L3 R3 L4 R4 L5 R5.
    """

    sensed_hubs: tuple[int, ...]
    channel_hubs: tuple[tuple[int, ...], ...]
    channel_names: tuple[str, ...]
    channel_position: tuple[str, ...]   # 'steer' | 'drive' | 'trailer' (threshold set)


TRACTOR_4S4M = AbsTopology(sensed_hubs=(0, 1, 2, 3), channel_hubs=((0,), (1,), (2, 4), (3, 5)),
                           channel_names=('L1', 'R1', 'L2+L3', 'R2+R3'),
                           channel_position=('steer', 'steer', 'drive', 'drive'))
TRAILER_2S2M = AbsTopology(sensed_hubs=(6, 7), channel_hubs=((6, 8), (7, 9)),
                           channel_names=('L4+L5', 'R4+R5'),
                           channel_position=('trailer', 'trailer'))
WHEEL_NAMES = ('L1', 'R1', 'L2', 'R2', 'L3', 'R3', 'L4', 'R4', 'L5', 'R5')


@dataclass(frozen=True, kw_only=True)
class AbsTuning(Config):
    """One ECU's tuning as ``config/brakes.yaml`` gives it (``abs.tractor``, ``abs.trailer``); SI
    fields (s, m/s, m/s², rad/s²), file units in the keys."""

    source_address: int = required('', 'J1939 source address of the ECU (can.md)', kind='int', ge=0, le=253)
    control_period: float = required('s', 'control period T', key='control_period_s', gt=0)
    computation_lag_periods: int = required('', 'periods between computing a command and its output',
                                            kind='int', ge=0)
    hold_force_fraction: dict[str, float] = entries(
        required('', 'HOLD slip: where the force on the rising side of the tire curve reaches this fraction '
                 'of its peak', gt=0, le=1), label='position')
    dump_force_fraction: dict[str, float] = entries(
        required('', 'DUMP slip, likewise (above the HOLD fraction)', gt=0, le=1), label='position')
    slow_threshold_factor: float = required('', "'slow' ABS: hold and dump slips multiplied by this", gt=0)
    accel_k1: float = required('', 'K1 of the wheel-deceleration threshold K1·â/r + K2 (eq. 3.11)', ge=0)
    accel_k2: float = required('rad/s²', 'K2 of that threshold', key='accel_k2_rad_s2', ge=0)
    reapply_build: float = required('s', 're-application after a dump: build pulse', key='reapply_build_s', gt=0)
    reapply_hold: float = required('s', 're-application: hold between pulses', key='reapply_hold_s', ge=0)
    cycle_exit: float = required('s', 'an ABS cycle ends this long after the last HOLD/DUMP/FAULT',
                                 key='cycle_exit_s', gt=0)
    min_speed: float = required('km/h', "cut-out speed: below it the driver's pressure passes",
                                key='min_speed_kph', ge=0, scale=1 / 3.6)
    ref_decel_min: float = required('g', 'reference ramp: least slope', key='reference.decel_min_g', gt=0,
                                    scale=GRAVITY)
    ref_decel_max: float = required('g', 'reference ramp: greatest slope', key='reference.decel_max_g', gt=0,
                                    scale=GRAVITY)
    ref_decel_offset: float = required('g', 'the ramp falls this much faster than the estimate, in a cycle',
                                       key='reference.decel_offset_g', ge=0, scale=GRAVITY)
    ref_decel_offset_idle: float = required('g', 'the same before the first cycle',
                                            key='reference.decel_offset_idle_g', ge=0, scale=GRAVITY)
    ref_decel_window: float = required('s', 'slope window of the rolling-wheel samples',
                                       key='reference.decel_window_s', gt=0)
    ref_release: float = required('', "a dip is released once the ECU's chamber model is down to this fraction "
                                  'of the pressure the wheel slipped at', key='reference.release_pressure_fraction',
                                  gt=0, lt=1)
    ref_top_window: float = required('s', 'two released tops further apart than this give no slope',
                                     key='reference.top_window_s', gt=0)
    ref_decel_rise: float = required('g/s', 'the deceleration estimate rises no faster than this',
                                     key='reference.decel_rise_g_per_s', gt=0, scale=GRAVITY)
    sensor_max_speed: float = required('km/h', 'plausibility: a wheel speed above this is erratic (FMI 2)',
                                       key='sensor.max_speed_kph', gt=0, scale=1 / 3.6)
    sensor_max_rate: float = required('g', 'plausibility: a change between samples above this is an abnormal '
                                      'rate (FMI 10)', key='sensor.max_rate_g', gt=0, scale=GRAVITY)
    sensor_spn: tuple[int, ...] = required('', 'J1939 SPN of each sensed wheel (ECU-local axle numbering)',
                                           kind='ints', gt=0, lt=2 ** 19)

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        if self.ref_decel_min > self.ref_decel_max:
            yield 'reference.decel_min_g', 'must not exceed decel_max_g'
        for q, hold in self.hold_force_fraction.items():
            dump = self.dump_force_fraction.get(q)
            if dump is not None and not hold < dump:
                yield f'hold_force_fraction.{q}', f'must be below dump_force_fraction.{q} ({hold:g} ≥ {dump:g})'


@dataclass(frozen=True, kw_only=True)
class AbsParams(AbsTuning):
    """An ECU ready to run: its tuning, its topology, the slip thresholds its tuning's force
    fractions give on the tire curve (|κ| fractions) and the chambers' time constants it models."""

    name: str
    topology: AbsTopology
    hold_slip: dict[str, float]
    dump_slip: dict[str, float]
    chamber_tau: dict[str, tuple[float, float]]   # per position: rising, falling time constant, s

    def __post_init__(self) -> None:
        self.validate(f'<ABS {self.name}>')
        n = len(self.topology.sensed_hubs)
        if len(self.sensor_spn) != n:
            raise ValueError(f'{self.name}: need one SPN per sensed wheel')
        for pos in set(self.topology.channel_position):
            if pos not in self.hold_slip or pos not in self.dump_slip:
                raise ValueError(f'{self.name}: hold_slip and dump_slip need an entry for {pos!r}')
            if not 0 < self.hold_slip[pos] < self.dump_slip[pos] < 1:
                raise ValueError(f'{self.name}: need 0 < hold_slip < dump_slip < 1 for {pos!r}')


@dataclass
class FaultRecord:
    """One diagnostic trouble code, as a DM1 frame carries it (SPN, FMI, occurrence count)."""

    spn: int
    fmi: int
    description: str
    source_address: int
    occurrence_count: int = 0
    active: bool = False
    first_time: float = math.nan
    last_time: float = math.nan

    def to_dict(self) -> dict:
        return {'spn': self.spn, 'fmi': self.fmi, 'occurrence_count': self.occurrence_count,
                'active': self.active, 'description': self.description,
                'source_address': self.source_address, 'first_time': self.first_time,
                'last_time': self.last_time}


class AbsEcuBase:
    """The construction both ABS ECU implementations (:class:`AbsController`, its compiled twin) share.
    ``params``: :class:`AbsParams`; ``rolling_radius``: m, to turn wheel speeds (rad/s) into surface
    speeds; ``mode``: one of :data:`ABS_MODES` (``ValueError`` otherwise, or for a radius ≤ 0)."""

    def __init__(self, params: AbsParams, rolling_radius: float, mode: str) -> None:
        if mode not in ABS_MODES:
            raise ValueError(f"ABS mode must be one of {ABS_MODES}, got {mode!r}")
        if not rolling_radius > 0:
            raise ValueError(f'rolling radius must be positive, got {rolling_radius!r}')
        self.params = params
        self.mode = mode
        self.radius = float(rolling_radius)
        self.n_sensed = len(params.topology.sensed_hubs)
        self.n_channels = len(params.topology.channel_hubs)


class EcuConstants(NamedTuple):
    """What an ECU derives once from its parameters (both implementations: :class:`AbsController`
    and its compiled twin): per channel the hold and dump slips (``mode`` ``'slow'`` multiplies
    them), the chamber's fill and exhaust factors per control tick; the re-application's build and
    hold pulses and the deceleration window, in control ticks."""

    hold: list[float]
    dump: list[float]
    fill: list[float]
    exhaust: list[float]
    build_ticks: int
    hold_ticks: int
    window_ticks: int


def ecu_constants(params: 'AbsParams', mode: str) -> EcuConstants:
    """The :class:`EcuConstants` of an ECU with ``params`` in ``mode``."""
    pos = params.topology.channel_position
    factor = params.slow_threshold_factor if mode == 'slow' else 1.0
    T = params.control_period
    return EcuConstants(hold=[params.hold_slip[p] * factor for p in pos],
                        dump=[params.dump_slip[p] * factor for p in pos],
                        fill=[-math.expm1(-T / params.chamber_tau[p][0]) for p in pos],
                        exhaust=[math.exp(-T / params.chamber_tau[p][1]) for p in pos],
                        build_ticks=max(1, round(params.reapply_build / T)),
                        hold_ticks=max(0, round(params.reapply_hold / T)),
                        window_ticks=max(1, round(params.ref_decel_window / T)))


@dataclass
class _Channel:
    in_cycle: bool = False      # inside an ABS cycle
    dumped: bool = False        # a dump happened in this cycle: re-apply in steps
    last_modulating: float = -math.inf
    step_count: int = 0
    failed: bool = False        # latched safe state (sensor or modulator fault)
    dumps: int = 0              # number of dump onsets (for cycling statistics)
    last_raw: int = BUILD
    last_cmd: int = BUILD
    held_ticks: int = 0         # consecutive ticks commanding HOLD
    hold_start_decel: float = math.nan   # wheel deceleration when the present hold began, rad/s²
    pressure: float = 1.0       # modelled chamber pressure, fraction of the driver's
    unstable_pressure: float = 1.0   # modelled pressure when the last dump began
    released: bool = False      # the modelled pressure fell to ``release`` of it in this dip
    top: tuple[float, float] = (-math.inf, math.nan)       # last released top: time s, speed m/s
    any_top: tuple[float, float] = (-math.inf, math.nan)   # last top of any recovery


@dataclass
class _Wheel:
    prev_speed: float = math.nan     # last valid angular speed, rad/s
    prev_decel: float = math.nan     # wheel deceleration of the previous tick, rad/s²
    failed: bool = False


class AbsController(AbsEcuBase):
    """One ABS ECU: sensed wheel speeds in, per-channel modulator commands out (constructor
    arguments: :class:`AbsEcuBase`).

    Call :meth:`update` every simulation step (or whenever new wheel speeds arrive); it computes
    only at its own control ticks and holds its output in between.
    """

    def __init__(self, params: AbsParams, rolling_radius: float, mode: str = 'on') -> None:
        super().__init__(params, rolling_radius, mode)
        k = ecu_constants(params, mode)
        self._hold, self._dump, self._fill, self._exhaust = k.hold, k.dump, k.fill, k.exhaust
        self._build_ticks, self._hold_ticks, self._window_ticks = k.build_ticks, k.hold_ticks, k.window_ticks
        T = self._period = params.control_period
        # Shortest span of samples that gives a slope: shorter ones are dominated by the
        # wheel-speed noise and the wheels' own oscillation.
        self._min_span = max(2 * T, 0.05)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Power-on state: no reference speed yet, every channel building, faults cleared."""
        n, m = self.n_sensed, self.n_channels
        self.commands = np.full(m, BUILD, dtype=np.int8)
        self.abs_active = np.zeros(m, dtype=bool)
        self.slip = np.full(n, math.nan)
        self.wheel_decel = np.full(n, math.nan)
        self.reference_speed = math.nan
        self.reference_decel = 0.0
        #: Samples (time s, speed m/s, sensed wheel) of the fastest wheel outside an ABS cycle.
        self._rolling: deque[tuple[float, float, int]] = deque(maxlen=self._window_ticks + 2)
        #: The deceleration estimate of the last ``decel_window`` ticks, oldest first.
        self._decel_history: deque[float] = deque([0.0], maxlen=self._window_ticks + 1)
        self.ticks = 0
        self._next_tick = 0.0
        self._pending: deque[tuple[int, ...]] = deque([(BUILD,) * m] * self.params.computation_lag_periods)
        self._channels = [_Channel() for _ in range(m)]
        self._wheels = [_Wheel() for _ in range(n)]
        self._faults: dict[tuple[int, int], FaultRecord] = {}

    @property
    def faults(self) -> list[FaultRecord]:
        """Every fault seen since reset (active and previously active)."""
        return list(self._faults.values())

    @property
    def active_faults(self) -> list[FaultRecord]:
        return [f for f in self._faults.values() if f.active]

    @property
    def channel_failed(self) -> np.ndarray:
        """Channels in the safe state (no modulation, driver pressure passes)."""
        return np.array([c.failed for c in self._channels])

    @property
    def dump_counts(self) -> np.ndarray:
        """Number of dump onsets per channel since reset."""
        return np.array([c.dumps for c in self._channels])

    # ------------------------------------------------------------------ faults
    def _set_condition(self, spn: int, fmi: int, present: bool, time: float, what: str) -> None:
        key = (spn, fmi)
        rec = self._faults.get(key)
        if present:
            if rec is None:
                rec = FaultRecord(spn=spn, fmi=fmi, source_address=self.params.source_address,
                                  description=f'{self.params.name} ABS: {what}: {FMI_TEXT.get(fmi, "")}',
                                  first_time=time)
                self._faults[key] = rec
            if not rec.active:
                rec.occurrence_count = min(rec.occurrence_count + 1, 126)
            rec.active = True
            rec.last_time = time
        elif rec is not None:
            rec.active = False

    def _check_sensor(self, i: int, omega: float, time: float) -> float:
        """Plausibility checks and wheel deceleration; returns the speed magnitude (rad/s), or NaN
        if the wheel's sensor has failed."""
        p = self.params
        w = self._wheels[i]
        spn = p.sensor_spn[i]
        lost = omega != omega
        s = math.nan if lost else abs(omega)
        erratic = (not lost) and (math.isinf(s) or s * self.radius > p.sensor_max_speed)
        has_prev = w.prev_speed == w.prev_speed
        rate = (not lost and not erratic and has_prev
                and abs(s - w.prev_speed) * self.radius > p.sensor_max_rate * self._period)
        for fmi, present in ((FMI_OPEN_CIRCUIT, lost), (FMI_ERRATIC, erratic), (FMI_ABNORMAL_RATE, rate)):
            if present or (spn, fmi) in self._faults:
                self._set_condition(spn, fmi, present, time,
                                    'wheel speed sensor ' + WHEEL_NAMES[p.topology.sensed_hubs[i]])
        if lost or erratic or rate:
            w.failed = True
        if w.failed:
            self.wheel_decel[i] = math.nan
            return math.nan
        w.prev_decel = self.wheel_decel[i]
        self.wheel_decel[i] = (w.prev_speed - s) / self._period if has_prev else math.nan
        w.prev_speed = s
        return s

    # ------------------------------------------------------------------ control
    def update(self, time: float, wheel_speed) -> np.ndarray:
        """Present the latest sensed wheel speeds (rad/s, sensed wheels in topology order; NaN =
        signal lost) at simulation ``time`` (s). Returns the per-channel commands now in force
        (the controller's own array: copy it to keep it).

        Computes only when a control tick is due (ticks at 0, T, 2T, …); the command computed at a
        tick is output ``computation_lag_periods`` ticks later.
        """
        if not self.due(time):
            return self.commands
        self._next_tick += self._period
        if self._next_tick <= time:
            # Called late (a coarse external clock): resume on the next period boundary.
            self._next_tick = (math.floor(time / self._period) + 1) * self._period
        self.ticks += 1
        if self.mode == 'off':
            return self.commands
        new = self._compute(time, wheel_speed)
        if self._pending:
            self._pending.append(new)
            new = self._pending.popleft()
        self.commands[:] = new
        return self.commands

    def due(self, time: float) -> bool:
        """Whether a control tick is due at simulation ``time`` (s): :meth:`update` computes."""
        return time + 1e-9 >= self._next_tick

    def _compute(self, time: float, wheel_speed) -> tuple[int, ...]:
        n = self.n_sensed
        omega = [self._check_sensor(i, float(wheel_speed[i]), time) for i in range(n)]
        valid = [i for i in range(n) if omega[i] == omega[i]]
        if not valid:
            self.reference_speed = math.nan
            self.slip[:] = math.nan
            return self._channel_commands(time)
        vref = self._reference(time, omega, valid)
        r = self.radius
        slip = self.slip
        for i in range(n):
            slip[i] = (omega[i] * r - vref) / vref if vref > 0 else 0.0   # NaN for a failed wheel
        return self._channel_commands(time)

    def _slope(self, hist: deque, point: tuple[float, float, int]) -> float:
        """Append ``point`` (time s, speed m/s, wheel) to ``hist``, drop what is older than
        ``decel_window`` (keeping two) and return the slope from the oldest to the newest sample,
        m/s² (NaN while they span less than the shortest useful interval)."""
        hist.append(point)
        while len(hist) > 2 and hist[-1][0] - hist[0][0] > self.params.ref_decel_window:
            hist.popleft()
        if len(hist) < 2:
            return math.nan
        (t0, v0, _), (t1, v1, _) = hist[0], hist[-1]
        return (v0 - v1) / (t1 - t0) if t1 - t0 >= self._min_span else math.nan

    def _forget_wheel(self, wheel: int) -> None:
        """Drop the samples ``wheel`` gave: its channel starts an ABS cycle, so while it rolled it
        was already sliding away from the vehicle speed (e.g. creeping past the peak together with
        every other wheel of the ECU)."""
        hist = self._rolling
        if any(q[2] == wheel for q in hist):
            kept = [q for q in hist if q[2] != wheel]
            hist.clear()
            hist.extend(kept)
            # The estimate returns to what it was before those samples came in.
            self.reference_decel = self._decel_history[0]

    def _reference(self, time: float, omega: list[float], valid: list[int]) -> float:
        """Reference speed (m/s) and vehicle deceleration estimate from the valid wheel speeds
        ``omega`` (rad/s); see the module docstring, step 2."""
        p = self.params
        T = self._period
        r = self.radius
        i_max = max(valid, key=lambda i: omega[i])
        v_wheel = omega[i_max] * r
        vref = self.reference_speed
        if vref != vref:
            self._slope(self._rolling, (time, v_wheel, i_max))
            self.reference_speed = v_wheel
            return v_wheel
        channels = self._channels
        cycling = any(c.in_cycle for c in channels)
        offset = p.ref_decel_offset if cycling else p.ref_decel_offset_idle
        ramp = vref - min(max(self.reference_decel + offset, p.ref_decel_min), p.ref_decel_max) * T
        decel = self.reference_decel
        # The deceleration is measured on wheels that move with the vehicle, never on the ramp.
        rolling = [i for i in valid if not channels[i].in_cycle]
        if rolling:
            # The fastest wheel whose channel is outside any ABS cycle runs at a steady working
            # slip: the slope of its speed.
            i = max(rolling, key=lambda k: omega[k])
            a = self._slope(self._rolling, (time, omega[i] * r, i))
            if a == a:
                decel = a
        else:
            # Every channel cycling: a wheel whose pressure has been held for a whole window, and
            # that has not been slowing ever faster meanwhile (beyond the peak it would: under a
            # constant torque the slip there runs away), runs at a steady slip: it slows at the
            # vehicle's rate, if that rate is a vehicle's.
            held = [self.wheel_decel[i] * r for i in valid
                    if channels[i].held_ticks >= self._window_ticks and omega[i] > 0.0
                    and 0.0 < self.wheel_decel[i] * r <= p.ref_decel_max
                    and self.wheel_decel[i] <= channels[i].hold_start_decel]
            if held:
                decel = max(held)
        for i in valid:
            ch = channels[i]
            if ch.pressure <= p.ref_release * ch.unstable_pressure:
                ch.released = True
            if not (ch.dumped and self._wheels[i].prev_decel < 0.0 <= self.wheel_decel[i]):
                continue
            # The top of a recovery after a dump. With the brake released the wheel is back at the
            # vehicle's speed: the slope between two such tops of one wheel is the deceleration,
            # and a reference above the top was wrong (a ramp too shallow makes every wheel look
            # slipping, and held in the optimum band none of them tells the speed). Any two tops of
            # one wheel lie below the vehicle by similar slips, but that slip shrinks as the
            # reference falls too fast (the recovery ends when the estimated slip is small), so
            # their slope may only lower the estimate: raised on them it runs away.
            v = (omega[i] + self.wheel_decel[i] * T) * r
            t_prev, v_prev = ch.top if ch.released else ch.any_top
            if self._min_span <= time - t_prev <= p.ref_top_window:
                a = (v_prev - v) / (time - t_prev)
                decel = a if ch.released else min(decel, a)
            ch.any_top = (time, v)
            if ch.released:
                ch.top = (time, v)
                ramp = min(ramp, v - decel * T)
        vref = max(v_wheel, ramp)
        # The vehicle's deceleration rises no faster than its brakes apply; a wheel whose speed
        # falls faster is sliding away (e.g. diving into lock before its channel first dumps).
        decel = min(decel, self.reference_decel + p.ref_decel_rise * T)
        self.reference_decel = min(max(decel, 0.0), p.ref_decel_max)
        self._decel_history.append(self.reference_decel)
        self.reference_speed = vref
        return vref

    def _channel_commands(self, time: float) -> tuple[int, ...]:
        p = self.params
        vref = self.reference_speed
        above_cutout = vref == vref and vref > p.min_speed
        alpha_threshold = p.accel_k1 * max(self.reference_decel, 0.0) / self.radius + p.accel_k2
        out = []
        for j, ch in enumerate(self._channels):
            i = j  # channel j is controlled from sensed wheel j
            if self._wheels[i].failed:
                ch.failed = True
            if ch.failed or not above_cutout:
                ch.in_cycle = ch.dumped = False
                ch.step_count = 0
                ch.pressure = ch.unstable_pressure = 1.0
                ch.last_cmd = BUILD
                ch.released = False
                ch.held_ticks = 0
                ch.last_raw = BUILD
                self.abs_active[j] = False
                out.append(BUILD)
                continue
            s = -self.slip[i]
            a = self.wheel_decel[i]
            alpha_high = a == a and a > alpha_threshold
            raw = truth_table_command(s > self._dump[j], self._hold[j] < s <= self._dump[j], alpha_high)
            if ch.dumped and a < 0.0 and raw in (DUMP, BUILD):
                # After a dump, once the wheel speeds up again the pressure is held until it stops
                # (the top of its recovery): exhausting further only deepens the dip, building
                # earlier cuts the recovery short of the vehicle speed.
                raw = HOLD
            if raw != BUILD:
                if raw != HOLD:
                    if not ch.in_cycle:
                        # An ABS cycle starts with the first pressure reduction (a hold alone,
                        # e.g. on a wheel decelerating fast while the brakes apply, does not).
                        self._forget_wheel(i)
                        ch.in_cycle = True
                    if ch.last_raw not in (DUMP, FAULT):
                        ch.dumps += 1
                    ch.dumped = True
                    ch.step_count = 0
                ch.last_modulating = time
                cmd = raw
            elif ch.in_cycle and time - ch.last_modulating > p.cycle_exit:
                ch.in_cycle = ch.dumped = False
                cmd = BUILD
            elif ch.dumped:
                # Build-hold-build re-application after the first cycle.
                phase = ch.step_count % (self._build_ticks + self._hold_ticks)
                ch.step_count += 1
                cmd = BUILD if phase < self._build_ticks else HOLD
            else:
                cmd = BUILD
            ch.last_raw = raw
            # The ECU's model of its chamber (first-order, the chamber's time constants), as a
            # fraction of the driver's pressure: what the valve timing has let in and out.
            if cmd == BUILD:
                ch.pressure += (1.0 - ch.pressure) * self._fill[j]
            elif cmd != HOLD:
                if ch.last_cmd not in (DUMP, FAULT):
                    ch.unstable_pressure = ch.pressure
                    ch.released = False
                ch.pressure *= self._exhaust[j]
            ch.held_ticks = ch.held_ticks + 1 if cmd == HOLD else 0
            if ch.held_ticks == 1:
                ch.hold_start_decel = a
            ch.last_cmd = cmd
            self.abs_active[j] = ch.in_cycle
            out.append(cmd)
        return tuple(out)
