"""One driver period of the in-process simulator's world, compiled: driver, road, records, sensors.

:meth:`ScenarioRun.begin_period <sim_nodes.simulation.ScenarioRun.begin_period>` runs, between the
brake trigger and the end checks, the driver (:class:`~sim_nodes.world.driver.Driver`: lane
projection, preview, hand-wheel lag and limits, treadle, speed hold), the friction look-up under
each hub, the trailer's lane projection, the kinematic hitch reference, the records of the
period and the sensor models (:class:`~sim_nodes.world.sensors.SensorSuite`, noise drawn from the
very same numpy ``Generator``). :func:`period_world` does all of it in one compiled call; the
plain-Python objects stay the reference (``ScenarioRun(..., reference=True)``) that the fast path
is pinned to (``test/test_simulation_fast_path.py``): the same operations in the same order, so the
same numbers to the last bit. Python's ``min``/``max`` of two floats keep the first argument unless
the other is strictly smaller/larger; :func:`~sim_nodes.brakes.abs_kernel.py_min`/``py_max`` do too.

:class:`PeriodState` holds what the compiled period owns (driver, lane hint, hitch reference) and
writes it back to the Python objects whenever Python code takes over (:meth:`PeriodState.store`).
A run takes the compiled period only where it reproduces the Python objects exactly
(:meth:`PeriodState.supports`: no sensor latency, a known steering profile); a period whose plant
state is not finite is left to the Python objects, which answer such input as they always did.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from jackknife_ros.common.jit import njit
from sim_nodes.brakes.abs_kernel import py_max, py_min
from sim_nodes.plant.dynamics import A_AX1, A_AY1, IGAM, IOMEGA, IPSI, IQ, IR, IU, IV, IX, IY, N_HUBS
from sim_nodes.plant.truck import HUB_SIDE
from sim_nodes.world.driver import predicted_rear_point
from sim_nodes.world.road import friction_at, project_on_polyline

if TYPE_CHECKING:
    from sim_nodes.simulation import ScenarioRun

#: The 100 Hz series a run records (rows of ``ScenarioRun.rec``), and the (n, 10) hub series.
SERIES = ('X', 'Y', 'yaw', 'hitch_angle', 'hitch_rate', 'speed', 'lateral_velocity', 'yaw_rate',
          'lateral_accel', 'longitudinal_accel', 'trailer_lateral_accel', 'handwheel', 'steer', 'treadle',
          'lane_offset', 'trailer_lane_offset', 'path_s', 'heading_error', 'kingpin_load',
          'kinematic_hitch_angle')
HUB_SERIES = ('chamber_pressure', 'brake_torque', 'omega', 'slip', 'slip_angle', 'mu', 'tire_load',
              'tire_fx', 'tire_fy')
(R_X, R_Y, R_YAW, R_HITCH, R_HITCH_RATE, R_SPEED, R_V, R_YAW_RATE, R_AY, R_AX, R_TRAILER_AY, R_HANDWHEEL,
 R_STEER, R_TREADLE, R_LANE_OFFSET, R_TRAILER_OFFSET, R_PATH_S, R_HEADING_ERROR, R_KINGPIN,
 R_KINEMATIC) = range(len(SERIES))
H_OMEGA, H_SLIP, H_SLIP_ANGLE, H_MU, H_LOAD, H_FX, H_FY = range(2, len(HUB_SERIES))

# Driver parameters (dp): DriverConfig in SI, the rig, the speed mode and the steering profile.
(D_PREVIEW, D_MIN_PREVIEW, D_LAG, D_GAIN, D_RATE, D_LIMIT, D_RATIO, D_KP, D_KI, D_MAX_DRIVE, D_LAT_MARGIN,
 D_CURV_MARGIN, D_REAR, D_TARGET, D_FIRST_STEER, D_HOLD, D_PROFILE, D_AMPLITUDE, D_START, D_FREQUENCY,
 D_RAMP_RATE) = range(21)
PROFILE_KINDS = {None: 0, 'step': 1, 'ramp': 2, 'sine': 3}
# Driver state (ds): hand wheel, lagged intention, speed integral, lane offset, lane position,
# first steering time (NaN: none yet).
S_HANDWHEEL, S_INTENT, S_SPEED_INT, S_LANE_OFFSET, S_PATH_S, S_FIRST_STEER = range(6)
# Rig (rig): CG to steer axle, kingpin lead, trailer wheelbase, rolling radius, tractor wheelbase.
G_A, G_H, G_FT, G_RADIUS, G_WHEELBASE = range(5)
# Kinematic hitch reference (lh): kingpin lead over the rear axle, trailer wheelbase, rear axle
# behind the CG, step, then its state: lane position (NaN: not started), hitch angle.
L_E, L_FT, L_REAR, L_STEP, L_S, L_GAMMA = range(6)
# Friction field (fr): start, grid, left and right means.
F_START, F_GRID, F_MEAN_LEFT, F_MEAN_RIGHT = range(4)
# A sensor channel's parameters (rows of sp): noise, low-pass factor, gain, bias, quantum, dropout.
C_NOISE, C_A, C_GAIN, C_BIAS, C_QUANTUM, C_DROPOUT = range(6)
CH_YAW, CH_AY, CH_AX, CH_HANDWHEEL, CH_WHEELS = range(5)


@njit
def _bisect_left(a: np.ndarray, x: float) -> int:
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit
def lane_point(ps: np.ndarray, px: np.ndarray, py: np.ndarray, ph: np.ndarray, pk: np.ndarray,
               length: float, s: float) -> tuple[float, float, float, float]:
    """:meth:`LanePath.point <sim_nodes.world.road.LanePath.point>` compiled: (x, y, heading,
    curvature) at arc length ``s`` (m, clamped to the path)."""
    s = py_min(py_max(s, 0.0), length)
    i = min(_bisect_left(ps, s) - 1, ps.shape[0] - 2)
    i = max(i, 0)
    w = (s - ps[i]) / (ps[i + 1] - ps[i])
    return (px[i] + w * (px[i + 1] - px[i]), py[i] + w * (py[i + 1] - py[i]),
            ph[i] + w * (ph[i + 1] - ph[i]), pk[i])


@njit
def interp(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """``np.interp`` of one value (numpy's arithmetic: the grid value at a grid point, otherwise
    ``slope·(x − xp[j]) + fp[j]``, retried from the right end of the interval on a NaN)."""
    n = xp.shape[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    j = _bisect_left(xp, x)
    if j < n and xp[j] == x:
        return fp[j]
    j -= 1
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if out != out:
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if out != out and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@njit
def _steer_profile(dp: np.ndarray, t: float) -> float:
    tau = t - dp[D_START]
    if tau <= 0:
        return 0.0
    kind, amplitude = dp[D_PROFILE], dp[D_AMPLITUDE]
    if kind == 1.0:
        return amplitude
    if kind == 2.0:
        return math.copysign(py_min(abs(amplitude), dp[D_RAMP_RATE] * tau), amplitude)
    amp = amplitude if dp[D_RAMP_RATE] <= 0 else py_min(amplitude, dp[D_RAMP_RATE] * tau)
    return amp * math.sin(2 * math.pi * dp[D_FREQUENCY] * tau)


#: The driver's preview geometry, compiled from its one (plain-Python) definition.
_predicted_rear_point = njit(predicted_rear_point)


@njit
def _treadle(tp: np.ndarray, t: float) -> float:
    """TreadleProfile: ``tp`` = (profile present, pressure Pa, ramp s, applied at, released at;
    NaN: not yet)."""
    applied = tp[3]
    if tp[0] == 0.0 or applied != applied or t < applied:
        return 0.0
    if tp[4] == tp[4] and t >= tp[4] - 1e-9:
        return 0.0
    if tp[2] <= 0:
        return tp[1]
    return tp[1] * py_min(1.0, (t - applied) / tp[2])


@njit
def _driver(dp: np.ndarray, ds: np.ndarray, tp: np.ndarray, spc_speed: np.ndarray, spc_gain: np.ndarray,
            ps: np.ndarray, px: np.ndarray, py: np.ndarray, ph: np.ndarray, pk: np.ndarray, length: float,
            hint: np.ndarray, t: float, dt: float, X: float, Y: float, psi: float, u: float, v: float,
            r: float) -> tuple[float, float, float]:
    """Driver.update: (road-wheel steer rad, drive torque per drive hub N·m, treadle Pa)."""
    s, e, hint[0] = project_on_polyline(ps, px, py, hint[0], X, Y)
    ds[S_PATH_S], ds[S_LANE_OFFSET] = s, e
    if dp[D_PROFILE] != 0.0:
        target_hw = dp[D_RATIO] * _steer_profile(dp, t)
    else:
        rear = dp[D_REAR]
        uu = py_max(u, 0.5)
        kv = r / uu
        look = py_max(dp[D_MIN_PREVIEW], uu * dp[D_PREVIEW])
        fx, fy, fh = _predicted_rear_point(X, Y, psi, v, r, uu, rear, kv, look)
        s_rear = s - rear
        qx, qy, _, _ = lane_point(ps, px, py, ph, pk, length, s_rear + look)
        gap = -(qx - fx) * math.sin(fh) + (qy - fy) * math.cos(fh)
        curvature = kv + dp[D_GAIN] * 2.0 * gap / (look * look)
        lane_k = lane_point(ps, px, py, ph, pk, length, s + 0.5 * look)[3]
        margin = py_max(dp[D_LAT_MARGIN] / (uu * uu), dp[D_CURV_MARGIN] * abs(lane_k))
        gain = interp(u, spc_speed, spc_gain)
        feedforward = gain * lane_k
        delta = gain * curvature
        delta = py_min(py_max(delta, feedforward - gain * margin), feedforward + gain * margin)
        target_hw = dp[D_RATIO] * math.atan(delta)
    ds[S_INTENT] += (target_hw - ds[S_INTENT]) * py_min(1.0, dt / dp[D_LAG])
    rate = dp[D_RATE] * dt
    step = py_min(py_max(ds[S_INTENT] - ds[S_HANDWHEEL], -rate), rate)
    lim = dp[D_LIMIT]
    ds[S_HANDWHEEL] = py_min(py_max(ds[S_HANDWHEEL] + step, -lim), lim)
    if ds[S_FIRST_STEER] != ds[S_FIRST_STEER] and abs(ds[S_HANDWHEEL]) > dp[D_FIRST_STEER]:
        ds[S_FIRST_STEER] = t
    treadle = _treadle(tp, t)
    drive = 0.0
    braking = tp[0] != 0.0 and tp[3] == tp[3]
    if dp[D_HOLD] != 0.0 and not braking:
        err = dp[D_TARGET] - u
        ds[S_SPEED_INT] = py_min(py_max(ds[S_SPEED_INT] + err * dt, -5.0), 5.0)
        drive = py_min(py_max(dp[D_KP] * err + dp[D_KI] * ds[S_SPEED_INT], 0.0), dp[D_MAX_DRIVE])
    return ds[S_HANDWHEEL] / dp[D_RATIO], drive, treadle


@njit
def _lane_hitch(lh: np.ndarray, ps: np.ndarray, px: np.ndarray, py: np.ndarray, ph: np.ndarray,
                pk: np.ndarray, length: float, s_cg: float, curvature: float, use_curvature: bool) -> float:
    """LaneHitchReference.advance."""
    if lh[L_S] != lh[L_S]:
        lh[L_S] = s_cg
        return lh[L_GAMMA]
    while lh[L_S] < s_cg - 1e-9:
        h = py_min(lh[L_STEP], s_cg - lh[L_S])
        k = curvature if use_curvature else lane_point(ps, px, py, ph, pk, length,
                                                       lh[L_S] + 0.5 * h - lh[L_REAR])[3]
        g = lh[L_GAMMA]
        lh[L_GAMMA] = g + h * ((lh[L_E] * k * math.cos(g) - math.sin(g)) / lh[L_FT] - k)
        lh[L_S] += h
    return lh[L_GAMMA]


@njit
def _quantise(value: float, quantum: float) -> float:
    steps = value / quantum
    return (np.rint(steps) if math.isfinite(steps) else steps) * quantum


@njit
def draw_block(rng, kinds: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` with draws of ``rng`` in the repeating order ``kinds`` (0: a standard normal,
    1: a uniform on [0, 1)): what the sensor channels draw, period after period."""
    m = kinds.shape[0]
    for i in range(out.shape[0]):
        out[i] = rng.standard_normal() if kinds[i % m] == 0 else rng.random()


