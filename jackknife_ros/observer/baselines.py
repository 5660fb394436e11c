"""The two baselines the EKF is measured against (issue 5), on the same input conditioning, the same
robustness machinery and the same phase-plane warning, so that only the model differs.

:class:`KinematicHitchObserver`
    Integrates the hitch angle from the tractor yaw rate against the trailer yaw rate implied by the
    no-slip hitch kinematics: with the tandems lumped at their centres, the kingpin ``e`` ahead of
    the drive tandem and the trailer tandem ``f_t`` behind the kingpin,

        ψ̇_trailer = (−u sin γ + e r cos γ) / f_t,    γ̇ = ψ̇_trailer − r,

    driven by the measured yaw rate ``r`` and forward speed ``u`` at every speed (RK2, with a scalar
    variance propagated alongside). It has no tire model, so it cannot see the trailer or drive
    axles slide: its hitch angle is the one the rig would have if the tires held.

:class:`LinearHitchKF`
    A linear Kalman filter on the 5-axle linear model of spec §3
    (:func:`jackknife_ros.vehicle.linear_model.state_space` at the measured speed): linear cornering
    stiffnesses, no load transfer, slip derating or friction. The source's measurements (yaw rate,
    ``Ay = v̇ + u r``; not the EKF's hitch rate from wheel speeds), the same noise tuning, NIS gate,
    Joseph update and divergence monitor as the EKF; below the EKF's kinematic speed it falls back
    to the same kinematic model (the linear model divides by ``u`` too).

Both baselines warn with the ``trend`` time-to-limit (constant hitch acceleration extrapolation):
the kinematic model has no dynamics to predict with, and the linear model, being stable, would
never predict a box exit.
"""
from __future__ import annotations

import math
from dataclasses import replace

from jackknife_ros.observer import kernels
from jackknife_ros.observer.config import ObserverConfig, load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.output import ObserverOutput, ObserverStatus
from jackknife_ros.vehicle.linear_model import state_space
from jackknife_ros.vehicle.params import VehicleParams

__all__ = ['KinematicHitchObserver', 'LinearHitchKF']

_BIG_SPEED = 1.0e6   # m/s: a kinematic-mode threshold no vehicle reaches


def _baseline_config(config: ObserverConfig | None) -> ObserverConfig:
    """The trend prediction, and the source's measurement set: no hitch rate from wheel speeds."""
    cfg = config if config is not None else load_observer_config()
    return replace(cfg, warning=replace(cfg.warning, prediction='trend'), wheel_hitch_rate_std=0.0)


class KinematicHitchObserver(HitchObserver):
    """No-slip kinematic hitch observer (baseline 1). Same API and output as
    :class:`~jackknife_ros.observer.ekf.HitchObserver`; ``mode`` is ``'kinematic'``, and the lateral
    acceleration is not used. ``hitch_angle_std`` is the propagated variance of the kinematic
    integration (yaw-rate noise and the kinematic process noise of ``observer.yaml``)."""

    def __init__(self, vehicle: VehicleParams, config: ObserverConfig | None = None) -> None:
        cfg = _baseline_config(config)
        # Run the kinematic branch of the observer at every speed.
        cfg = replace(cfg, kinematic_speed_enter=_BIG_SPEED, kinematic_speed_exit=2 * _BIG_SPEED)
        super().__init__(vehicle, cfg)

    def _make_output(self, *args, **kwargs) -> ObserverOutput:   # type: ignore[override]
        out = super()._make_output(*args, **kwargs)
        # Kinematic is this estimator's only model, not a low-speed fallback: do not flag it as one.
        if out.status & ObserverStatus.LOW_SPEED_KINEMATIC:
            out = replace(out, status=int(out.status & ~ObserverStatus.LOW_SPEED_KINEMATIC))
            self._last_output = out
        return out


class LinearHitchKF(HitchObserver):
    """Kalman filter on the 5-axle linear model (baseline 2). Same API and output as
    :class:`~jackknife_ros.observer.ekf.HitchObserver`; ``tire_forces`` are the linear axle forces
    ``C_i α_i``. Its matrices are rebuilt when the speed has changed by more than
    ``speed_step`` (m/s) since they were last built."""

    def __init__(self, vehicle: VehicleParams, config: ObserverConfig | None = None,
                 speed_step: float = 0.05) -> None:
        super().__init__(vehicle, _baseline_config(config))
        self.speed_step = speed_step
        self._lin_u = math.nan
        self._A: tuple = ()
        self._B: tuple = ()
        self._C = tuple(float(c) for c in vehicle.cornering_stiffness)

    def _matrices(self, u: float) -> tuple[tuple, tuple]:
        if not abs(u - self._lin_u) <= self.speed_step:
            A, B = state_space(self.vehicle, u, axles=5)
            self._A = tuple(float(a) for a in A[:3].ravel())      # rows 0–2 (row 3 is γ̇ = q)
            self._B = tuple(float(b) for b in B[:3])
            self._lin_u = u
        return self._A, self._B

    def _rates(self, x: tuple, delta: float, A: tuple, B: tuple) -> tuple[float, float, float, float]:
        v, r, q, g = x
        return (A[0] * v + A[1] * r + A[2] * q + A[3] * g + B[0] * delta,
                A[4] * v + A[5] * r + A[6] * q + A[7] * g + B[1] * delta,
                A[8] * v + A[9] * r + A[10] * q + A[11] * g + B[2] * delta,
                q)

    def _model_eval(self, x: tuple, delta: float, u: float, G: tuple):
        A, B = self._matrices(u)
        xd = self._rates(x, delta, A, B)
        a, l2, l3, H4, H5, f1, f2 = self.kernel.geom
        v, r, q, g = x
        iu = 1.0 / u
        al = (delta - (v + a * r) * iu, (l2 * r - v) * iu, (l3 * r - v) * iu,
              g - (v - H4 * r - f1 * q) * iu, g - (v - H5 * r - f2 * q) * iu)
        F = [c * x_ for c, x_ in zip(self._C, al)]
        return list(xd[:3]), list(A), F, list(self._C)

    def _predict(self, dt: float, delta: float, u: float, G: tuple):
        A, B = self._matrices(u)
        x = self.x
        P = self.P
        if math.isfinite(dt) and dt > 0:
            n = max(1, math.ceil(dt / self.config.max_step - 1e-9))
            h = dt / n
            f = self._rates
            for _ in range(n):
                # RK4 of a linear system = its exact transition to 4th order in h.
                k1 = f(x, delta, A, B)
                k2 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1)), delta, A, B)
                k3 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2)), delta, A, B)
                k4 = f(tuple(xi + h * ki for xi, ki in zip(x, k3)), delta, A, B)
                x = tuple(xi + h / 6.0 * (a1 + 2.0 * (a2 + a3) + a4)
                          for xi, a1, a2, a3, a4 in zip(x, k1, k2, k3, k4))
                P = kernels.propagate(P, A, h, self._qc)
        xd, J, F, dF = self._model_eval(x, delta, u, G)
        return x, P, xd, J, F, dF
