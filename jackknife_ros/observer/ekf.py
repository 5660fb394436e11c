"""Hitch-angle observer: extended Kalman filter on the nonlinear 4-state model (spec ``models.md`` §3, §8).

One class, :class:`HitchObserver`, is what the live ROS node, bag replay and the studies call:
``step(frame: SensorFrame) -> ObserverOutput`` once per sensor sample (100 Hz nominal, ``dt`` from
the frame times). It never raises on bad input; everything it could not use is in the output's
``status`` flags and ``mode``.

Estimator (Dunn 2003 Ch. 6, with the changes listed in ``config/observer.yaml``)
------------------------------------------------------------------------------
* States ``x = [v, r, q, γ]`` (tractor lateral velocity, yaw rate, hitch rate, hitch angle).
* Prediction: fixed-step RK4 of :class:`~jackknife_ros.vehicle.observer_model.ObserverModel` (sub-stepped so
  that no step exceeds ``max_step``), covariance ``P ← Φ P Φᵀ + Q_c h`` with the second-order
  transition ``Φ = I + J h + (J h)²/2`` from the analytic Jacobian ``J`` at the predicted state.
* Inputs: road-wheel steer = hand-wheel angle / steering ratio; forward speed = the fastest tractor
  axle's mean wheel speed, rate-limited around the integrated longitudinal acceleration (so a locked
  or spinning axle does not drag it); per-axle longitudinal slip from the wheel speeds, corrected for
  the turn, select-low per axle (spec §2); the trailer axles' slips from the trailer wheel speeds when
  the trailer ABS publishes them, else free rolling (flagged).
* Tire loads: quasi-static pitch and roll transfer from the low-passed measured accelerations
  (:func:`jackknife_ros.vehicle.load_transfer.tire_loads`) instead of the source's hand-tuned scale factors.
  Friction scales the lateral curve as ``F(α, κ; μ) = (μ/μ_ref)·F(α·s, κ·s)``, ``s = (μ_ref/μ)^p``
  (``friction_slip_exponent`` p; 1 = Magic-Formula similarity for the slip angle α and the slip
  ratio κ of the eq. 5.89 derating, 0 = the source's eq. 5.90). A sliding wheel (|κ| beyond 0.5,
  fully from 0.8) carries the similarity method's sliding force instead, its friction force along
  the sliding velocity (:func:`jackknife_ros.vehicle.tire._lateral_lb`; on μ 0.3 about 1 % of the
  rolling cornering stiffness, where eq. 5.89 keeps 17.6 % on any road).
* Measurements: tractor yaw rate and lateral acceleration ``Ay = v̇ + u r``, processed one at a
  time (their cross-correlation in the source's R is 1 %, dropped), each gated on its normalised
  innovation squared (NIS) and applied with the Joseph form, evaluated as the rank-one product
  ``(I − k hᵀ) P (I − k hᵀ)ᵀ + k R kᵀ`` and symmetrised; P is checked positive definite (LDLᵀ) every
  step and repaired (flagged) if rounding ever breaks that.
* Below ``kinematic_speed_enter`` the dynamic model is not valid (its slip angles divide by ``u``):
  the hitch angle then follows the no-slip kinematic hitch model driven by the measured yaw rate, and
  the mode says ``kinematic``. Above ``kinematic_speed_exit`` the EKF resumes from that state.
* Divergence: non-finite state or covariance, a hitch-angle estimate beyond the physical limit
  (``max_hitch_angle``, 90°), a sustained high NIS (rejected measurements counted at the gate
  value, so sporadic outliers do not add up), or a run of consecutive steps each with a gated
  measurement re-initialise the filter with a diagnostic.
* Low observability: with every wheel locked (ABS off) the tires slide and keep a few per cent of
  their cornering stiffness, so γ barely affects yaw rate and ``Ay`` and the NIS cannot reveal a drift: left alone the
  estimate followed the model (with a wrong payload or μ, to 50-90° on runs that stayed within 8°)
  and the warning fired on it. While the low-passed slip of every axle is locked (``observability``
  in ``observer.yaml``, hysteresis) the hitch rate is damped to zero ("articulation held"), γ's
  variance grows, the output carries ``LOW_OBSERVABILITY`` and is marked invalid, so the warning
  freezes. The same hold (no extra variance) applies whenever σ_γ already exceeds half the box.
  Known limit: a jackknife that starts only after every axle has locked is not warned (in the
  detection study every jackknife alarm came before the lock, with the drive slip ≈ −0.1).

The kinematic mode is in :mod:`jackknife_ros.observer.regimes`, the warning's inputs and the output
in :mod:`jackknife_ros.observer.reporting`, the packed covariance's algebra in
:mod:`jackknife_ros.observer.covariance`.

The numeric hot path (model, Jacobian, covariance propagation, Joseph updates, wheel-speed
conditioning, the warning's forward prediction) is in :mod:`jackknife_ros.observer.kernels` as flat scalar
functions compiled with numba when available (``JACKKNIFE_NO_NUMBA=1`` runs the same functions
interpreted, with identical outputs; ``test_ekf_core.py``); one compiled call
(:func:`jackknife_ros.observer.step_kernel.ekf_step_monitored`) does a whole dynamic step: the
slip filters and the friction and mass estimates
(:func:`jackknife_ros.observer.road_estimates.road_step`, called alone in the kinematic mode), then
predict and update with their bookkeeping (NIS monitor, variance caps, divergence tests, the
low-observability hold) on state and constant vectors it updates in place; Python keeps the
strings, re-initialisation and the warning's state machine. ``test_ekf_model.py`` checks the kernels against
:class:`~jackknife_ros.vehicle.observer_model.ObserverModel` to rounding.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.brake_risk import BrakeRisk
from jackknife_ros.observer.conditioning import ConditionedInputs, InputConditioner
from jackknife_ros.observer.config import ObserverConfig
from jackknife_ros.observer.covariance import diagonal, repair, unpack
from jackknife_ros.observer.faults import AY, YAW, FaultRecord
from jackknife_ros.observer.model_kernel import TireCoefficientCache, _Kernel
from jackknife_ros.observer.output import AXLES_NAN, LOW_SPEED_REASON, ObserverOutput, ObserverStatus
from jackknife_ros.observer.regimes import ObserverRegimes
from jackknife_ros.observer.reporting import ObserverReporting
from jackknife_ros.observer.road_estimates import (
    N_ROAD_SETTINGS,
    N_ROAD_STATE,
    RS_BRAKING_DECEL,
    RS_DEMAND_THRESHOLD,
    RS_TAU,
    RS_TAU_TREND,
    RS_TREND,
    FrictionEstimator,
    MassEstimator,
    estimate_report,
    friction_in_use,
    road_step,
    road_views,
)
from jackknife_ros.observer.sensor_frame import ABS_FAILED, SensorFrame
from jackknife_ros.observer.step_kernel import (
    BEYOND_LIMIT,
    MON_GRACE_UNTIL,
    MON_LOW_OBS,
    MON_NIS_AVG,
    MON_NIS_HIGH_SINCE,
    MON_PREDICT_ONLY_SINCE,
    MON_REJECTIONS,
    N_STEP_STATE,
    NO_MEASUREMENTS,
    NOT_FINITE,
    SLIPS_UNKNOWN,
    STEADY,
    SUSTAINED_NIS,
    covariance_health,
    divergence,
    ekf_step_monitored,
    hold_articulation,
    monitor_limits,
    nis_monitor,
    step_settings,
)
from jackknife_ros.observer.warning import JackknifeWarning
from jackknife_ros.vehicle.params import VehicleParams

_isfinite = math.isfinite
_nan = math.nan
_inf = math.inf

STATE_NAMES = ('v', 'r', 'q', 'gamma')

_YAW_RATE_REJECTED = int(ObserverStatus.YAW_RATE_REJECTED)
_PREDICT_ONLY = int(ObserverStatus.PREDICT_ONLY)
_LOW_SPEED_KINEMATIC = int(ObserverStatus.LOW_SPEED_KINEMATIC)
_TIME_GAP = int(ObserverStatus.TIME_GAP)
_REINITIALISED = int(ObserverStatus.REINITIALISED)
_DIVERGENCE = int(ObserverStatus.DIVERGENCE)
_COVARIANCE_REPAIRED = int(ObserverStatus.COVARIANCE_REPAIRED)
_COVARIANCE_CAPPED = int(ObserverStatus.COVARIANCE_CAPPED)
_LATERAL_ACCEL_REJECTED = int(ObserverStatus.LATERAL_ACCEL_REJECTED)
_GATE_REJECTED = _YAW_RATE_REJECTED | _LATERAL_ACCEL_REJECTED
_ESTIMATE_UNSUPPORTED = int(ObserverStatus.ESTIMATE_UNSUPPORTED)
_SLIP_UNKNOWN = int(ObserverStatus.SLIP_UNKNOWN)

#: Why the model runs without the evidence it needs (:func:`~jackknife_ros.observer.step_kernel.hold_articulation`):
#: the articulation is then held and flagged like the low-observability regime, rather than
#: integrated on guesses.
_UNSUPPORTED = {SLIPS_UNKNOWN: 'tire slips unknown while braking (no usable tractor wheel speed)',
                NO_MEASUREMENTS: 'no usable yaw rate or lateral acceleration'}


class _MonitorSlot:
    """An observer attribute kept in its monitor vector (``HitchObserver._monitor``, layout
    ``step_kernel.MON_*``), where the compiled dynamic step reads and updates it in place; read
    back as ``kind``."""

    def __init__(self, index: int, kind: type = float) -> None:
        self.index = index
        self.kind = kind

    def __get__(self, obj: Any, owner: Any = None) -> Any:
        return self.kind(obj._monitor[self.index])

    def __set__(self, obj: Any, value: Any) -> None:
        obj._monitor[self.index] = value


class HitchObserver(ObserverRegimes, ObserverReporting):
    """Hitch-angle EKF plus jackknife warning for one vehicle.

    :param vehicle: the vehicle the observer assumes (it may differ from the real one).
    :param config: tuning; :func:`load_observer_config` reads ``config/observer.yaml``.
    """

    _nis_avg = _MonitorSlot(MON_NIS_AVG)
    _consecutive_rejections = _MonitorSlot(MON_REJECTIONS, int)
    _nis_high_since = _MonitorSlot(MON_NIS_HIGH_SINCE)
    _grace_until = _MonitorSlot(MON_GRACE_UNTIL)
    #: Every axle locked: the articulation is held (module docstring).
    low_observability = _MonitorSlot(MON_LOW_OBS, bool)
    _predict_only_since = _MonitorSlot(MON_PREDICT_ONLY_SINCE)

    def __init__(self, vehicle: VehicleParams, config: ObserverConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config or ObserverConfig()
        self.config.validate()
        c = self.config
        self.kernel = _Kernel(vehicle)
        self.tires = TireCoefficientCache(vehicle, c.load_refresh_accel_step, c.load_transfer,
                                          c.friction_slip_exponent)
        self.inputs = InputConditioner(vehicle, c)
        self.warning = JackknifeWarning(c.warning)
        self.brake_risk = BrakeRisk(c.brake_risk, vehicle)
        # The slip trend and both estimators keep their state and settings in the two road vectors
        # (one compiled road_step per step); the road state leads the step state, the monitors'
        # scalars (step_kernel.MON_*, read here through _MonitorSlot) follow it.
        self._step_state = np.zeros(N_STEP_STATE)
        self._road_state = self._step_state[:N_ROAD_STATE]
        self._monitor = self._step_state[N_ROAD_STATE:]
        self._road_settings = np.zeros(N_ROAD_SETTINGS)
        self._slip_trend, friction_state, mass_state, friction_settings, mass_settings = road_views(
            self._road_state, self._road_settings)
        self._road_settings[RS_TAU] = c.slip_prediction_time_constant
        self._road_settings[RS_TAU_TREND] = c.slip_trend_time_constant
        self._road_settings[RS_TREND] = 1.0 if c.slip_trend_horizon > 0.0 else 0.0
        self._road_settings[RS_BRAKING_DECEL] = c.braking_decel
        self._road_settings[RS_DEMAND_THRESHOLD] = c.brake_risk.demand_threshold
        self.friction_estimate = FrictionEstimator(c.estimates, c.friction, friction_state, friction_settings)
        self.mass_estimate = MassEstimator(c.estimates, c.brake_risk, vehicle, mass_state, mass_settings)
        self.friction = c.friction
        self._tractor_mass = self.mass_estimate.m_tractor
        p = vehicle
        self._bt = p.tractor_wheelbase
        self._e = p.tractor_wheelbase - p.c          # kingpin lead over the drive tandem centre
        self._ft = p.trailer_wheelbase
        self._v_lever = p.tractor_wheelbase - p.a    # CG ahead of the tandem centre
        self._qc = tuple(float(v) for v in c.process_noise_density)
        self._R_r = float(c.yaw_rate_std) ** 2
        self._R_ay = float(c.lateral_accel_std) ** 2
        self._R_q = float(c.wheel_hitch_rate_std) ** 2
        K = self.kernel
        self._consts = core.as_kernel_vector(core.pack_constants(K.geom, K.P, K.w, self._qc, c.max_step,
                                                                 self._R_r, self._R_ay, c.gate_nis, self._R_q))
        # One compiled call per step, unless a subclass brings its own model (the linear baseline)
        # or the source's pseudo-measurements are on (applied after the update, in Python).
        self._fused = (type(self)._predict is HitchObserver._predict
                       and type(self)._model_eval is HitchObserver._model_eval and not c.pseudo_measurements)
        self._p0 = tuple(s * s for s in c.initial_std)
        self._pmax = tuple(s * s for s in c.max_std)
        # The low-observability regime is a property of this tire model (derated locked tires); a
        # subclass with its own model (the linear baseline) keeps its plain behaviour.
        self._low_obs_capable = c.low_observability and type(self)._predict is HitchObserver._predict
        self._invalid_hitch_var = (0.5 * c.warning.hitch_angle_limit) ** 2
        wc = c.warning
        self._box = (wc.hitch_angle_limit, wc.hitch_rate_limit)
        self._low_speed_disarm = f'{LOW_SPEED_REASON} ({wc.arm_speed:g} m/s)'
        self._limits = monitor_limits(c, self._pmax, self._invalid_hitch_var, self._low_obs_capable)
        self._step_settings = step_settings(self._consts, self._limits, self._road_settings)
        self.reset()

    # ----------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: back to the state before the first frame."""
        self.inputs.reset()
        self.warning.reset()
        self.brake_risk.reset()
        self.friction_estimate.reset()
        self.mass_estimate.reset()
        self.friction = self.friction_estimate.mu
        # The estimators' σ and the mass as reported, kept up to date by every road step.
        self._estimates = estimate_report(self._road_state)
        self.x = tuple(self.config.initial_state)
        self.P = diagonal(self._p0)
        self.t = _nan
        self.mode = 'uninitialised'
        self.initialised = False
        self.kinematic = False
        self.reinit_count = 0
        self.last_reinit_reason = ''
        self._nis_avg = 0.0
        self._nis_high_since = _nan
        self._consecutive_rejections = 0
        self._grace_until = _nan
        self._kappa_f = (0.0,) * 5
        # The fast-filtered slips (0–4) and their rates (5–9, 1/s) of the warning's slip trend.
        self._slip_trend[:] = 0.0
        self.low_observability = False
        self._wheel_hitch_rate_from = _nan
        self._predict_only_since = _nan
        self._unsupported_reason_text = ''
        self._predictor_args: tuple = ()
        self._last_output: ObserverOutput | None = None

    def set_friction(self, mu: float) -> None:
        """Set the surface friction the model assumes (e.g. from a friction estimate). Ignores
        non-finite or non-positive values."""
        try:
            m = float(mu)
        except (TypeError, ValueError):
            return
        if _isfinite(m) and m > 0:
            self.friction = m
            # The estimate starts again from the friction given.
            self.friction_estimate.mu0 = m
            self.friction_estimate.reset()
            self._estimates = estimate_report(self._road_state)

    # ----------------------------------------------------------------------------------------------
    def step(self, frame: SensorFrame) -> ObserverOutput:
        """Process one frame; never raises (an unexpected internal error is reported, the filter
        re-initialised, and the output flagged ``INTERNAL_ERROR``)."""
        try:
            return self._step(frame)
        except Exception as exc:  # noqa: BLE001 - an on-vehicle component must keep running
            msg = f'internal error: {type(exc).__name__}: {exc}'
            try:
                t = float(getattr(frame, 't', _nan))
            except (TypeError, ValueError):
                t = _nan
            self._reinitialise(msg)
            out = self._make_output(t, ObserverStatus.INTERNAL_ERROR | ObserverStatus.REINITIALISED,
                                    _nan, 0, AXLES_NAN, _nan, _nan, 0.0, msg)
            return out

    def _step(self, frame: Any) -> ObserverOutput:
        c = self.config
        status = 0
        diag = ''
        try:
            t = float(getattr(frame, 't'))
        except (AttributeError, TypeError, ValueError):
            t = _nan
        if not _isfinite(t) or (_isfinite(self.t) and t <= self.t):
            return self._repeat_output(t, ObserverStatus.TIME_INVALID,
                                       'frame time not finite or not advancing: frame ignored')
        dt = t - self.t if _isfinite(self.t) else _nan
        if _isfinite(dt) and dt > c.max_gap:
            diag = f'time gap of {dt:.3f} s (> max_gap {c.max_gap:g} s): re-initialised'
            self._reinitialise(diag)
            status |= ObserverStatus.TIME_GAP | ObserverStatus.REINITIALISED
            dt = _nan
        x = self.x
        # The cross-checks lean on the estimate only where it is trustworthy (and, the conditioning
        # adds, inside the rig's normal envelope).
        trusted = self.initialised and not self.kinematic and not self.P[9] > self._invalid_hitch_var
        inp = self.inputs.process(frame, t, dt, x[0], x[1], x[2], x[3], trusted)
        status |= inp.status
        self.t = t
        u = inp.speed
        if not _isfinite(u):
            self.mode = 'uninitialised'
            return self._make_output(t, status | ObserverStatus.NOT_INITIALISED, _nan, 0, AXLES_NAN, u,
                                     inp.steer, 0.0, diag)
        if not self.initialised:
            self.initialised = True
            self._wheel_hitch_rate_from = t + c.wheel_hitch_rate_settle_time
            dt = _nan
            self.kinematic = u < c.kinematic_speed_exit
            self.x = tuple(c.initial_state)
            p0 = list(self._p0)
            if self.kinematic:
                # Powered up slowly: the articulation can be anything the yard left it at.
                p0[3] = c.kinematic_initial_hitch_angle_std ** 2
            self.P = diagonal(p0)
        if status & _TIME_GAP:
            # Restart from what this frame says (yaw rate, speed) rather than the stale state.
            self._reinitialise(diag, inp, count=False)

        # --- mode selection with hysteresis ------------------------------------------------------
        if self.kinematic and u > c.kinematic_speed_exit:
            self._leave_kinematic(inp)
        elif not self.kinematic and u < c.kinematic_speed_enter:
            self.kinematic = True

        # Low-passed slips for the warning's prediction (ABS cycles would otherwise dominate it), and
        # the faster-filtered slips and their rate for its slip trend; the friction and mass estimates
        # read the low-passed slips (road_step, in the dynamic step's compiled call when it has one).
        # Without a usable lateral accelerometer the loads follow u·r, which in a rig that slides
        # sideways (v̇ ≠ 0) overstates the friction in use: then no friction evidence at all.
        used = friction_in_use(inp.ax_filtered, inp.ay_filtered) if inp.lateral_accel == inp.lateral_accel else _nan
        if self.kinematic or not self._fused:
            self._kappa_f, self.friction, self._estimates = road_step(
                self._kappa_f, inp.kappa, dt, t, inp.ax_filtered, used, u, inp.tractor_abs, inp.trailer_abs,
                inp.brake_demand, inp.longitudinal_accel, self._road_state, self._road_settings)

        if self.kinematic:
            status |= _LOW_SPEED_KINEMATIC
            forces, hitch_accel = self._kinematic_step(inp, dt)
            self.mode = 'kinematic'
            nis, dof = _nan, 0
            self.low_observability = False
        else:
            nis, dof, forces, hitch_accel, st, why = self._ekf_step(inp, dt, used)
            status |= st
            if why:
                diag = f'divergence: {why}: re-initialised'
                status |= _REINITIALISED | _DIVERGENCE
        return self._make_output(t, status, nis, dof, forces, u, inp.steer, hitch_accel, diag, inp)

    # ----------------------------------------------------------------------------------------------
    def _predict(self, dt: float, delta: float, u: float, G: tuple):
        """Propagate ``(x, P)`` over ``dt`` (RK4 sub-steps, second-order transition for P).

        Returns ``(x, P, xd, J, F, dF)`` with ``xd`` = rows 0–2 of ``ẋ`` and ``J`` rows 0–2 of the
        Jacobian (flat, 12) at the predicted state, ``F`` the axle forces and ``dF`` their slopes
        ``∂F/∂α``. The linear-model baseline overrides this and :meth:`_model_eval`.
        """
        K = self.kernel
        return core.ekf_predict(self.x, self.P, dt, self.config.max_step, delta, u, G, K.geom, K.P, K.w,
                                self._qc)

    def _model_eval(self, x: tuple, delta: float, u: float, G: tuple):
        """``(xd, J, F, dF)`` of the model at ``x`` (see :meth:`_predict`)."""
        return self.kernel.f_jac(*x, delta, u, G)

    def _ekf_step(self, inp: ConditionedInputs, dt: float, friction_used: float):
        """The dynamic step after the input conditioning; ``friction_used`` is the road step's input
        (:func:`~jackknife_ros.observer.road_estimates.road_step`), which the fused path runs here
        and the others have run already."""
        c = self.config
        u = inp.speed
        delta = inp.steer
        status = 0
        use_r, use_ay = inp.new_yaw_rate, inp.new_lateral_accel
        z_q = inp.wheel_hitch_rate
        # Not straight after a (re-)initialisation: while P still holds its initial values a noisy
        # hitch rate gets a large gain and its first samples' error is integrated into γ.
        use_q = _isfinite(z_q) and self._R_q > 0.0 and inp.t >= self._wheel_hitch_rate_from
        G = None
        pd = False
        if self._fused:
            ax_f = inp.ax_filtered
            (x, P, pd, capped, code, hitch_accel, forces, nis, dof, used, bits, why, self._kappa_f, self.friction,
             self._estimates) = ekf_step_monitored(
                self.x, self.P, self.tires.base(ax_f, inp.ay_filtered), inp.kappa, self._kappa_f, dt, inp.t, ax_f,
                friction_used, inp.tractor_abs, inp.trailer_abs, inp.brake_demand, inp.longitudinal_accel,
                self._step_state, self._step_settings, delta, u, use_r, inp.yaw_rate, use_ay, inp.lateral_accel,
                use_q, z_q, (inp.status & _SLIP_UNKNOWN) != 0)
            held = pd and code == STEADY
        else:
            G = self.tires.coefficients(inp.ax_filtered, inp.ay_filtered, inp.kappa, self.friction)
            x0, P, xd, J, F, dF = self._predict(dt, delta, u, G)
            xd, J = tuple(xd), tuple(J)
            # Measurements: yaw rate, Ay = v̇ + u r (H from the Jacobian), hitch rate; each gated.
            x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q = core.ekf_update(
                x0, P, xd, J, u, use_r, inp.yaw_rate, self._R_r, use_ay, inp.lateral_accel, self._R_ay,
                c.gate_nis, use_q, z_q, self._R_q)
            nis, dof, used, bits, self._nis_avg, self._consecutive_rejections = nis_monitor(
                use_r, nis_r, ok_r, use_ay, nis_ay, ok_ay, dt, self._limits, self._nis_avg,
                self._consecutive_rejections)
            if c.pseudo_measurements and dof:
                # Source (Dunn 2003 §6): zero pseudo-measurements of q and γ with a large variance.
                for idx, std in ((2, c.pseudo_hitch_rate_std), (3, c.pseudo_hitch_angle_std)):
                    H = tuple(1.0 if i == idx else 0.0 for i in range(4))
                    x, P, _, _ = core.scalar_update(x, P, H, -x[idx], std * std, _inf)
            # Outputs at the posterior, first order about the prediction.
            hitch_accel, forces = core.posterior_outputs(x, x0, xd, J, tuple(F), tuple(dF), u, self.kernel.geom)
            if core.ldl_positive(P):
                pd = True
                P, capped, finite = covariance_health(x, P, self._limits)
                code, self._nis_high_since = divergence(x, finite, inp.t, self._nis_avg, self._nis_high_since,
                                                        self._consecutive_rejections, self._grace_until,
                                                        self._limits)
            held = False
        status |= bits
        if bits & _GATE_REJECTED:
            # A channel on probation after a fault is not re-admitted against the filter's gate.
            mon = self.inputs.monitor
            if bits & _YAW_RATE_REJECTED:
                mon.gate_rejected(YAW, inp.t)
            if bits & _LATERAL_ACCEL_REJECTED:
                mon.gate_rejected(AY, inp.t)
        if used == 0:
            status |= _PREDICT_ONLY
            self.mode = 'predict_only'
        else:
            self.mode = 'dynamic'

        # Covariance health: symmetric by construction; positive definite checked (LDLᵀ).
        if not pd:
            P = repair(P, self._p0)
            status |= _COVARIANCE_REPAIRED
            P, capped, finite = covariance_health(x, P, self._limits)
            code, self._nis_high_since = divergence(x, finite, inp.t, self._nis_avg, self._nis_high_since,
                                                    self._consecutive_rejections, self._grace_until, self._limits)
        if capped:
            status |= _COVARIANCE_CAPPED
        self.x = x
        self.P = P
        diverged = self._divergence_reason(code, inp.t) if code != STEADY else ''
        if diverged:
            self._reinitialise(diverged, inp)
            if G is None:
                G = self.tires.coefficients(inp.ax_filtered, inp.ay_filtered, inp.kappa, self.friction)
            xd, J, F, dF = self._model_eval(self.x, delta, u, G)
            forces, hitch_accel = tuple(F), xd[2]
        if not held:
            (self.x, self.P, hitch_accel, self.low_observability, self._predict_only_since, hold_bits,
             why) = hold_articulation(self.x, self.P, dt, hitch_accel, self._kappa_f, self.low_observability,
                                      used == 0, (inp.status & _SLIP_UNKNOWN) != 0, inp.t,
                                      self._predict_only_since, self._limits)
            status |= hold_bits
        if status & _ESTIMATE_UNSUPPORTED:
            self._unsupported_reason_text = _UNSUPPORTED[why]
        return nis, dof, forces, hitch_accel, status, diverged

    def _divergence_reason(self, code: int, t: float) -> str:
        """The words for a :func:`~jackknife_ros.observer.step_kernel.divergence` code at time ``t``."""
        if code == NOT_FINITE:
            return 'non-finite state or covariance'
        if code == BEYOND_LIMIT:
            return f'hitch angle estimate {math.degrees(self.x[3]):.0f}° beyond the physical limit'
        if code == SUSTAINED_NIS:
            return (f'sustained NIS: mean {self._nis_avg:.1f} per measurement for '
                    f'{t - self._nis_high_since:.2f} s')
        return f'{self._consecutive_rejections} consecutive steps with a measurement rejected by the gate'

    # ----------------------------------------------------------------------------------------------

    def _reinitialise(self, reason: str, inp: ConditionedInputs | None = None, count: bool = True) -> None:
        """Restart the filter from what the measurements say, with the initial covariance."""
        c = self.config
        r = inp.yaw_rate if inp is not None and _isfinite(inp.yaw_rate) else 0.0
        u = inp.speed if inp is not None and _isfinite(inp.speed) else _nan
        if _isfinite(u) and u > 0.1:
            # Steady no-slip articulation for this yaw rate and speed (small angles).
            g = max(-0.5, min(0.5, -(self._ft - self._e) * r / u))
        else:
            g = self.x[3] if _isfinite(self.x[3]) else 0.0
        self.x = (self._v_lever * r, r, 0.0, g)
        self.P = diagonal(self._p0)
        self._nis_avg = 0.0
        self._nis_high_since = _nan
        self._consecutive_rejections = 0
        self._grace_until = (inp.t + c.divergence_grace_time) if inp is not None else _nan
        self._wheel_hitch_rate_from = (inp.t + c.wheel_hitch_rate_settle_time) if inp is not None else _nan
        if count:
            self.reinit_count += 1
            self.last_reinit_reason = reason

    def sensor_faults(self) -> tuple[FaultRecord, ...]:
        """The input channels flagged faulty at the last step (SPN/FMI records)."""
        return self.inputs.monitor.faults()

    # ----------------------------------------------------------------------------------------------
    @property
    def covariance(self) -> np.ndarray:
        """Current 4×4 covariance of ``[v, r, q, γ]``."""
        return unpack(self.P)

    @property
    def state(self) -> np.ndarray:
        return np.array(self.x, dtype=float)


