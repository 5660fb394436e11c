"""Jackknife warning on the hitch phase plane (γ, q) (spec ``models.md`` §8, Dunn 2003 Ch. 6).

The source draws a "loss-of-control" box on the hitch phase plane (|γ| ≤ 8°, |q| ≤ 8°/s, called
arbitrary there) and looks for the trajectory's change of inflection, i.e. its divergence from the
origin, as the early sign. This module turns that into three levels with explicit rules, for any
hitch-angle estimator (the EKF and both baselines go through the same logic).

Definitions
-----------
*box*
    ``|γ| ≤ hitch_angle_limit`` and ``|q| ≤ hitch_rate_limit``.
*diverging* ("no inflection yet")
    The trajectory moves away from the origin, ``γ·q > 0`` with ``|q| ≥ min_outward_rate``, and is
    still accelerating away, ``q·q̇ > 0``. A stable response to steering also starts like this, but
    bends back (``q̇`` changes sign) before it gets far; a jackknife does not.
    Also diverging: the hitch *acceleration* points outward, ``γ·q̇ > 0`` with
    ``|q̇| ≥ min_outward_accel`` (0 disables this branch), whatever the sign of ``q``. A jackknife
    that starts from the steady articulation of a curve (``q ≈ 0`` or still returning, typical of
    Phase II braking at peak lateral acceleration) is outward in ``q̇`` 0.05–0.1 s before ``q``
    crosses ``min_outward_rate``; the time-to-limit test then decides, as for the rate branch.
    Also diverging: ``|q|`` beyond ``rate_approach_fraction`` of the rate limit and still growing,
    ``q·q̇ > 0``, whatever the sign of ``γ`` (0 disables this branch). A trailer that swings back
    through the lane's articulation faster than the box allows leaves it through the rate limit
    while ``γ`` still points the other way (``γ·q < 0``): an abrupt lane change, or the driver's
    correction in a curve before the brakes go on. The first two branches never see that exit
    coming; the time-to-limit test, which includes the rate limit, decides here too. This branch
    needs the estimator's own prediction (``predictor``): a constant-acceleration trend cannot tell
    a swing that peaks just below the rate limit (``q̇`` falls to zero at the peak) from one that
    crosses it, and calls every brisk lane change diverging.
    ``q̇`` is low-passed with ``hitch_accel_time_constant`` for this test (estimators' q̇ is noisy).
*time to limit* τ_L
    When the estimator can predict its own state (the EKF integrates its nonlinear model forward
    with the current steer and speed trend, the filtered wheel slips held or, for a wheel whose slip
    is falling fast, extrapolated toward lock), τ_L is the predicted time
    until that trajectory leaves the box. Without a predictor (``prediction: trend``) it is the time
    until the constant-hitch-acceleration extrapolation ``γ + qτ + q̇τ²/2``, ``q + q̇τ`` leaves it.
    Only evaluated while diverging, so the (costly) model prediction runs only then.
    A predicted trajectory whose ``|q|`` has inflected (fallen below ``prediction.inflection_fraction``
    of its predicted peak) before leaving the box is approaching a steady state, not diverging:
    τ_L = ∞ (the held steer is the prediction's assumption, not the driver's).

Levels and rules
----------------
``WARNING``  the estimated state is outside the box for ``warning_confirm_time``. It is held for at
    least ``warning_min_hold`` and released only after the state has been inside the *release box*
    (the box scaled by ``release_fraction``) for ``warning_release_time``; the level then falls to
    CAUTION if the CAUTION condition holds, else to OK. With ``latch_warning`` it is held until
    :meth:`JackknifeWarning.reset` or standstill.
``CAUTION``  armed, diverging and ``τ_L ≤ caution_time_to_limit`` for ``caution_confirm_time``; or
    armed and the brake-risk prediction's time to leave the box ``≤ caution_risk_time_to_limit``
    for ``caution_risk_confirm_time`` (its inputs come off the bus, not from the noisy estimate).
    Held for at least ``caution_min_hold``; released after the condition "diverging and
    ``τ_L ≤ caution_release_time_to_limit``" (a longer horizon: hysteresis), or the brake risk
    within the longer of the two horizons, has been false for ``caution_release_time``.
``OK``       otherwise.

Arming (false-alarm suppression): below ``disarm_speed`` no new CAUTION or WARNING is raised and a
CAUTION is dropped; above ``arm_speed`` the warning is armed again. An active WARNING is not cleared
by slowing down, only by its release rule or by standstill (``speed < standstill_speed``).
While the estimate is flagged invalid (``valid=False``; the observer does so once σ_γ exceeds
``valid_std_fraction`` of the hitch-angle limit) the level is frozen: it neither escalates
nor releases on data the estimator itself does not trust.

What the suppression costs: a jackknife that develops entirely below ``arm_speed`` (default
5 m/s = 18 km/h) is not warned. At those speeds the observer runs its kinematic (no-slip) model,
which cannot represent a tire-force-limited divergence anyway, so a warning there would rest on
nothing; large articulation in a walking-speed yard turn is the normal, controlled case. The
hysteresis band and the confirmation times delay a CAUTION by ``caution_confirm_time`` and a
WARNING by ``warning_confirm_time`` after the condition first holds.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable, Iterator

from jackknife_ros.common.config import Config, setting

_RAD = math.pi / 180.0


class WarningLevel(enum.IntEnum):
    """Jackknife warning level, ordered by severity."""

    OK = 0
    CAUTION = 1
    WARNING = 2


# The members as module constants: an enum attribute lookup costs ~0.15 µs, several per step.
_OK, _CAUTION, _WARNING = WarningLevel.OK, WarningLevel.CAUTION, WarningLevel.WARNING
_isfinite = math.isfinite
_isnan = math.isnan
_nan = math.nan
_inf = math.inf

@dataclass(frozen=True)
class WarningConfig(Config):
    """Phase-plane warning tuning (the ``warning:`` section of ``observer.yaml``). Fields in SI (rad,
    rad/s, s, m/s); the file gives the box and the outward thresholds in degrees."""

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    hitch_angle_limit: float = setting(8.0, 'deg', 'safe box: hitch angle limit (source: ±8°)',
                                       key='hitch_angle_limit_deg', gt=0, le=90, scale=_RAD)
    hitch_rate_limit: float = setting(8.0, 'deg/s', 'safe box: hitch rate limit (source: ±8°/s)',
                                      key='hitch_rate_limit_deg_s', gt=0, scale=_RAD)
    warning_confirm_time: float = setting(0.015, 's', 'outside the box this long before WARNING', ge=0)
    warning_min_hold: float = setting(2.0, 's', 'WARNING held at least this long', ge=0)
    warning_release_time: float = setting(1.0, 's', 'inside the release box this long to release WARNING',
                                          ge=0)
    release_fraction: float = setting(0.75, '', 'release box = box × this (hysteresis)', gt=0, le=1)
    valid_std_fraction: float = setting(0.25, '', 'the estimate is valid (the warning may change level) while '
                                        'σ_γ ≤ this × hitch_angle_limit', gt=0, le=1)
    latch_warning: bool = setting(False, '', 'hold WARNING until reset or standstill')
    caution_time_to_limit: float = setting(0.25, 's', 'CAUTION when diverging and the predicted time to '
                                           'leave the box is at most this', ge=0)
    caution_release_time_to_limit: float = setting(2.5, 's', 'CAUTION kept while the time to limit stays '
                                                   'at most this (hysteresis)', ge=0)
    caution_confirm_time: float = setting(0.05, 's', 'CAUTION condition holds this long before CAUTION',
                                          ge=0)
    caution_risk_time_to_limit: float = setting(1.5, 's', 'CAUTION when the brake-risk prediction leaves the box '
                                                'within this', ge=0)
    caution_risk_confirm_time: float = setting(0.0, 's', 'brake-risk CAUTION condition holds this long before '
                                               'CAUTION', ge=0)
    caution_min_hold: float = setting(1.0, 's', 'CAUTION held at least this long', ge=0)
    caution_release_time: float = setting(0.5, 's', 'keep condition false this long to release CAUTION',
                                          ge=0)
    min_outward_rate: float = setting(1.0, 'deg/s', 'diverging needs |q| at least this',
                                      key='min_outward_rate_deg_s', ge=0, scale=_RAD)
    min_outward_accel: float = setting(5.0, 'deg/s²', 'outward hitch acceleration that also counts as '
                                       'diverging (0 disables)', key='min_outward_accel_deg_s2', ge=0,
                                       scale=_RAD)
    rate_approach_fraction: float = setting(0.5, '', 'with a model prediction, also diverging when |q| grows '
                                            'beyond this × hitch_rate_limit (0 disables)', ge=0, le=1)
    hitch_accel_time_constant: float = setting(0.05, 's', 'low-pass of q̇ for the divergence test (0: none)',
                                               ge=0)
    prediction: str = setting('model', '', "time to limit from the estimator's model or a constant-"
                              'acceleration trend', choices=('model', 'trend'))
    prediction_horizon: float = setting(2.5, 's', 'how far ahead the time to limit is predicted', gt=0)
    arm_speed: float = setting(5.0, 'm/s', 'warning armed above this speed', ge=0)
    disarm_speed: float = setting(4.0, 'm/s', 'no new CAUTION/WARNING below this speed', ge=0)
    standstill_speed: float = setting(0.5, 'm/s', 'below this a WARNING is cleared', ge=0)

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        if self.caution_release_time_to_limit < self.caution_time_to_limit:
            yield 'caution_release_time_to_limit', 'must be ≥ caution_time_to_limit (hysteresis)'
        if self.prediction_horizon < self.caution_release_time_to_limit:
            yield 'prediction_horizon', 'must be ≥ caution_release_time_to_limit'
        if self.arm_speed < self.disarm_speed:
            yield 'arm_speed', 'must be ≥ disarm_speed (hysteresis)'


def trend_time_to_limit(gamma: float, rate: float, accel: float, gamma_limit: float, rate_limit: float,
                        horizon: float) -> float:
    """Time (s) until ``γ + qτ + q̇τ²/2`` or ``q + q̇τ`` leaves the box, ``inf`` if not within ``horizon``.

    Zero if the state is already outside.
    """
    if abs(gamma) > gamma_limit or abs(rate) > rate_limit:
        return 0.0
    best = math.inf
    # Hitch rate: linear in τ.
    if accel != 0.0:
        for lim in (rate_limit, -rate_limit):
            tau = (lim - rate) / accel
            if 0.0 <= tau < best:
                best = tau
    # Hitch angle: quadratic ½ a τ² + q τ + (γ ∓ L) = 0, smallest non-negative root.
    for lim in (gamma_limit, -gamma_limit):
        c = gamma - lim
        if accel == 0.0:
            if rate != 0.0:
                tau = -c / rate
                if 0.0 <= tau < best:
                    best = tau
            continue
        disc = rate * rate - 2.0 * accel * c
        if disc < 0.0:
            continue
        sq = math.sqrt(disc)
        for tau in ((-rate - sq) / accel, (-rate + sq) / accel):
            if 0.0 <= tau < best:
                best = tau
    return best if best <= horizon else math.inf


class JackknifeWarning:
    """Three-level jackknife warning on the hitch phase plane; see the module docstring for the rules.

    Call :meth:`update` once per estimator step with the estimate and the forward speed.
    """

    def __init__(self, config: WarningConfig | None = None) -> None:
        self.config = c = config or WarningConfig()
        c.validate()
        # Made once (the config is frozen): the brake risk's keep horizon, the rate-approach
        # branch's threshold (0 disabled).
        self._risk_keep = max(c.caution_release_time_to_limit, c.caution_risk_time_to_limit)
        self._approach_rate = c.rate_approach_fraction * c.hitch_rate_limit
        self.reset()

    def reset(self) -> None:
        """Back to OK, armed state unknown (armed once the speed exceeds ``arm_speed``)."""
        self.level = _OK
        self.armed = False
        self.diverging = False
        self.outside = False
        self.time_to_limit = math.inf
        self.risk_time = math.inf
        self.cause = ''
        self.reason = ''
        self._warn_since = math.nan      # first time the box condition held (confirmation)
        self._warn_start = math.nan      # time WARNING was raised
        self._inside_since = math.nan    # first time inside the release box while in WARNING
        self._caution_cond_since = math.nan
        self._risk_cond_since = math.nan
        self._caution_start = math.nan
        self._caution_false_since = math.nan
        self._last_t = math.nan
        self._qd_f = math.nan            # low-passed hitch acceleration (divergence test)

    # ----------------------------------------------------------------------------------------------
    def update(self, t: float, hitch_angle: float, hitch_rate: float, hitch_accel: float, speed: float,
               valid: bool = True, predictor: Callable[[float], float] | None = None,
               risk_time: float = _inf, risk_cause: str = '') -> WarningLevel:
        """Advance the warning to time ``t`` (s) and return the level.

        ``hitch_angle`` (rad), ``hitch_rate`` (rad/s), ``hitch_accel`` (rad/s², the estimator's q̇),
        ``speed`` (m/s). ``predictor(horizon)`` returns the estimator's predicted time to leave the
        box (s, ``inf`` if it stays inside within ``horizon``; only asked while inside it); ``None``
        means extrapolate the trend.
        ``risk_time`` (s) is the brake-risk prediction's time to leave the box (the demand about to
        lock an axle whose ABS has failed; :mod:`jackknife_ros.observer.brake_risk`) and
        ``risk_cause`` its cause: it raises and keeps CAUTION like a diverging trajectory does.
        Non-finite inputs count as ``valid=False``.
        """
        c = self.config
        if not (_isfinite(t) and (_isnan(self._last_t) or t >= self._last_t)):
            return self.level
        prev_t = self._last_t
        self._last_t = t
        g, q, qd = hitch_angle, hitch_rate, hitch_accel
        if not (_isfinite(g) and _isfinite(q)):
            valid = False
        if not _isfinite(qd):
            qd = 0.0
        tau = c.hitch_accel_time_constant
        if tau > 0.0:
            # The estimators' q̇ is noisy (a model output at the posterior): filtered, the
            # divergence test does not flicker on and off through the confirmation time.
            if _isnan(self._qd_f) or not _isfinite(dt_prev := t - prev_t):
                self._qd_f = qd
            else:
                self._qd_f += dt_prev / (tau + dt_prev) * (qd - self._qd_f)
            qd = self._qd_f

        if _isfinite(speed):
            if speed >= c.arm_speed:
                self.armed = True
            elif speed < c.disarm_speed:
                self.armed = False
            standstill = speed < c.standstill_speed
        else:
            standstill = False

        if not valid:
            self.reason = 'estimate invalid: level frozen'
            return self.level

        # Locals first, the attributes once: this runs on every step of every estimator.
        outside = abs(g) > c.hitch_angle_limit or abs(q) > c.hitch_rate_limit
        approach = self._approach_rate
        diverging = ((g * q > 0.0 and abs(q) >= c.min_outward_rate and q * qd > 0.0)
                     or (c.min_outward_accel > 0.0 and g * qd > 0.0 and abs(qd) >= c.min_outward_accel)
                     or (approach > 0.0 and predictor is not None and q * qd > 0.0 and abs(q) >= approach))
        self.outside = outside
        self.diverging = diverging
        if diverging:
            if outside:
                # Every prediction from outside the box is 0 s: none is run (the EKF's would be,
                # on every step of a jackknife once the box is left).
                ttl = 0.0
            elif predictor is not None and c.prediction == 'model':
                ttl = predictor(c.prediction_horizon)
            else:
                ttl = trend_time_to_limit(g, q, qd, c.hitch_angle_limit, c.hitch_rate_limit, c.prediction_horizon)
            ttl_div = ttl
        else:
            ttl = 0.0 if outside else _inf
            ttl_div = _inf
        risk = risk_time if risk_time == risk_time else _inf     # nan: no risk known
        self.risk_time = risk
        if risk < ttl:
            ttl = risk
        self.time_to_limit = ttl
        self.cause = cause = risk_cause if risk <= c.caution_release_time_to_limit else ''

        # --- CAUTION condition with enter / release hysteresis --------------------------------------
        # The two conditions are confirmed apart: the divergence test reads a noisy estimate, the
        # brake risk a pedal and the ABS states off the bus, which do not flicker. Each "since" is
        # when its condition began to hold (nan while it does not).
        armed = self.armed
        diverging_enter = armed and ttl_div <= c.caution_time_to_limit
        risk_enter = armed and risk <= c.caution_risk_time_to_limit
        caution_keep = armed and (ttl_div <= c.caution_release_time_to_limit or risk <= self._risk_keep)
        if not diverging_enter:
            self._caution_cond_since = _nan
        elif _isnan(self._caution_cond_since):
            self._caution_cond_since = t
        if not risk_enter:
            self._risk_cond_since = _nan
        elif _isnan(self._risk_cond_since):
            self._risk_cond_since = t
        caution_confirmed = ((diverging_enter and t - self._caution_cond_since >= c.caution_confirm_time - 1e-9)
                             or (risk_enter and t - self._risk_cond_since >= c.caution_risk_confirm_time - 1e-9))

        # --- WARNING -------------------------------------------------------------------------------
        if self.level == _WARNING:
            if standstill:
                self._set(_OK, t, 'standstill')
                return self.level
            if c.latch_warning:
                self.reason = 'warning latched'
                return self.level
            rel = c.release_fraction
            inside_rel = abs(g) <= rel * c.hitch_angle_limit and abs(q) <= rel * c.hitch_rate_limit
            if inside_rel:
                if _isnan(self._inside_since):
                    self._inside_since = t
            else:
                self._inside_since = _nan
            if (t - self._warn_start >= c.warning_min_hold and inside_rel
                    and t - self._inside_since >= c.warning_release_time - 1e-9):
                if caution_keep:
                    self._set(_CAUTION, t, 'warning released, still diverging')
                else:
                    self._set(_OK, t, 'warning released: back inside the box')
            return self.level

        if outside and armed:
            if _isnan(self._warn_since):
                self._warn_since = t
            if t - self._warn_since >= c.warning_confirm_time - 1e-9:
                self._set(_WARNING, t, 'hitch state outside the safe box')
                return self.level
        else:
            self._warn_since = _nan

        # --- CAUTION -------------------------------------------------------------------------------
        if self.level == _CAUTION:
            if not armed:
                self._set(_OK, t, 'disarmed (low speed)')
                return self.level
            if caution_keep:
                self._caution_false_since = _nan
            elif _isnan(self._caution_false_since):
                self._caution_false_since = t
            if (not caution_keep and t - self._caution_start >= c.caution_min_hold
                    and t - self._caution_false_since >= c.caution_release_time - 1e-9):
                self._set(_OK, t, 'caution released: trajectory no longer diverging')
            return self.level

        if caution_confirmed:
            why = f'brake risk ({cause.replace("_", " ")})' if risk_enter else 'diverging'
            self._set(_CAUTION, t, f'{why}, time to limit {ttl:.2f} s')
        return self.level

    def _set(self, level: WarningLevel, t: float, reason: str) -> None:
        self.level = level
        self.reason = reason
        if level == _WARNING:
            self._warn_start = t
            self._inside_since = math.nan
        elif level == _CAUTION:
            self._caution_start = t
            self._caution_false_since = math.nan
        self._warn_since = math.nan