@njit
def _draw(draws: np.ndarray, at: np.ndarray) -> float:
    value = draws[at[0]]
    at[0] += 1
    return value


@njit
def _sample_scalar(sp: np.ndarray, c: int, state: np.ndarray, draws: np.ndarray, at: np.ndarray,
                   truth: float) -> float:
    """_Channel.sample_scalar of a channel without latency, its random numbers from ``draws``."""
    if sp[c, C_NOISE] > 0:
        w = _draw(draws, at) * sp[c, C_GAIN]
        st = sp[c, C_A] * state[0] + (1 - sp[c, C_A]) * w
        state[0] = st
        value = truth + sp[c, C_BIAS] + st
    else:
        value = truth + sp[c, C_BIAS]
    if sp[c, C_QUANTUM] > 0:
        value = _quantise(value, sp[c, C_QUANTUM])
    if sp[c, C_DROPOUT] > 0 and _draw(draws, at) < sp[c, C_DROPOUT]:
        value = math.nan
    return value


@njit
def _sample_wheels(sp: np.ndarray, state: np.ndarray, draws: np.ndarray, at: np.ndarray, truth: np.ndarray,
                   mask: np.ndarray, out: np.ndarray) -> None:
    """_Channel.sample of the ten wheel speeds without latency, times the sensor mask."""
    c = CH_WHEELS
    n = truth.shape[0]
    if sp[c, C_NOISE] > 0:
        for i in range(n):
            out[i] = _draw(draws, at) * sp[c, C_GAIN]
        for i in range(n):
            state[i] = sp[c, C_A] * state[i] + (1 - sp[c, C_A]) * out[i]
            out[i] = truth[i] + sp[c, C_BIAS] + state[i]
    else:
        for i in range(n):
            out[i] = truth[i] + sp[c, C_BIAS]
    if sp[c, C_QUANTUM] > 0:
        for i in range(n):
            out[i] = np.rint(out[i] / sp[c, C_QUANTUM]) * sp[c, C_QUANTUM]
    if sp[c, C_DROPOUT] > 0:
        for i in range(n):
            if _draw(draws, at) < sp[c, C_DROPOUT]:
                out[i] = math.nan
    for i in range(n):
        out[i] = out[i] * mask[i]


