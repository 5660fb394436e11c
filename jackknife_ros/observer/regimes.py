"""The observer's two operating regimes besides the dynamic EKF (mixed into
:class:`~jackknife_ros.observer.ekf.HitchObserver`; no ROS import).

* **Kinematic mode**, below ``kinematic_speed_enter``: the dynamic model's slip angles divide by
  the forward speed, so the hitch angle follows the no-slip kinematic hitch model driven by the
  measured yaw rate instead; above ``kinematic_speed_exit`` the EKF resumes from that state.
* **Low observability**, every measured axle locked: a locked tire's lateral force no longer
  follows its slip angle, γ hardly shows in the yaw rate and ``Ay``, and the estimate would drift
  on the model's hitch acceleration with nothing to tell. The hitch rate is damped to zero
  ("articulation held") and γ's variance grows.
"""
from __future__ import annotations

import math

from jackknife_ros.observer.conditioning import ConditionedInputs
from jackknife_ros.observer.output import AXLES_NAN

_sin = math.sin
_cos = math.cos
_exp = math.exp
_isfinite = math.isfinite


class ObserverRegimes:
    """Kinematic mode and the low-observability hold of :class:`~jackknife_ros.observer.ekf.HitchObserver`
    (which owns the state ``x``, the packed covariance ``P`` and the settings these methods read)."""

    def _low_observability_regime(self) -> bool:
        """True while every axle's low-passed slip magnitude is at least ``lock_slip_enter`` (until one
        falls below ``lock_slip_exit``): all wheels locked, the rig sliding or ploughing.

        Why: a locked tire's lateral force is derated to a small fraction and no longer follows the
        slip angle the way the model's does, so γ hardly affects the measured yaw rate and ``Ay``;
        the estimate then follows the model's (wrong) hitch acceleration and drifts while the NIS
        stays small (no innovation tells). An axle whose slip is unknown (trailer without wheel
        speeds: assumed free rolling, 0) never counts as locked, so the regime needs measured
        evidence on every axle. No plant truth: only the conditioned wheel-speed slips.
        """
        c = self.config
        k = self._kappa_f
        m = min(abs(k[0]), abs(k[1]), abs(k[2]), abs(k[3]), abs(k[4]))
        if self.low_observability:
            self.low_observability = m >= c.lock_slip_exit
        else:
            self.low_observability = m >= c.lock_slip_enter
        return self.low_observability

    def _damp_hitch_rate(self, dt: float, hitch_accel: float, grow: bool) -> float:
        """In the low-observability regime: decay the hitch-rate estimate toward zero with
        ``low_observability_hitch_rate_time_constant`` (a dead-reckoned "articulation held" model
        instead of the unobservable dynamic one), so that γ cannot run away on the model's hitch
        acceleration; its variance grows with ``low_observability_hitch_angle_noise_density``
        (rad²/s), which is honest about what is not known. Returns the hitch acceleration of the damped model (rad/s²)."""
        if not (_isfinite(dt) and dt > 0):
            return hitch_accel
        v, r, q, g = self.x
        s = _exp(-dt / self.config.low_observability_hitch_rate_time_constant)
        self.x = (v, r, q * s, g)
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self.P
        # γ's variance grows as a random walk: after a few seconds σ_γ exceeds half the box and the
        # estimate stays flagged invalid after the regime ends until measurements have pulled it in.
        if grow:
            p33 = min(p33 + self.config.low_observability_hitch_angle_noise_density * dt, self._pmax[3])
        self.P = (p00, p01, p02 * s, p03, p11, p12 * s, p13, p22 * s * s, p23 * s, p33)
        return -q * (1.0 - s) / dt

    def _kinematic_rates(self, g: float, r: float, u: float) -> tuple[float, float, float]:
        """Hitch rate of the no-slip rig and its partial derivatives by γ and r."""
        e, ft = self._e, self._ft
        cg, sg = _cos(g), _sin(g)
        q = (-u * sg + e * r * cg) / ft - r
        return q, (-u * cg - e * r * sg) / ft, e * cg / ft - 1.0

    def _kinematic_step(self, inp: ConditionedInputs, dt: float):
        c = self.config
        u = inp.speed
        r = inp.yaw_rate
        r_var = c.yaw_rate_std ** 2
        if not _isfinite(r):
            # No gyro: the no-slip tractor turns at u·tan(δ)/wheelbase.
            r = u * math.tan(inp.steer) / self._bt
            r_var = (0.1 * r) ** 2 + r_var
        if u < c.standstill_speed:
            r = 0.0   # a rolling-without-slip rig cannot yaw without moving
        g = self.x[3]
        pgg = self.P[9]
        if _isfinite(dt) and dt > 0:
            q1, a1, b1 = self._kinematic_rates(g, r, u)
            # RK2 (midpoint) is plenty for this slow, stable scalar equation.
            gm = g + 0.5 * dt * q1
            qm, am, bm = self._kinematic_rates(gm, r, u)
            g = g + dt * qm
            phi = _exp(am * dt)
            pgg = phi * phi * pgg + (c.kinematic_hitch_noise_density + bm * bm * r_var * dt) * dt
        g = max(-math.pi, min(math.pi, g))
        q, dq_dg, dq_dr = self._kinematic_rates(g, r, u)
        pgg = min(pgg, self._pmax[3])
        v = self._v_lever * r
        self.x = (v, r, q, g)
        pqq = dq_dg * dq_dg * pgg + dq_dr * dq_dr * r_var
        self.P = (self._v_lever ** 2 * r_var, 0.0, 0.0, 0.0, r_var, 0.0, 0.0, pqq + 1e-12,
                  dq_dg * pgg, pgg)
        # ∂q/∂γ·q: the hitch acceleration of the kinematic model with r and u held.
        return AXLES_NAN, dq_dg * q

    def _leave_kinematic(self, inp: ConditionedInputs) -> None:
        v, r, q, g = self.x
        p0 = self._p0
        self.x = (v, r if _isfinite(r) else 0.0, q, g)
        self.P = (p0[0], 0.0, 0.0, 0.0, p0[1], 0.0, 0.0, p0[2], 0.0, self.P[9])
        self.kinematic = False