def warm_observer(vehicle: VehicleParams, config: ObserverConfig) -> None:
    """A throwaway :class:`HitchObserver` through 0.5 s of a steady left turn at 20 m/s, then one
    divergence prediction and one brake-risk prediction (full demand, both ABS failed) from its
    state, so that every compiled kernel of a step is loaded in this process: the predictions run
    only on a rig in trouble, and compiling there cost the first such moment 2.3 s."""
    obs = HitchObserver(vehicle, config)
    for k in range(50):
        t = 0.01 * k
        obs.step(SensorFrame(t=t, yaw_rate=0.1, lateral_accel=2.0, longitudinal_accel=-0.5, imu_stamp=t,
                             handwheel_angle=1.0, steering_stamp=t, wheel_speed=np.full(10, 20.0),
                             wheel_speed_stamp=t))
    if obs.kinematic:
        return
    if config.warning.prediction == 'model':
        obs._warning_predictor(config.warning.prediction_horizon)
    BrakeRisk(config.brake_risk, vehicle).update(
        obs.t, 0.9, ABS_FAILED, ABS_FAILED, obs.x, obs.tires, -0.5, 2.0, (0.0,) * 5, obs.friction, obs._consts,
        0.05, 20.0, obs._box, config.kinematic_speed_enter)