@njit
def period_world(k: int, t: float, travelled: float, last_steer: float, kingpin_load: float, dt: float,
                 dp: np.ndarray, ds: np.ndarray, tp: np.ndarray, spc_speed: np.ndarray, spc_gain: np.ndarray,
                 ps: np.ndarray, px: np.ndarray, py: np.ndarray, ph: np.ndarray, pk: np.ndarray, length: float,
                 hint: np.ndarray, rig: np.ndarray, lh: np.ndarray, closed_loop: bool, y: np.ndarray,
                 aux: np.ndarray, load: np.ndarray, mu: np.ndarray, hub_back: np.ndarray, hub_side: np.ndarray,
                 fr: np.ndarray, var_left: np.ndarray, var_right: np.ndarray, rec: np.ndarray, hub: np.ndarray,
                 drive: np.ndarray, draws: np.ndarray, at: np.ndarray, sp: np.ndarray, yaw_state: np.ndarray,
                 ay_state: np.ndarray, ax_state: np.ndarray, hw_state: np.ndarray, wheel_state: np.ndarray,
                 mask: np.ndarray, lost_hub: np.ndarray, lost_from: np.ndarray, wheel_out: np.ndarray
                 ) -> tuple[bool, float, float, float, float, bool, float, float, float, float]:
    """Period ``k`` (time ``t``, length ``dt``, s) of ScenarioRun.begin_period after the brake
    trigger: driver, friction under the hubs, records, kinematic hitch reference, sensors (their
    random numbers taken from ``draws`` at ``at``, in the order :func:`draw_block` drew them).

    Returns (done, steer rad, treadle Pa, heading error rad, lane curvature 1/m under the CG,
    a wheel lifted, yaw rate, lateral and longitudinal acceleration, hand-wheel angle as sensed);
    the sensed wheel speeds go to ``wheel_out``. ``done`` False: the plant state is not finite and
    nothing has been changed (the Python objects take that period).
    """
    for i in range(y.shape[0]):
        if not math.isfinite(y[i]):
            return False, 0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0, 0.0, 0.0
    X, Y, yaw, gamma, u, r = y[IX], y[IY], y[IPSI], y[IGAM], y[IU], y[IR]
    steer, drive_per_hub, treadle_pa = _driver(dp, ds, tp, spc_speed, spc_gain, ps, px, py, ph, pk, length, hint,
                                               t, dt, X, Y, yaw, u, y[IV], r)
    drive[2:6] = drive_per_hub
    path_s = ds[S_PATH_S]
    s_axle = path_s + rig[G_A]
    s_hubs = s_axle - hub_back
    friction_at(s_hubs, hub_side, fr[F_START], fr[F_GRID], var_left, var_right, fr[F_MEAN_LEFT],
                fr[F_MEAN_RIGHT], mu)
    kx = X - rig[G_H] * math.cos(yaw)
    ky = Y - rig[G_H] * math.sin(yaw)
    _, e_tr, hint[0] = project_on_polyline(ps, px, py, hint[0], kx - rig[G_FT] * math.cos(yaw + gamma),
                                           ky - rig[G_FT] * math.sin(yaw + gamma))
    _, _, lane_heading, lane_k = lane_point(ps, px, py, ph, pk, length, path_s)
    a = yaw - lane_heading
    heading_error = math.atan2(math.sin(a), math.cos(a))
    rec[R_X, k], rec[R_Y, k], rec[R_YAW, k] = X, Y, yaw
    rec[R_HITCH, k], rec[R_HITCH_RATE, k] = gamma, y[IQ]
    rec[R_SPEED, k], rec[R_V, k], rec[R_YAW_RATE, k] = u, y[IV], r
    rec[R_AY, k], rec[R_AX, k], rec[R_TRAILER_AY, k] = aux[A_AY1], aux[A_AX1], aux[3]
    rec[R_HANDWHEEL, k], rec[R_STEER, k], rec[R_TREADLE, k] = ds[S_HANDWHEEL], steer, treadle_pa
    rec[R_LANE_OFFSET, k], rec[R_TRAILER_OFFSET, k] = ds[S_LANE_OFFSET], e_tr
    rec[R_PATH_S, k], rec[R_HEADING_ERROR, k] = path_s, heading_error
    rec[R_KINGPIN, k] = kingpin_load
    if closed_loop:
        rec[R_KINEMATIC, k] = _lane_hitch(lh, ps, px, py, ph, pk, length, path_s, 0.0, False)
    else:
        rec[R_KINEMATIC, k] = _lane_hitch(lh, ps, px, py, ph, pk, length, travelled,
                                          math.tan(last_steer) / rig[G_WHEELBASE], True)
    omega = y[IOMEGA:IOMEGA + N_HUBS]
    hub[H_OMEGA, k] = omega
    hub[H_SLIP, k] = aux[26:36]
    hub[H_SLIP_ANGLE, k] = aux[36:46]
    hub[H_MU, k] = mu
    hub[H_LOAD, k] = load
    hub[H_FX, k] = aux[6:16]
    hub[H_FY, k] = aux[16:26]
    _sample_wheels(sp, wheel_state, draws, at, omega * rig[G_RADIUS], mask, wheel_out)
    for h in range(lost_hub.shape[0]):
        if t >= lost_from[h]:
            wheel_out[lost_hub[h]] = math.nan
    yaw_s = _sample_scalar(sp, CH_YAW, yaw_state, draws, at, r)
    ay_s = _sample_scalar(sp, CH_AY, ay_state, draws, at, aux[A_AY1])
    ax_s = _sample_scalar(sp, CH_AX, ax_state, draws, at, aux[A_AX1])
    hw_s = _sample_scalar(sp, CH_HANDWHEEL, hw_state, draws, at, ds[S_HANDWHEEL])
    lifted = False
    for i in range(load.shape[0]):
        if load[i] <= 0.0:
            lifted = True
    return True, steer, treadle_pa, heading_error, lane_k, lifted, yaw_s, ay_s, ax_s, hw_s


