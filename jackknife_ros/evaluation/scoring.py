"""Plant-agnostic evaluation of the hitch-angle observer and its two baselines.

:func:`evaluate_observer` takes the :class:`~jackknife_ros.observer.sensor_frame.SensorFrame` sequence of one
run and that run's true hitch angle and rate, runs the EKF (:class:`~jackknife_ros.observer.ekf.HitchObserver`)
and both baselines (:mod:`jackknife_ros.observer.baselines`) through the same warning logic, and returns a
plain, JSON-able dict (the ``observer`` block of ``jackknife sim --json``).

The second half of the module makes synthetic truth without the truck plant: it integrates the
nonlinear :class:`~jackknife_ros.vehicle.observer_model.ObserverModel` (or the exact no-slip kinematics for
walking-speed manoeuvres) for a possibly different vehicle than the one the observer assumes, with
RK4 at 1 ms, and turns the result into sensor frames with 10 Hz low-pass-filtered noise, biases,
dropouts, NaNs and stale stamps. It is what the observer's own tests and benchmark run on; the end-to-
end numbers come from the plant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from jackknife_ros.common.jsonable import jsonable
from jackknife_ros.observer.sensor_frame import SensorFrame
from jackknife_ros.vehicle.load_transfer import tire_loads
from jackknife_ros.vehicle.observer_model import ObserverModel
from jackknife_ros.vehicle.params import PointMass, VehicleParams, remove_payload
from jackknife_ros.vehicle.tire import MU_REF

_RAD = math.pi / 180.0


# ==================================================================================================
# Evaluator
# ==================================================================================================
def _first_time(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def outside_box(gamma: np.ndarray, rate: np.ndarray, gamma_limit: float, rate_limit: float,
                speed: np.ndarray | None = None, min_speed: float = 0.0) -> np.ndarray:
    """Where the (γ, q) state is outside the box (and ``speed ≥ min_speed``, if given): bool array."""
    out = (np.abs(gamma) > gamma_limit) | (np.abs(rate) > rate_limit)
    if speed is not None:
        out &= np.asarray(speed) >= min_speed
    return out


def box_exit_time(t: np.ndarray, gamma: np.ndarray, rate: np.ndarray, gamma_limit: float,
                  rate_limit: float, speed: np.ndarray | None = None,
                  min_speed: float = 0.0) -> float | None:
    """First time the (γ, q) state is outside the box (while ``speed ≥ min_speed`` if given)."""
    return _first_time(np.asarray(t), outside_box(gamma, rate, gamma_limit, rate_limit, speed, min_speed))


def alert_episodes(t: np.ndarray, levels: np.ndarray) -> list[dict[str, Any]]:
    """Maximal intervals with level ≥ CAUTION: ``[{'start', 'end', 'max_level'}]`` (times in s;
    ``end`` is the last sample still alerting)."""
    on = np.asarray(levels) >= 1
    out: list[dict[str, Any]] = []
    i, n = 0, on.size
    while i < n:
        if on[i]:
            j = i
            while j + 1 < n and on[j + 1]:
                j += 1
            out.append({'start': float(t[i]), 'end': float(t[j]), 'max_level': int(np.max(levels[i:j + 1]))})
            i = j + 1
        else:
            i += 1
    return out


def _metrics(t: np.ndarray, est_g: np.ndarray, est_q: np.ndarray, levels: np.ndarray,
             true_g: np.ndarray, true_q: np.ndarray, exit_t: float | None, stable: bool,
             small_angle: float, outside: np.ndarray | None = None) -> dict[str, Any]:
    """Scores of one estimator. ``outside``: where the truth is out of the box (armed), on ``t``;
    default: from the first exit on."""
    ok = np.isfinite(est_g)
    err = np.where(ok, est_g - true_g, np.nan)
    qerr = np.where(np.isfinite(est_q), est_q - true_q, np.nan)
    small = ok & (np.abs(true_g) < small_angle)

    def rms(e: np.ndarray) -> float | None:
        e = e[np.isfinite(e)]
        return float(np.degrees(np.sqrt(np.mean(e * e)))) if e.size else None

    def mx(e: np.ndarray) -> float | None:
        e = e[np.isfinite(e)]
        return float(np.degrees(np.max(np.abs(e)))) if e.size else None

    caution_t = _first_time(t, levels >= 1)
    warning_t = _first_time(t, levels >= 2)
    episodes = alert_episodes(t, levels)
    # The alert that counts for the lead time is the episode active at the true box exit (an
    # earlier episode that was released again is a false alarm, not early detection); with none
    # active, the first episode after the exit (negative lead: late).
    counted = None
    if exit_t is not None:
        for ep in episodes:
            if ep['start'] <= exit_t <= ep['end'] or ep['start'] > exit_t:
                counted = ep
                break
    lead = (exit_t - counted['start']) if counted is not None else None
    warn_lead = (exit_t - warning_t) if (exit_t is not None and warning_t is not None) else None
    # An alarm episode is borne out when the truth is outside the box at some time while it lasts
    # (a CAUTION that predicted the exit, a WARNING during it); one during which the truth stays
    # inside is false, on any run — also before the exit of a jackknife or after the recovery of a
    # run that leaves the box and comes back. On a run declared stable every episode is false.
    if outside is None:
        outside = t >= exit_t if exit_t is not None else np.zeros(t.shape, dtype=bool)
    for ep in episodes:
        ep['borne_out'] = (not stable) and bool(np.any(outside[(t >= ep['start']) & (t <= ep['end'])]))
    false_eps = [ep for ep in episodes if not ep['borne_out']]
    return {
        'hitch_angle_rms_error_deg': rms(err),
        'hitch_angle_max_error_deg': mx(err),
        'hitch_angle_rms_error_small_deg': rms(np.where(small, err, np.nan)),
        'hitch_angle_max_error_small_deg': mx(np.where(small, err, np.nan)),
        'hitch_rate_rms_error_deg_s': rms(qerr),
        'estimate_available_fraction': float(np.mean(ok)) if ok.size else 0.0,
        'first_caution_t': caution_t,
        'first_warning_t': warning_t,
        'alert_start_t': counted['start'] if counted is not None else None,
        'lead_time_s': lead,
        'warning_lead_time_s': warn_lead,
        'caution_before_warning': (caution_t is not None and (warning_t is None or caution_t <= warning_t)),
        'false_alarm': bool(false_eps),
        'false_alarm_count': len(false_eps),
        'false_alarm_times': [ep['start'] for ep in false_eps],
        'alarm_episodes': episodes,
        'caution_fraction': float(np.mean(levels >= 1)) if levels.size else 0.0,
    }


def _check_truth(tt: np.ndarray, *series: Any) -> None:
    """Raise ValueError unless the truth is a usable time series (np.interp would silently
    misread a non-increasing time base)."""
    if tt.ndim != 1 or tt.size < 2:
        raise ValueError(f'truth time base needs at least 2 samples, got shape {tt.shape}')
    if not (np.all(np.isfinite(tt)) and np.all(np.diff(tt) > 0)):
        raise ValueError('truth time base must be finite and strictly increasing')
    for name, s in zip(('hitch angle', 'hitch rate', 'speed'), series):
        if s is not None and np.shape(s) != tt.shape:
            raise ValueError(f'truth {name} has shape {np.shape(s)}, the time base {tt.shape}')


def evaluate_observer(frames: Sequence[SensorFrame], truth_t: Sequence[float], truth_hitch_angle: Sequence[float],
                      truth_hitch_rate: Sequence[float], vehicle: VehicleParams, config: Any = None,
                      truth_speed: Sequence[float] | None = None, stable: bool | None = None,
                      small_angle_deg: float = 10.0, estimators: Iterable[str] = ('ekf', 'kinematic', 'linear_kf'),
                      friction: float | None = None) -> dict[str, Any]:
    """Run the EKF and both baselines on one run's frames and score them against the truth.

    :param frames: the run's sensor frames, in time order (bad frames included: they are part of the
        test).
    :param truth_t, truth_hitch_angle, truth_hitch_rate: the true hitch angle (rad) and rate (rad/s)
        of the same run on any time base covering the frames; interpolated at the frame times.
    :param vehicle: the vehicle the observer assumes.
    :param config: :class:`~jackknife_ros.observer.config.ObserverConfig` (default:
        ``config/observer.yaml``).
    :param truth_speed: optional true forward speed (m/s) on ``truth_t``; the true box exit then
        counts only while the speed is above the warning's arming speed (the suppression's own
        definition).
    :param stable: declare the run stable (``True``: any CAUTION/WARNING is a false alarm) or not;
        ``None`` infers it: stable if the truth never leaves the box (while armed). Otherwise an
        alarm episode is false when the truth stays inside the box all the while it lasts
        (``alarm_episodes`` marks each ``borne_out`` or not).
    :param friction: surface friction the EKF assumes for this run (``None``: the config's).

    Returns a JSON-able dict: run facts (``true_box_exit_t``, ``stable``, box limits) and one block per
    estimator with hitch-angle RMS/max errors (overall and while ``|γ_true| <`` ``small_angle_deg``),
    hitch-rate RMS error, first CAUTION and WARNING times, ``lead_time_s`` (true box exit − first
    CAUTION), ``false_alarm``, and counts of the status flags the estimator raised.
    """
    from jackknife_ros.observer.baselines import KinematicHitchObserver, LinearHitchKF
    from jackknife_ros.observer.config import load_observer_config
    from jackknife_ros.observer.ekf import HitchObserver
    from jackknife_ros.observer.output import status_names

    if config is None:
        config = load_observer_config()
    wc = config.warning
    t_frames = np.array([float(getattr(f, 't', math.nan)) for f in frames], dtype=float)
    tt = np.asarray(truth_t, dtype=float)
    _check_truth(tt, truth_hitch_angle, truth_hitch_rate, truth_speed)
    tg = np.interp(t_frames, tt, np.asarray(truth_hitch_angle, dtype=float), left=np.nan, right=np.nan)
    tq = np.interp(t_frames, tt, np.asarray(truth_hitch_rate, dtype=float), left=np.nan, right=np.nan)
    ts = (np.interp(t_frames, tt, np.asarray(truth_speed, dtype=float)) if truth_speed is not None else None)
    valid_t = np.isfinite(t_frames) & np.isfinite(tg)
    exit_t = box_exit_time(t_frames[valid_t], tg[valid_t], tq[valid_t], wc.hitch_angle_limit,
                           wc.hitch_rate_limit, ts[valid_t] if ts is not None else None,
                           wc.arm_speed if ts is not None else 0.0)
    exit_raw = box_exit_time(t_frames[valid_t], tg[valid_t], tq[valid_t], wc.hitch_angle_limit,
                             wc.hitch_rate_limit)
    is_stable = (exit_t is None) if stable is None else bool(stable)
    outside = outside_box(tg, tq, wc.hitch_angle_limit, wc.hitch_rate_limit, ts, wc.arm_speed)

    result: dict[str, Any] = {
        'frames': len(frames),
        'duration_s': float(np.nanmax(t_frames) - np.nanmin(t_frames)) if np.any(np.isfinite(t_frames)) else 0.0,
        'box': {'hitch_angle_limit_deg': math.degrees(wc.hitch_angle_limit),
                'hitch_rate_limit_deg_s': math.degrees(wc.hitch_rate_limit),
                'arm_speed_mps': wc.arm_speed},
        'true_box_exit_t': exit_t,
        'true_box_exit_unarmed_t': exit_raw,
        'true_max_abs_hitch_angle_deg': float(np.degrees(np.nanmax(np.abs(tg)))) if np.any(np.isfinite(tg)) else None,
        'stable': is_stable,
        'small_angle_deg': small_angle_deg,
        'estimators': {},
    }
    makers: dict[str, Callable[[], Any]] = {
        'ekf': lambda: HitchObserver(vehicle, config),
        'kinematic': lambda: KinematicHitchObserver(vehicle, config),
        'linear_kf': lambda: LinearHitchKF(vehicle, config),
    }
    for name in estimators:
        est = makers[name]()
        if friction is not None and hasattr(est, 'set_friction'):
            est.set_friction(friction)
        n = len(frames)
        g = np.full(n, np.nan)
        q = np.full(n, np.nan)
        lv = np.zeros(n, dtype=int)
        flags: dict[str, int] = {}
        modes: dict[str, int] = {}
        reinit = 0
        for i, fr in enumerate(frames):
            o = est.step(fr)
            g[i], q[i], lv[i] = o.hitch_angle, o.hitch_rate, int(o.warning)
            for nm in status_names(o.status):
                flags[nm] = flags.get(nm, 0) + 1
            modes[o.mode] = modes.get(o.mode, 0) + 1
            if o.diagnostic:
                reinit += 1
        sel = valid_t
        m = _metrics(t_frames[sel], g[sel], q[sel], lv[sel], tg[sel], tq[sel], exit_t, is_stable,
                     small_angle_deg * _RAD, outside[sel])
        m['status_counts'] = flags
        m['mode_counts'] = modes
        m['diagnostics'] = reinit
        result['estimators'][name] = m
    ekf = result['estimators'].get('ekf')
    if ekf is not None:
        others = [result['estimators'][k] for k in ('kinematic', 'linear_kf') if k in result['estimators']]

        def better(key: str, larger: bool) -> bool | None:
            a = ekf.get(key)
            bs = [o.get(key) for o in others]
            if a is None or any(b is None for b in bs) or not bs:
                return None
            return all((a > b) if larger else (a < b) for b in bs)
        # Accuracy is compared where the warning is decided (|γ| < 10°): past the box, through a
        # spin to 60-90°, no estimator's error says anything about the warning, and a body-frame
        # accelerometer saturating there decides who "wins".
        result['ekf_beats_baselines'] = {
            'hitch_angle_rms_error': better('hitch_angle_rms_error_small_deg', False),
            'lead_time': better('lead_time_s', True),
        }
    return result


def observer_block(frames: Sequence[SensorFrame], t: Sequence[float], hitch_angle: Sequence[float],
                   hitch_rate: Sequence[float], vehicle: VehicleParams, config: Any = None, *,
                   truth_speed: Sequence[float] | None = None, stable: bool | None = None,
                   friction: float | None = None) -> dict[str, Any]:
    """The ``observer`` block of ``jackknife sim --json``: :func:`evaluate_observer` on one run,
    as strict-JSON-able plain types (``None`` for anything not defined, e.g. no box exit).

    ``t`` (s), ``hitch_angle`` (rad), ``hitch_rate`` (rad/s): the run's true hitch state (the
    plant's ``SimResult.t``, ``series['hitch_angle']``, ``series['hitch_rate']``). ``vehicle``: the
    vehicle the observer assumes; ``config``: :class:`~jackknife_ros.observer.config.ObserverConfig` (default
    ``config/observer.yaml``). Pass ``truth_speed`` (m/s, e.g. ``series['speed']``) so that a box
    exit while the warning is disarmed (below ``arm_speed``) is not counted as one.
    """
    from jackknife_ros.observer.config import load_observer_config

    cfg = config if config is not None else load_observer_config()
    res = evaluate_observer(frames, t, hitch_angle, hitch_rate, vehicle, cfg, truth_speed=truth_speed,
                            stable=stable, friction=friction)
    res['observer_vehicle'] = vehicle.name
    res['observer_config'] = cfg.source
    res['observer_friction'] = friction if friction is not None else cfg.friction
    return jsonable(res)


# ==================================================================================================
# Synthetic truth (no plant): the observer model itself, or exact kinematics at walking speed
# ==================================================================================================
def scale_trailer_payload(p: VehicleParams, factor: float, name: str | None = None) -> VehicleParams:
    """The same rig with the trailer's payload mass scaled so that the trailer mass is ``factor`` ×
    the original: the extra (or missing) mass is a point mass at the trailer CG, so the CG stays, the
    yaw inertia scales with the mass about it, and the static loads follow from statics."""
    dm = p.m2 * (1.0 - factor)        # mass to remove (negative adds)
    q = remove_payload(p, [PointMass(dm, p.d)], name=name or f'{p.name}_x{factor:g}')
    # A point mass at the CG adds no inertia about it; scale J2 with the mass instead so the trailer's
    # radius of gyration is kept (payload spread like the original one).
    return replace(q, J2=p.J2 * factor)


@dataclass(frozen=True)
class SyntheticScenario:
    """A manoeuvre for the synthetic truth. Functions of time ``t`` (s):

    ``steer(t)`` road-wheel steer (rad); ``accel(t)`` longitudinal acceleration (m/s², braking < 0);
    ``kappa(t)`` per-axle longitudinal slip (5). ``kinematic=True`` integrates the exact no-slip
    kinematics instead of the tire model (walking-speed yard manoeuvres at any articulation).
    ``stable`` is what the scenario is designed to be (used for false-alarm counting).
    """

    name: str
    duration: float
    speed: float
    steer: Callable[[float], float]
    accel: Callable[[float], float] = lambda t: 0.0
    kappa: Callable[[float], Sequence[float]] = lambda t: (0.0, 0.0, 0.0, 0.0, 0.0)
    mu: float = 0.55
    kinematic: bool = False
    stable: bool = True
    min_speed: float = 0.5
    initial_hitch_angle: float = 0.0


@dataclass
class TruthRun:
    """True signals at the integration step (1 ms): states, inputs and measured quantities."""

    t: np.ndarray
    v: np.ndarray
    r: np.ndarray
    q: np.ndarray
    gamma: np.ndarray
    u: np.ndarray
    steer: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    kappa: np.ndarray           # (n, 5)
    scenario: SyntheticScenario
    vehicle: VehicleParams


def simulate_truth(scn: SyntheticScenario, vehicle: VehicleParams, dt: float = 1e-3,
                   friction_slip_exponent: float | None = None) -> TruthRun:
    """Integrate the scenario with fixed-step RK4 (inputs held over each step).

    ``friction_slip_exponent`` p: how the lateral curve scales with the scenario's μ,
    ``F(α, κ; μ) = (μ/μ_ref)·F(α·s, κ·s)``, ``s = (μ_ref/μ)^p`` (0: the source's eq. 5.90; κ enters
    through the eq. 5.89 slip derating); ``None`` takes the
    observer's default (:class:`~jackknife_ros.observer.config.ObserverConfig`), so that the synthetic truth is the
    observer's own model.
    """
    if friction_slip_exponent is None:
        from jackknife_ros.observer.config import ObserverConfig
        friction_slip_exponent = ObserverConfig().friction_slip_exponent
    slip_scale = (MU_REF / scn.mu) ** friction_slip_exponent
    n = int(round(scn.duration / dt)) + 1
    t = np.arange(n) * dt
    X = np.zeros((n, 4))
    U = np.zeros(n)
    D = np.zeros(n)
    AX = np.zeros(n)
    AY = np.zeros(n)
    KA = np.zeros((n, 5))
    x = np.array([0.0, 0.0, 0.0, scn.initial_hitch_angle])
    u = scn.speed
    model = ObserverModel(vehicle)
    p = vehicle
    bt, e, ft, lev = p.tractor_wheelbase, p.tractor_wheelbase - p.c, p.trailer_wheelbase, p.tractor_wheelbase - p.a
    ay_prev = 0.0
    for i in range(n):
        ti = t[i]
        d = float(scn.steer(ti))
        ax = float(scn.accel(ti)) if u > scn.min_speed else 0.0
        kap = np.asarray(scn.kappa(ti), dtype=float)
        if scn.kinematic:
            r = u * math.tan(d) / bt
            g = x[3]

            def gdot(gg: float) -> float:
                return (-u * math.sin(gg) + e * r * math.cos(gg)) / ft - r
            k1 = gdot(g)
            k2 = gdot(g + 0.5 * dt * k1)
            k3 = gdot(g + 0.5 * dt * k2)
            k4 = gdot(g + dt * k3)
            X[i] = (lev * r, r, k1, g)
            AY[i] = u * r
            x = np.array([lev * r, r, 0.0, g + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        else:
            c = model.prepare(tire_loads(p, ax, ay_prev).side, np.clip(kap * slip_scale, -1.0, 1.0), scn.mu)
            if slip_scale != 1.0:
                c = replace(c, B=tuple(b * slip_scale for b in c.B))
            xt = tuple(x)

            def f(xx: Sequence[float]) -> np.ndarray:
                return np.array(model.f(tuple(xx), d, u, c))
            k1 = f(xt)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            X[i] = x
            AY[i] = k1[0] + u * x[1]
            ay_prev = AY[i]
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        U[i], D[i], AX[i], KA[i] = u, d, ax, kap
        u = max(scn.min_speed, u + ax * dt)
    return TruthRun(t=t, v=X[:, 0], r=X[:, 1], q=X[:, 2], gamma=X[:, 3], u=U, steer=D, ax=AX, ay=AY,
                    kappa=KA, scenario=scn, vehicle=vehicle)


@dataclass(frozen=True)
class SensorNoise:
    """Sensor imperfections for :func:`make_frames` (SI). Noise is white noise low-pass filtered at
    ``cutoff`` Hz (second-order Butterworth), scaled to the given standard deviation."""

    yaw_rate_std: float = 0.2 * _RAD
    yaw_rate_bias: float = 0.0
    lateral_accel_std: float = 0.05
    lateral_accel_bias: float = 0.0
    longitudinal_accel_std: float = 0.05
    handwheel_std: float = 0.5 * _RAD
    handwheel_bias: float = 0.0
    wheel_speed_std: float = 0.02
    cutoff: float = 10.0
    dropout_prob: float = 0.0        # per frame: the IMU sample is missing (nan)
    nan_prob: float = 0.0            # per frame and signal: nan or inf in that signal
    stale_prob: float = 0.0          # per frame: the IMU stamp is older than the observer accepts
    stale_age: float = 0.2
    outlier_prob: float = 0.0        # per frame: a spike on the yaw rate
    outlier_size: float = 0.3        # rad/s
    trailer_wheel_speeds: bool = True
    seed: int = 1


def _filtered_noise(rng: np.random.Generator, n: int, fs: float, cutoff: float) -> np.ndarray:
    from scipy.signal import butter, lfilter
    w = rng.standard_normal(n + 2000)
    b, a = butter(2, cutoff / (0.5 * fs))
    y = lfilter(b, a, w)[2000:]
    s = np.std(y)
    return y / s if s > 0 else y


def make_frames(run: TruthRun, noise: SensorNoise = SensorNoise(), rate: float = 100.0) -> list[SensorFrame]:
    """Sample the truth at ``rate`` Hz into sensor frames with noise, bias and faults.

    Sensors: IMU (yaw rate, lateral and longitudinal acceleration at the tractor CG), hand wheel
    (steering ratio of the truth vehicle), wheel speeds on the ABS-sensed hubs (tractor 4s/4m: L1 R1
    L2 R2; trailer 2s/2m: L4 R4, optional), each hub's speed being its forward speed in the turn
    times ``1 + κ`` of its axle.
    """
    rng = np.random.default_rng(noise.seed)
    dt_truth = float(run.t[1] - run.t[0])
    fs = 1.0 / dt_truth
    n = run.t.size
    nz = {k: _filtered_noise(rng, n, fs, noise.cutoff) for k in ('r', 'ay', 'ax', 'hw')}
    wnz = [_filtered_noise(rng, n, fs, noise.cutoff) for _ in range(10)]
    p = run.vehicle
    ys = (0.5 * p.tires.track_steer,) + (0.5 * p.tires.track_dual,) * 4
    step = max(1, int(round(1.0 / (rate * dt_truth))))
    frames = []
    sensed = [0, 1, 2, 3] + ([6, 7] if noise.trailer_wheel_speeds else [])
    for i in range(0, n, step):
        t = float(run.t[i])
        r = run.r[i] + noise.yaw_rate_bias + noise.yaw_rate_std * nz['r'][i]
        if rng.random() < noise.outlier_prob:
            r += noise.outlier_size * (1 if rng.random() < 0.5 else -1)
        ay = run.ay[i] + noise.lateral_accel_bias + noise.lateral_accel_std * nz['ay'][i]
        # The accelerometer reads the body-frame acceleration u̇ − v·r, not u̇.
        ax = run.ax[i] - run.v[i] * run.r[i] + noise.longitudinal_accel_std * nz['ax'][i]
        hw = (run.steer[i] * p.steering_ratio + noise.handwheel_bias + noise.handwheel_std * nz['hw'][i])
        u, rr, qq, gg, vv = run.u[i], run.r[i], run.q[i], run.gamma[i], run.v[i]
        ws = np.full(10, np.nan)
        # Trailer axle forward speed: the kingpin velocity along the trailer axis.
        ut = u * math.cos(gg) + (vv - p.h * rr) * math.sin(gg)
        for hub in sensed:
            axle, side = divmod(hub, 2)
            y = ys[axle] if side == 0 else -ys[axle]
            vx = (u - y * rr) if axle < 3 else (ut - y * (rr + qq))
            ws[hub] = max(0.0, vx * (1.0 + run.kappa[i, axle]) + noise.wheel_speed_std * wnz[hub][i])
        imu_stamp = t
        if rng.random() < noise.stale_prob:
            imu_stamp = t - noise.stale_age
        fr = SensorFrame(t=t, yaw_rate=float(r), lateral_accel=float(ay), longitudinal_accel=float(ax),
                         imu_stamp=imu_stamp, handwheel_angle=float(hw), steering_stamp=t,
                         wheel_speed=ws, wheel_speed_stamp=t)
        if rng.random() < noise.dropout_prob:
            fr.yaw_rate = fr.lateral_accel = fr.longitudinal_accel = math.nan
        if noise.nan_prob > 0:
            for name in ('yaw_rate', 'lateral_accel', 'handwheel_angle'):
                if rng.random() < noise.nan_prob:
                    setattr(fr, name, math.inf if rng.random() < 0.3 else math.nan)
        frames.append(fr)
    return frames


# --------------------------------------------------------------------------------------------------
# Scenario library
# --------------------------------------------------------------------------------------------------
CURVE_RADIUS = 152.4   # m, the source's brake-in-turn curve (500 ft)


def _ramp(t: float, t0: float, t1: float) -> float:
    return 0.0 if t <= t0 else (1.0 if t >= t1 else (t - t0) / (t1 - t0))


def curve_steer(vehicle: VehicleParams, radius: float = CURVE_RADIUS, scale: float = 1.0,
                t0: float = 0.5, t1: float = 1.5) -> Callable[[float], float]:
    """Ramp into the kinematic steer of a curve (``scale`` × wheelbase/radius)."""
    d = scale * vehicle.tractor_wheelbase / radius
    return lambda t: d * _ramp(t, t0, t1)


def scenario_library(vehicle: VehicleParams) -> dict[str, SyntheticScenario]:
    """The synthetic manoeuvres used by the observer's tests (names follow spec §9 where they can).

    Steer amplitudes of the linear-range tests are road-wheel degrees; see the module notes.
    """
    lib: dict[str, SyntheticScenario] = {}
    u60 = 60.0 / 3.6
    lib['sine_2deg_60kph'] = SyntheticScenario(
        'sine_2deg_60kph', 12.0, u60,
        steer=lambda t: min(0.75 * t, 2.0) * _RAD * math.sin(2 * math.pi * 0.5 * t))
    for a in (1, 2, 3):
        lib[f'step_{a}deg_60kph'] = SyntheticScenario(
            f'step_{a}deg_60kph', 8.0, u60, steer=lambda t, a=a: a * _RAD * _ramp(t, 1.0, 1.1))
    lib['steady_curve_70kph'] = SyntheticScenario(
        'steady_curve_70kph', 10.0, 70 / 3.6, steer=curve_steer(vehicle, scale=1.15))

    def abs_kappa(t: float, t0: float = 3.0) -> tuple[float, ...]:
        if t < t0:
            return (0.0,) * 5
        # ABS-like sawtooth slip cycles (≈ 4 Hz), deeper on the trailer (spec §6 thresholds).
        ph = ((t - t0) * 4.0) % 1.0
        tri = 1.0 - abs(2.0 * ph - 1.0)
        return (-0.01 - 0.03 * tri, -0.01 - 0.02 * tri, -0.01 - 0.02 * tri, -0.03 - 0.09 * tri, -0.03 - 0.09 * tri)
    lib['brake_in_turn_abs_mu055'] = SyntheticScenario(
        'brake_in_turn_abs_mu055', 9.0, 73.0 / 3.6 * 0.85, steer=curve_steer(vehicle, scale=1.1),
        accel=lambda t: -2.5 * _ramp(t, 3.0, 3.3), kappa=abs_kappa, mu=0.55)

    def lock_kappa(t: float, t0: float = 3.0, t_lock: float = 0.8) -> tuple[float, ...]:
        k = -_ramp(t, t0, t0 + t_lock)
        return (-0.02 * _ramp(t, t0, t0 + 0.3), k, k, -0.05 * _ramp(t, t0, t0 + 0.3), -0.05 * _ramp(t, t0, t0 + 0.3))
    lib['locked_drive_jackknife_mu03'] = SyntheticScenario(
        'locked_drive_jackknife_mu03', 5.5, 62.6 / 3.6 * 0.9, steer=curve_steer(vehicle, scale=1.0),
        accel=lambda t: -2.0 * _ramp(t, 3.0, 3.3), kappa=lock_kappa, mu=0.30, stable=False)
    lib['locked_drive_jackknife_mu055'] = SyntheticScenario(
        'locked_drive_jackknife_mu055', 5.5, 73.0 / 3.6 * 0.9, steer=curve_steer(vehicle, scale=1.0),
        accel=lambda t: -2.5 * _ramp(t, 3.0, 3.3), kappa=lambda t: lock_kappa(t, t_lock=1.0), mu=0.55,
        stable=False)
    lib['yard_turn'] = SyntheticScenario(
        'yard_turn', 40.0, 1.5, steer=lambda t: 0.45 * _ramp(t, 2.0, 6.0) - 0.45 * _ramp(t, 25.0, 29.0),
        kinematic=True, stable=True)
    return lib
