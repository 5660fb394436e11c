"""The observer's two operating regimes besides the dynamic EKF (mixed into
:class:`~jackknife_ros.observer.ekf.HitchObserver`; no ROS import).

* **Kinematic mode**, below ``kinematic_speed_enter``: the dynamic model's slip angles divide by
  the forward speed, so the hitch angle follows the no-slip kinematic hitch model driven by the
  measured yaw rate instead; above ``kinematic_speed_exit`` the EKF resumes from that state.
* **Low observability**, every measured axle locked: a locked tire's lateral force no longer
  follows its slip angle, γ hardly shows in the yaw rate and ``Ay``, and the estimate would drift
  on the model's hitch acceleration with nothing to tell. The hitch rate is damped to zero
  ("articulation held") and γ's variance grows. This hold runs compiled within the EKF step
  (:func:`~jackknife_ros.observer.step_kernel.hold_articulation`).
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
    """Kinematic mode of :class:`~jackknife_ros.observer.ekf.HitchObserver` (which owns the state ``x``,
    the packed covariance ``P`` and the settings these methods read)."""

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
