"""Observer sensor samples from decoded J1939 groups (the J1939 bridge's core; no ROS import).

What a real truck's bus gives the observer (spec ``can.md``):

* **VDC2** (10 ms): steering-wheel angle, yaw rate, lateral and longitudinal acceleration → one
  :class:`ImuSample` and one :class:`SteeringSample` per frame. Sent by a vehicle dynamics sensor
  cluster (0x3E) or, on many tractors, by the brake controller (0x0B), whose ESC module carries
  the yaw-rate and lateral-acceleration sensor.
* **HRW** (tractor ABS, 20 ms): absolute speeds of the front axle (L1, R1) and the first drive axle
  (L2, R2); **HRW from the trailer ABS** (20 ms): its sensed axle (L4, R4) in the front slots.
* **EBC2** (tractor ABS, 100 ms): front axle speed and relative speeds of front, rear 1 and rear 2
  wheels → L1 R1 L2 R2 L3 R3. The relative speeds saturate at ±7.8125 km/h; a saturated value
  (a locking or spinning wheel) is *not* a measurement and is dropped (``nan``), and so is a hub
  speed it would build outside the wheel-speed range (0–250.996 km/h).
* **CCVS1** (100 ms, engine, cab controller, instrument cluster or brakes): wheel-based vehicle
  speed. Used only when no wheel speed at all is fresh (``ccvs1_fallback``): then it stands for
  the front axle (L1 = R1 = vehicle speed), flagged in :attr:`J1939SensorAssembler.wheel_source`.
* **EBC1** and **DM1**: brake-system state and faults, kept for diagnostics.

Each group is read from the source addresses in :data:`DEFAULT_SOURCES` (or the caller's), most
preferred first: a frame from a less preferred sender is used only while no more preferred one is
fresh, so two ECUs sending the same group never interleave.

Per hub the newest *fresh* value wins in the order HRW, EBC2, CCVS1; a group is fresh for
``MISSED_CYCLES_FOR_TIMEOUT`` (3) nominal periods after its last valid frame. J1939 "not available"
and "error" values arrive as ``None`` from :class:`~jackknife_ros.can.decoder.J1939Decoder` and
become ``nan`` here, never a number. A wheel-speed sample is stamped with the time of the frame
that triggered it; values from the other groups in it are at most their freshness window older.

Times are the caller's (the bridge uses its node clock), seconds; speeds m/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from jackknife_ros.can.database import J1939Database, load_database
from jackknife_ros.can.decoder import readable_frames
from jackknife_ros.can.groups import Ccvs1, Decoded, Dm1, Ebc1, Ebc2, Hrw, Vdc2
from jackknife_ros.can.ids import KMH, MISSED_CYCLES_FOR_TIMEOUT, SA_TRACTOR_ABS, SA_TRAILER_ABS, SA_VDC
from jackknife_ros.observer.sensor_assembly import (
    BrakeStatusSample,
    ImuSample,
    SteeringSample,
    WheelSpeedSample,
)
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_FAILED, ABS_READY, HUB_NAMES

N_HUBS = len(HUB_NAMES)
#: EBC2 relative-speed range (±7.8125 km/h), m/s: values at either end are saturated.
EBC2_RELATIVE_LIMIT = 7.8125 * KMH
#: EBC2 relative-speed resolution (1/16 km/h), m/s: a hub speed this little below 0 is a rounding
#: artefact at standstill and reads as 0; further below is not a speed.
EBC2_RESOLUTION = KMH / 16
#: EBC2 relative-speed slots → hub index (front L/R, rear axle 1 L/R, rear axle 2 L/R).
_EBC2_HUBS = (0, 1, 2, 3, 4, 5)
#: HRW slots → hub index, by frame (the trailer ABS sends its sensed axle 4 as "front").
_HRW_HUBS = {'HRW': (0, 1, 2, 3), 'HRW_Trailer': (6, 7)}
#: Frames the observer needs (monitored for timeouts by the bridge).
SENSOR_FRAMES = ('VDC2', 'HRW', 'HRW_Trailer', 'EBC2', 'CCVS1', 'EBC1')

# J1939 addresses of the usual senders (J1939 preferred addresses; 0x3E and 0xC8 from can.md).
SA_ENGINE = 0x00               #: engine #1
SA_INSTRUMENT_CLUSTER = 0x17   #: instrument cluster #1
SA_CAB_CONTROLLER = 0x31       #: cab controller, primary
#: Source addresses each group is read from, most preferred first.
DEFAULT_SOURCES: Mapping[str, tuple[int, ...]] = {
    'VDC2': (SA_VDC, SA_TRACTOR_ABS),
    'HRW': (SA_TRACTOR_ABS,),
    'HRW_Trailer': (SA_TRAILER_ABS,),
    'EBC2': (SA_TRACTOR_ABS,),
    'CCVS1': (SA_TRACTOR_ABS, SA_ENGINE, SA_INSTRUMENT_CLUSTER, SA_CAB_CONTROLLER),
    'EBC1': (SA_TRACTOR_ABS, SA_CAB_CONTROLLER),
    'DM1': (SA_TRACTOR_ABS,),
    'DM1_Trailer': (SA_TRAILER_ABS,),
}
_nan = math.nan


def bridge_sources(database: J1939Database,
                   overrides: Mapping[str, Sequence[int]] | None = None) -> dict[str, tuple[int, ...]]:
    """What the bridge reads: :data:`DEFAULT_SOURCES` with ``overrides``, every other frame the
    decoder knows (plant I/O, brake control) not at all.

    :raises ValueError: ``overrides`` names a frame the bridge does not read.
    """
    unknown = set(overrides or {}) - set(DEFAULT_SOURCES)
    if unknown:
        raise ValueError(f'the bridge reads no frame {", ".join(sorted(unknown))} '
                         f'(it reads {", ".join(DEFAULT_SOURCES)})')
    out: dict[str, tuple[int, ...]] = {n: () for n in readable_frames(database)}
    out.update(DEFAULT_SOURCES)
    out.update({n: tuple(v) for n, v in (overrides or {}).items()})
    return out


def _f(x: float | None) -> float:
    """J1939 value → float; ``None`` (not available / error) → ``nan``."""
    return _nan if x is None else float(x)


@dataclass
class _HubValue:
    value: float = _nan
    time: float = _nan


class J1939SensorAssembler:
    """Keeps the newest valid J1939 sensor values and turns them into observer samples.

    :param database: the DBC (for the nominal periods and the wheel-speed range); default the
        project's.
    :param sources: accepted senders per frame, most preferred first (default
        :data:`DEFAULT_SOURCES`); the decoder filters by the same map, this only ranks.
    :param use_ebc2: fill hubs from EBC2 where HRW is missing or stale.
    :param ccvs1_fallback: with no fresh wheel speed, use CCVS1 vehicle speed for L1/R1.
    """

    def __init__(self, database: J1939Database | None = None, *,
                 sources: Mapping[str, Sequence[int]] = DEFAULT_SOURCES, use_ebc2: bool = True,
                 ccvs1_fallback: bool = True) -> None:
        db = database or load_database()
        self.use_ebc2 = bool(use_ebc2)
        self.ccvs1_fallback = bool(ccvs1_fallback)
        self._sources = {n: tuple(v) for n, v in sources.items()}
        self._window = {name: MISSED_CYCLES_FOR_TIMEOUT * (db.period(name) or math.inf)
                        for name in set(SENSOR_FRAMES) | set(self._sources)}
        speed = db.layout('HRW').by_name['FrontAxleLeftWheelSpeed']
        #: Largest wheel speed the bus can carry, m/s (250.996 km/h).
        self.max_wheel_speed = (speed.raw_max * speed.scale + speed.offset) * speed.si
        self._hrw = [_HubValue() for _ in range(N_HUBS)]
        self._hrw_window = [self._window['HRW_Trailer'] if h in (6, 7) else self._window['HRW']
                            for h in range(N_HUBS)]
        self._ebc2 = [_HubValue() for _ in range(N_HUBS)]
        self._ccvs1 = _HubValue()
        self._last_from: dict[tuple[str, int], float] = {}
        #: Where each hub's value in the last wheel sample came from: 'HRW', 'EBC2', 'CCVS1', ''.
        self.wheel_source: list[str] = [''] * N_HUBS
        #: EBC2 relative speeds dropped because they sat at the range limit.
        self.ebc2_saturated = 0
        #: EBC2 hub speeds dropped because front axle + relative speed left the wheel-speed range.
        self.ebc2_out_of_range = 0
        #: Frames set aside because a more preferred sender of the same group was fresh.
        self.deferred = 0
        self.ebc1: Ebc1 | None = None
        self.ebc1_time = _nan
        self.dm1: dict[int, Dm1] = {}
        self.last_vdc2_time = _nan

    # ----------------------------------------------------------------------------------------
    def update(self, d: Decoded, now: float) -> list[ImuSample | SteeringSample | WheelSpeedSample | BrakeStatusSample]:
        """Take one decoded frame received at ``now`` (s); return the samples it produces."""
        v: Any = d.value
        if isinstance(v, Dm1):
            self.dm1[d.source] = v
            return []
        if not self._preferred(d.name, d.source, now):
            self.deferred += 1
            return []
        if isinstance(v, Vdc2):
            self.last_vdc2_time = now
            return [ImuSample(now, _f(v.yaw_rate), _f(v.lateral_acceleration),
                              _f(v.longitudinal_acceleration)),
                    SteeringSample(now, _f(v.steering_wheel_angle))]
        if isinstance(v, Hrw):
            slots = (v.front_left, v.front_right, v.rear_left, v.rear_right)
            for hub, x in zip(_HRW_HUBS[d.name], slots):
                self._hrw[hub] = _HubValue(_f(x), now)
            return [self.wheel_sample(now)]
        if isinstance(v, Ebc2):
            self._take_ebc2(v, now)
            return [self.wheel_sample(now)] if self.use_ebc2 else []
        if isinstance(v, Ccvs1):
            self._ccvs1 = _HubValue(_f(v.wheel_based_vehicle_speed), now)
            if self.ccvs1_fallback and not self._any_wheel_fresh(now):
                return [self.wheel_sample(now)]
            return []
        if isinstance(v, Ebc1):
            self.ebc1, self.ebc1_time = v, now
            return [self.brake_sample(now)]
        return []

    def brake_sample(self, now: float) -> BrakeStatusSample:
        """The brake demand and ABS states of the newest EBC1 (SPN 521, 1243, 563, 1836); the
        trailer ABS counts as failed while its ECU reports a fault in DM1, and while EBC1's trailer
        ABS status is "not available": the tractor relays the trailer ABS's status (ISO 11992), so
        "not available" means no trailer ABS reports (none fitted, or its link lost) — a trailer
        without an ABS ECU has no DM1 fault to report and must not pass for a working one."""
        e = self.ebc1
        if e is None:
            return BrakeStatusSample(now)
        if e.abs_fully_operational is False:
            tractor = ABS_FAILED
        elif e.abs_active:
            tractor = ABS_ACTIVE
        else:
            tractor = ABS_READY if e.abs_fully_operational else _nan
        dm = self.dm1.get(SA_TRAILER_ABS)
        if dm is not None and dm.faults:
            trailer = ABS_FAILED
        elif e.trailer_abs_active is None:
            trailer = ABS_FAILED
        else:
            trailer = ABS_ACTIVE if e.trailer_abs_active else ABS_READY
        return BrakeStatusSample(now, _f(e.brake_pedal_position), tractor, trailer)

    def _preferred(self, name: str, source: int, now: float) -> bool:
        """Record a frame of ``name`` from ``source``; True unless a sender listed before it sent
        the same group within its freshness window."""
        self._last_from[name, source] = now
        window = self._window.get(name, 0.0)
        for sa in self._sources.get(name, ()):
            if sa == source:
                return True
            if now - self._last_from.get((name, sa), -math.inf) <= window:
                return False
        return True

    def _take_ebc2(self, v: Ebc2, now: float) -> None:
        front = _f(v.front_axle_speed)
        for hub, rel in zip(_EBC2_HUBS, v.relative_speed):
            r = _f(rel)
            if math.isfinite(r) and abs(r) >= EBC2_RELATIVE_LIMIT - 1e-9:
                self.ebc2_saturated += 1
                r = _nan
            speed = front + r
            if -EBC2_RESOLUTION <= speed < 0.0:
                speed = 0.0
            elif not 0.0 <= speed <= self.max_wheel_speed and math.isfinite(speed):
                self.ebc2_out_of_range += 1
                speed = _nan
            self._ebc2[hub] = _HubValue(speed, now)

    def _fresh(self, hv: _HubValue, window: float, now: float) -> bool:
        return math.isfinite(hv.value) and now - hv.time <= window

    def _any_wheel_fresh(self, now: float) -> bool:
        return any(self._fresh(self._hrw[h], self._hrw_window[h], now) for h in range(N_HUBS)) or (
            self.use_ebc2 and any(self._fresh(e, self._window['EBC2'], now) for e in self._ebc2))

    def wheel_sample(self, now: float) -> WheelSpeedSample:
        """The merged wheel speeds at ``now``: HRW, else EBC2, else (all empty) CCVS1; else ``nan``."""
        out = [_nan] * N_HUBS
        src = [''] * N_HUBS
        for h in range(N_HUBS):
            if self._fresh(self._hrw[h], self._hrw_window[h], now):
                out[h], src[h] = self._hrw[h].value, 'HRW'
            elif self.use_ebc2 and self._fresh(self._ebc2[h], self._window['EBC2'], now):
                out[h], src[h] = self._ebc2[h].value, 'EBC2'
        if not any(src) and self.ccvs1_fallback and self._fresh(self._ccvs1, self._window['CCVS1'], now):
            out[0] = out[1] = self._ccvs1.value
            src[0] = src[1] = 'CCVS1'
        self.wheel_source = src
        return WheelSpeedSample(now, tuple(out))

    def ccvs1_speed(self, now: float) -> float:
        """CCVS1 vehicle speed if fresh, else ``nan`` (m/s)."""
        return self._ccvs1.value if self._fresh(self._ccvs1, self._window['CCVS1'], now) else _nan

    def ebc1_fresh(self, now: float) -> bool:
        return self.ebc1 is not None and now - self.ebc1_time <= self._window['EBC1']