def _none_nan(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _nan_none(x: float) -> float | None:
    return None if x != x else float(x)


class PeriodState:
    """What :func:`period_world` owns of a :class:`~sim_nodes.simulation.ScenarioRun`: the driver's
    parameters and state, the lane search hint, the kinematic hitch reference, the sensor
    channels' parameters and a block of their random numbers drawn ahead. While a run takes the
    compiled period these are the state, written to the Python driver, lane and hitch reference
    after every compiled call (:meth:`sync`); :meth:`store` also rewinds the sensors' generator to
    the numbers used (the Python sensors take over), :meth:`load` reads the objects back."""

    #: Driver periods of random numbers drawn at a time.
    BLOCK_PERIODS = 1024

    def __init__(self, run: 'ScenarioRun') -> None:
        drv, c, p = run.driver, run.driver.cfg, run.vehicle
        prof = drv.steer_profile
        self.dp = np.array([
            c.preview_time, c.min_preview, c.lag, c.steer_gain, math.radians(c.handwheel_rate_limit_deg_s),
            math.radians(c.handwheel_limit_deg), c.steering_ratio, c.speed_kp, c.speed_ki, c.max_drive_torque,
            c.lateral_accel_margin, c.curvature_margin_rel, drv.rear_offset, drv.target_speed, math.radians(5.0),
            float(drv.speed_mode == 'hold'), PROFILE_KINDS[prof.kind if prof else None],
            prof.amplitude if prof else 0.0, prof.start if prof else 0.0, prof.frequency if prof else 0.0,
            prof.ramp_rate if prof else 0.0])
        self.spc_speed, self.spc_gain = (np.array(a, dtype=np.float64) for a in drv._spc)
        self.ds = np.zeros(6)
        self.hint = np.zeros(1, dtype=np.int64)
        lhr = run.lane_hitch
        self.lh = np.array([lhr.e, lhr.ft, lhr.rear_offset, lhr.step, 0.0, 0.0])
        self.rig = np.array([p.a, p.h, p.trailer_wheelbase, p.tires.rolling_radius, p.tractor_wheelbase])
        fric = run.plant.friction
        self.fr = np.array([fric.start, fric.grid, fric.mean_left, fric.mean_right])
        channels = run.sensors._ws, run.sensors._yaw, run.sensors._ay, run.sensors._ax, run.sensors._hw
        self.sp = np.array([[ch.spec.noise_std, ch.a, ch.gain, ch.spec.bias, ch.spec.quantum, ch.spec.dropout_prob]
                            for ch in channels[1:] + channels[:1]])
        # The draws of one period in the order the Python channels make them: the wheel speeds'
        # noise, then their dropouts, then noise and dropout of each scalar channel.
        ws = channels[0].spec
        kinds = [0] * (10 if ws.noise_std > 0 else 0) + [1] * (10 if ws.dropout_prob > 0 else 0)
        for ch in channels[1:]:
            kinds += [0] * (ch.spec.noise_std > 0) + [1] * (ch.spec.dropout_prob > 0)
        self.kinds = np.array(kinds or [0], dtype=np.int64)
        self.per_period = len(kinds)
        self.draws = np.empty(0)
        self.at = np.zeros(1, dtype=np.int64)
        self._block_state: dict | None = None      # the generator's state before the block
        self.tp = np.zeros(5)
        self.wheel_out = np.empty(N_HUBS)
        self.load(run)

    @staticmethod
    def supports(run: 'ScenarioRun') -> bool:
        """Whether :func:`period_world` reproduces this run's Python objects: sensors without
        latency sharing one generator, a steering profile of a known kind, the sensor faults on
        the ABS signals' hubs."""
        s = run.sensors
        channels = (s._yaw, s._ay, s._ax, s._hw, s._ws)
        prof = run.driver.steer_profile
        return (all(ch.delay == 0 and ch.rng is s._yaw.rng for ch in channels)
                and (prof is None or prof.kind in PROFILE_KINDS)
                and dict(s.faults.wheel_lost_from) == dict(run.scenario.wheel_lost_from))

    def load(self, run: 'ScenarioRun') -> None:
        """Take the state of the run's Python objects (and the arrays they now hold)."""
        d = run.driver
        self.ds[:] = (d.handwheel, d._intent, d._speed_int, d.lane_offset, d.path_s, _none_nan(d.first_steer_time))
        self.hint[0] = run.path._hint
        self.lh[L_S], self.lh[L_GAMMA] = _none_nan(run.lane_hitch.s), run.lane_hitch.gamma
        plant, path, s = run.plant, run.path, run.sensors
        fric = plant.friction
        self._arguments = (
            float(run.cfg.driver_period), self.dp, self.ds, self.tp, self.spc_speed, self.spc_gain, path.s, path.x,
            path.y, path.heading, path.curvature, float(path.length), self.hint, self.rig, self.lh,
            bool(run.closed_loop), plant.y, plant.aux, plant.load, plant.mu, plant._hub_back, HUB_SIDE, self.fr,
            fric._var_left, fric._var_right, run._rec, run._hub, run._drive)
        self._sensor_arrays = (self.sp, s._yaw.state, s._ay.state, s._ax.state, s._hw.state, s._ws.state, s._mask,
                               run.lost_hub, run.lost_from, self.wheel_out)

    def store(self, run: 'ScenarioRun') -> None:
        """Give the run's Python objects this state (:meth:`sync`); the sensors' generator continues
        after the numbers used so far."""
        self.sync(run)
        if self._block_state is not None:
            rng = run.sensors._yaw.rng
            rng.bit_generator.state = self._block_state
            draw_block(rng, self.kinds, np.empty(self.at[0]))
            self._block_state = None
            self.draws = np.empty(0)
            self.at[0] = 0

    def sync(self, run: 'ScenarioRun') -> None:
        """Give the driver, the lane search and the hitch reference this state (after every
        compiled call: callers read them between periods)."""
        d, ds = run.driver, self.ds
        d.handwheel, d._intent, d._speed_int = float(ds[S_HANDWHEEL]), float(ds[S_INTENT]), float(ds[S_SPEED_INT])
        d.lane_offset, d.path_s = float(ds[S_LANE_OFFSET]), float(ds[S_PATH_S])
        d.first_steer_time = _nan_none(ds[S_FIRST_STEER])
        run.path._hint = int(self.hint[0])
        run.lane_hitch.s, run.lane_hitch.gamma = _nan_none(self.lh[L_S]), float(self.lh[L_GAMMA])

    def ensure_draws(self, run: 'ScenarioRun') -> None:
        """Random numbers for at least the next period: a new block where the last one ended once
        it is used up (each period takes the same count)."""
        if self.at[0] + self.per_period > self.draws.shape[0]:
            rng = run.sensors._yaw.rng
            self._block_state = rng.bit_generator.state
            self.draws = np.empty(self.per_period * min(self.BLOCK_PERIODS, run.n_out - run.k + 1))
            self.at[0] = 0
            draw_block(rng, self.kinds, self.draws)

    def world_rest(self, run: 'ScenarioRun') -> tuple:
        """The arguments of :func:`period_world` after the first five, the treadle profile as it
        stands."""
        tr = run.treadle
        if tr is not None:
            self.tp[:] = (1.0, tr.pressure, tr.ramp_time, _none_nan(tr.applied_at), _none_nan(tr.released_at))
        return (*self._arguments, self.draws, self.at, *self._sensor_arrays)

    def world_arguments(self, run: 'ScenarioRun', t: float) -> tuple:
        """The arguments of :func:`period_world` for the run's period ``run.k`` at ``t`` (s)."""
        self.ensure_draws(run)
        return (run.k, float(t), float(run._travelled), float(run._last_steer), float(run.plant.kingpin_load),
                *self.world_rest(run))

    def run_period(self, run: 'ScenarioRun', t: float) -> tuple | None:
        """:func:`period_world` on the run's arrays for its period ``run.k`` at ``t`` (s); ``None``
        when it declined (plant state not finite)."""
        out = period_world(*self.world_arguments(run, t))
        if not out[0]:
            return None
        self.sync(run)
        return out
