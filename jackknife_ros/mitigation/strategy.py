"""The stability strategy: which instability is developing, and what each axle group's brakes do
about it. No ROS.

Physics (Dunn 2003 Ch. 1 and 4; spec ``models.md`` §2: a sliding tire keeps little lateral force)
-----------------------------------------------------------------------------------------------
* **Tractor jackknife** — the drive tandem locks or slides: the tractor's rear loses its lateral
  force, the trailer pushes on the kingpin and the tractor yaws into the trailer (the articulation
  runs away on the *inside* of the turn, γ more negative in a left turn). Countermeasure: release
  the drive tandem so its wheels spin up and carry lateral force again; keep the steer axle braking
  (deceleration, and the front stays steerable) and the trailer braking (a braked trailer pulls
  back on the kingpin: it stretches the rig instead of pushing it).
* **Trailer swing** — the trailer axles lock: the trailer loses lateral force and swings out of the
  turn (γ runs away on the *outside*). Countermeasure: limit the trailer's braking.
* **Plough-out** — the steer axle locks: the tractor cannot turn and goes straight on.
  Countermeasure: limit the steer axle's braking.

Each axle group has one :class:`GroupChannel`. A channel acts only on a group whose ABS is not fully
operational: a working ABS already keeps its wheels rolling, which is the countermeasure, and the
whole brake-in-turn matrix with both ABS working ends stable. That holds for the 2S/2M trailer ABS
too, although it senses one axle only and its other axle may slide: answering a warned trailer swing
on a working trailer ABS released the trailer of stable rigs with both ABS working and lengthened
their stops (held-out Monte-Carlo runs). A trailer with no ABS ECU at all has no DM1 fault to
report; the tractor relays the trailer ABS's status in EBC1 (SPN 1836) and sends it "not available",
which reads as not operational. A *lock* of the group's worst wheel that lasts (``lock_time`` beyond
``lock_slip``) releases the group; once its wheels have spun up it is re-applied as a *limit*, a
fraction of the driver's demand that rises while the wheels roll and falls while they slip beyond
the tire's peak, so the group keeps braking near what the road carries; at the full driver's demand
without a lock for ``limit_exit_time`` it is freed. While the observer warns of an instability
(CAUTION or WARNING), that instability's group is released on much weaker slip evidence
(``arm_slip``); until the hitch state has been back inside the safe region for ``safe_time`` (the
hysteresis: the safe region lies inside the divergence thresholds) it is not handed back to the
driver, and its limit rises only while its worst wheel slips less than ``held_slip``, well below the
tire's peak: there the tire keeps nearly all of its lateral force (by the friction ellipse, braking
at half the road's grip costs about 13 % of the lateral force, at the peak all of it), so the group
that holds the rig still brakes. The limits of the other groups rise at ``limit_rise_rate`` — fast
enough that a failed-ABS group returns to braking near what the road carries within a second of a
release, which is where a saved run's stopping distance is won. The cause is the warning's when it
names one, otherwise the hitch state's trend against the articulation the steer asks for. While the
observer says its hitch estimate is unsupported (it freezes its warning then), the warning is not
taken as a divergence and the measured yaw rate near the one the steer asks for stands in for the
safe region: the rig follows the driver again. The steer axle is eased only while the drive tandem
truly rolls (its worst wheel within ``steer_ease_drive_slip``, 4 %): front lateral force with a
sliding rear spins the tractor, and a rear braked near its tire's peak has little lateral force to
spare, so until the rear rolls a locked front, which cannot yaw the tractor, is the lesser evil.

XBR: braking the trailer harder stretches the rig
-------------------------------------------------
Releasing the drive tandem costs deceleration, and a braked trailer pulls back on the kingpin.
While a tractor instability is answered and the trailer's ABS works (it has been seen regulating
its wheels in this run: a trailer without an ABS ECU reports no fault either; the trailer group is
not limited), the controller asks by XBR (maximum mode) for ``xbr_deceleration``, more than the road
carries: the trailer brakes at the limit its ABS holds it at, which stretches the rig and gives
back stopping distance. A 2S/2M trailer ABS senses one axle only and the other may lock under the
extra pressure: the XBR asks only while the trailer's worst wheel slips less than its
``target_slip``. A group whose ABS has failed would lock under that pressure, so each such
group is sent at least a limit at the driver's demand (``limit`` 100 %: the arbitration never gives
a limited group more than the driver asked). Without the driver braking, with a trailer swing, or
without a working trailer ABS the XBR asks for nothing (override disabled).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from jackknife_ros.can.intervention import (
    AxleGroup,
    AxleGroupCommand,
    AxleGroupMode,
    ExternalBrakeRequest,
    XbrControlMode,
)
from jackknife_ros.mitigation.config import GroupTuning, StabilityConfig


class Instability(str, enum.Enum):
    """What is developing (the names are the warning's ``cause`` values)."""

    NONE = 'none'
    TRACTOR_JACKKNIFE = 'tractor_jackknife'
    TRAILER_SWING = 'trailer_swing'
    PLOUGH_OUT = 'plough_out'


#: The axle group whose brakes each instability is answered on.
COUNTERMEASURE_GROUP = {Instability.TRACTOR_JACKKNIFE: AxleGroup.DRIVE,
                        Instability.TRAILER_SWING: AxleGroup.TRAILER,
                        Instability.PLOUGH_OUT: AxleGroup.STEER}


def parse_cause(text: str | None) -> Instability | None:
    """The warning's ``cause`` value as :class:`Instability`; ``None`` when absent or unknown."""
    if not text:
        return None
    try:
        return Instability(text.strip())
    except ValueError:
        return None


def hitch_trend(hitch_angle: float, hitch_rate: float, steady_hitch_angle: float, turn_sign: float,
                cfg: StabilityConfig) -> Instability:
    """Instability read from the hitch state: the articulation beyond what the steer asks for
    (``hitch_angle − steady_hitch_angle``, rad) and still moving away (``hitch_rate``, rad/s), both
    on the inside of the turn (tractor jackknife) or the outside (trailer swing). ``turn_sign``:
    +1 left, −1 right, 0 straight (no side can be told: NONE)."""
    if turn_sign == 0.0 or not (math.isfinite(hitch_angle) and math.isfinite(hitch_rate)):
        return Instability.NONE
    excess = turn_sign * (hitch_angle - steady_hitch_angle)
    rate = turn_sign * hitch_rate
    if excess < -cfg.divergence_angle and rate < -cfg.divergence_rate:
        return Instability.TRACTOR_JACKKNIFE
    if excess > cfg.divergence_angle and rate > cfg.divergence_rate:
        return Instability.TRAILER_SWING
    return Instability.NONE


def hitch_safe(hitch_angle: float, hitch_rate: float, steady_hitch_angle: float, cfg: StabilityConfig) -> bool:
    """The hitch state is inside the safe region: near the articulation the steer asks for and
    not moving (an unknown state is not safe)."""
    if not (math.isfinite(hitch_angle) and math.isfinite(hitch_rate)):
        return False
    return abs(hitch_angle - steady_hitch_angle) < cfg.safe_angle and abs(hitch_rate) < cfg.safe_rate


#: The XBR's urgency: an ESC wants its brakes to follow at once.
XBR_URGENCY = 1.0


def xbr_request(braking: bool, trailer_swing: bool, abs_working: tuple[bool, bool, bool],
                trailer_mode: AxleGroupMode, trailer_slip: float, cfg: StabilityConfig) -> ExternalBrakeRequest | None:
    """The XBR of an active intervention (module docstring), ``None`` for none: maximum mode at
    ``xbr_deceleration`` while the driver brakes, no trailer swing is warned of or answered, and the
    trailer group, not limited, has a working ABS and its worst wheel within the trailer's
    ``target_slip`` (``trailer_slip``: negative braking)."""
    if not braking or trailer_swing:
        return None
    if not abs_working[AxleGroup.TRAILER] or trailer_mode != AxleGroupMode.NONE:
        return None
    if not (math.isfinite(trailer_slip) and trailer_slip >= -cfg.trailer.target_slip):
        return None
    return ExternalBrakeRequest(XbrControlMode.MAXIMUM, -cfg.xbr_deceleration, XBR_URGENCY)


def held_at_driver(command: AxleGroupCommand, abs_working: bool) -> AxleGroupCommand:
    """``command`` under an active XBR: a free group whose ABS has failed is limited to the
    driver's demand (it would lock at the XBR's pressure)."""
    if abs_working or command.mode != AxleGroupMode.NONE:
        return command
    return AxleGroupCommand(AxleGroupMode.LIMIT, 1.0)


@dataclass(slots=True)
class GroupChannel:
    """One axle group's part of the intervention (see the module docstring).

    The limit is kept as a pressure (Pa): ``limit_margin`` × the group's application pressure when
    its worst wheel broke away (slip beyond the arm threshold); it grows by ``limit_rise_rate`` per
    second while the wheels roll (slip within ``recovered_slip``) and falls by ``limit_fall_rate``
    per second while the worst wheel slips beyond ``target_slip`` (past the tire's peak, where
    braking costs lateral force); it is sent as a fraction of the driver's demand. Without the
    group's pressure (not reported) the limit starts at ``limit_initial`` × the driver's demand.
    """

    group: AxleGroup
    cfg: StabilityConfig
    mode: AxleGroupMode = AxleGroupMode.NONE
    limit: float = math.inf
    locks: int = 0
    _breakaway: float = math.nan
    _lock_t: float = 0.0
    _arm_t: float = 0.0
    _rec_t: float = 0.0
    _free_t: float = 0.0
    fraction: float = 1.0

    def reset(self) -> None:
        self.mode, self.limit, self.locks, self.fraction = AxleGroupMode.NONE, math.inf, 0, 1.0
        self._breakaway = math.nan
        self._lock_t = self._arm_t = self._rec_t = self._free_t = 0.0

    @property
    def tuning(self) -> GroupTuning:
        return self.cfg.group(self.group)

    def step(self, dt: float, slip: float, pressure: float, demand: float, braking: bool, urgent: bool,
             may_free: bool, may_act: bool = True, abs_working: bool = False) -> None:
        """Advance ``dt`` (s) with the group's worst-wheel ``slip`` (negative braking, nan unknown),
        its application ``pressure`` and the driver's ``demand`` (Pa, nan unknown).

        ``urgent``: the hitch diverges with this group's cause (released on arm evidence and kept
        released while it lasts); ``may_free``: the group may return to the driver's demand (False
        for the cause's group until the hitch state is back in the safe region); ``may_act``: False
        holds the group on the driver's demand (its memory kept), e.g. the steer axle while the
        drive tandem slides; ``abs_working``: the group's ABS reports itself fully operational: it
        keeps the group's wheels rolling (the countermeasure this channel would apply), so the
        channel does not start an intervention on the group (a deep slip reading at a low speed or
        within an ABS cycle is no lock).
        """
        c, g = self.cfg, self.tuning
        known = math.isfinite(slip)
        armed = known and slip < -g.arm_slip
        if armed and self._arm_t == 0.0:
            self._breakaway = pressure
        self._lock_t = self._lock_t + dt if known and slip < -g.lock_slip else 0.0
        self._arm_t = self._arm_t + dt if armed else 0.0
        self._rec_t = self._rec_t + dt if known and slip > -c.recovered_slip else 0.0
        lock = self._lock_t >= c.lock_time - 1e-9
        armed_lock = urgent and not abs_working and self._arm_t >= c.arm_time - 1e-9
        locked = lock or armed_lock
        if self.mode == AxleGroupMode.NONE:
            if braking and may_act and not abs_working and (lock or armed_lock):
                self._release(demand)
            elif (braking and may_act and not abs_working and urgent and c.warning_limit < 1.0
                  and math.isfinite(demand) and demand > 0.0):
                # Warned before its wheels slip: the group gives up braking for lateral force now,
                # the earlier the more it saves (held below held_slip from here on).
                self.mode, self.limit, self._free_t = AxleGroupMode.LIMIT, c.warning_limit * demand, 0.0
        elif self.mode == AxleGroupMode.RELEASE:
            # Re-applied once the wheels roll again, urgent or not: a released group does not brake,
            # and while urgent its limit does not rise (below).
            if self._rec_t >= c.recovered_time - 1e-9:
                self.mode = AxleGroupMode.LIMIT
                self._free_t = 0.0
        elif locked:
            self._release(demand)
        elif known and slip < -g.target_slip:
            # Beyond the target the tire trades lateral force for braking: ease the limit.
            self.limit *= 1.0 - g.limit_fall_rate * dt
            self._free_t = 0.0
        elif known and not urgent and (may_free or slip > -c.held_slip):
            # Below the target slip the road carries more: raise the limit (a slip controller around
            # the target, which keeps the wheels rolling). The cause's group, until the hitch state
            # is back in the safe region, brakes more only while it slips less than held_slip (its
            # lateral force is what holds the rig) and is not handed back.
            self.limit *= 1.0 + g.limit_rise_rate * dt
            if math.isfinite(demand) and demand > 0.0:
                self.limit = min(self.limit, demand)     # beyond the driver's demand it means nothing
            free = may_free and not (math.isfinite(demand) and self.limit < demand)
            self._free_t = self._free_t + dt if free else 0.0
            if self._free_t >= c.limit_exit_time - 1e-9:
                self.mode, self.limit = AxleGroupMode.NONE, math.inf
        self.fraction = self._fraction(demand, may_act)

    def _release(self, demand: float) -> None:
        c = self.cfg
        self.mode = AxleGroupMode.RELEASE
        p = self._breakaway
        if math.isfinite(p) and p > 0.0:
            self.limit = self.tuning.limit_margin * p
        elif math.isfinite(demand) and demand > 0.0:
            self.limit = c.limit_initial * demand
        self.locks += 1
        self._rec_t = 0.0

    def _fraction(self, demand: float, may_act: bool) -> float:
        if self.mode == AxleGroupMode.NONE or not may_act:
            return 1.0
        if self.mode == AxleGroupMode.RELEASE:
            return 0.0
        if not (math.isfinite(demand) and demand > 0.0):
            return 1.0
        return min(1.0, self.limit / demand)

    def command(self) -> AxleGroupCommand:
        """The frame's command for this group (a held group asks for nothing)."""
        if self.mode == AxleGroupMode.NONE or self.fraction >= 1.0:
            return AxleGroupCommand(AxleGroupMode.NONE)
        if self.mode == AxleGroupMode.RELEASE or self.fraction <= 0.0:
            return AxleGroupCommand(AxleGroupMode.RELEASE)
        return AxleGroupCommand(AxleGroupMode.LIMIT, self.fraction)
