"""The ABS ECU compiled: :class:`~sim_nodes.brakes.abs_controller.AbsController`'s control tick on arrays.

:class:`CompiledAbsController` is the same ECU (same reference speed, truth table, recovery,
computation lag and sensor faults, see :mod:`sim_nodes.brakes.abs_controller`) with its state in
numpy arrays and its tick, :func:`ecu_update`, compiled; so the in-process simulator can run the
ticks inside its compiled brake and plant steps (:mod:`sim_nodes.substeps`) instead of calling
back into Python every 10 ms. The plain-Python :class:`AbsController` stays the reference it is
pinned to, tick by tick (``test/test_abs_kernel.py``): the same operations in the same order, so
the same numbers to the last bit. Python's ``min``/``max`` of two floats keep the first unless the
second is strictly smaller/larger (a NaN never wins); :func:`py_min` and :func:`py_max` do the same.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from jackknife_ros.common.jit import njit
# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from sim_nodes.brakes.abs_controller import (
    BUILD,
    DUMP,
    FAULT,
    FMI_ABNORMAL_RATE,
    FMI_ERRATIC,
    FMI_OPEN_CIRCUIT,
    FMI_TEXT,
    HOLD,
    TRUTH_TABLE,
    WHEEL_NAMES,
    AbsEcuBase,
    AbsParams,
    FaultRecord,
    ecu_constants,
)

# Float parameters (EcuState.fp).
(F_PERIOD, F_RADIUS, F_MIN_SPAN, F_WINDOW, F_OFFSET, F_OFFSET_IDLE, F_DMIN, F_DMAX, F_RISE, F_RELEASE,
 F_TOP_WINDOW, F_MAX_SPEED, F_MAX_RATE, F_K1, F_K2, F_CYCLE_EXIT, F_MIN_SPEED) = range(17)
# Integer parameters (EcuState.ip).
I_WINDOW_TICKS, I_BUILD_TICKS, I_HOLD_TICKS, I_OFF = range(4)
# Scalar state (EcuState.sc): reference speed m/s, deceleration estimate m/s², next tick s.
S_VREF, S_DECEL, S_NEXT_TICK = range(3)
# Counters (EcuState.cnt): ticks, ring heads and lengths, faults created so far.
C_TICKS, C_ROLL_HEAD, C_ROLL_LEN, C_HIST_HEAD, C_HIST_LEN, C_PEND_HEAD, C_FAULTS = range(7)
# Channel floats (EcuState.chf rows).
CF_LAST_MOD, CF_HOLD_DECEL, CF_PRESSURE, CF_UNSTABLE, CF_TOP_T, CF_TOP_V, CF_ANY_T, CF_ANY_V = range(8)
# Channel integers (EcuState.chi rows).
(CI_IN_CYCLE, CI_DUMPED, CI_STEP_COUNT, CI_FAILED, CI_DUMPS, CI_LAST_RAW, CI_LAST_CMD, CI_HELD,
 CI_RELEASED) = range(9)
# Fault slots (EcuState.fault_i[slot, condition]): exists, active, occurrence count, creation
# order, wheel that raised it; EcuState.fault_t[slot, condition]: first, last time.
FI_EXISTS, FI_ACTIVE, FI_COUNT, FI_ORDER, FI_WHEEL = range(5)
#: The sensor conditions in the order the reference checks them.
CONDITION_FMI = (FMI_OPEN_CIRCUIT, FMI_ERRATIC, FMI_ABNORMAL_RATE)

_TRUTH = np.array(TRUTH_TABLE, dtype=np.int8)
# Sizes at the head of the integer block: sensed wheels, channels, rolling-sample ring rows,
# deceleration-history ring length, computation-lag periods.
Z_N, Z_M, Z_ROLL, Z_HIST, Z_LAG = range(5)
N_FP, N_SC, N_IP, N_CNT, N_SIZES = 17, 3, 4, 7, 5


class EcuState(NamedTuple):
    """One ECU's parameters and state as the compiled tick sees them: named views into the three
    blocks (float, integer, int8) that are the ECU (:func:`ecu_views`)."""

    fp: np.ndarray          # float parameters, F_*
    ip: np.ndarray          # integer parameters, I_*
    hold: np.ndarray        # (m,) HOLD slip per channel
    dump: np.ndarray        # (m,) DUMP slip per channel
    fill: np.ndarray        # (m,) chamber-model fill fraction per tick
    exhaust: np.ndarray     # (m,) chamber-model exhaust factor per tick
    fault_slot: np.ndarray  # (n,) fault slot of each sensed wheel (wheels sharing an SPN share one)
    sc: np.ndarray          # S_*
    cnt: np.ndarray         # C_*
    commands: np.ndarray    # (m,) int8 commands in force
    abs_active: np.ndarray  # (m,) int8, channel in an ABS cycle
    slip: np.ndarray        # (n,)
    wheel_decel: np.ndarray  # (n,) rad/s²
    prev_speed: np.ndarray  # (n,) last valid wheel speed, rad/s
    prev_decel: np.ndarray  # (n,) wheel deceleration of the previous tick
    wheel_failed: np.ndarray  # (n,) int8
    chf: np.ndarray         # (8, m) CF_*
    chi: np.ndarray         # (9, m) CI_*
    rolling: np.ndarray     # (window + 2, 3) ring: time, speed, wheel of the rolling samples
    history: np.ndarray     # (window + 1,) ring: deceleration estimates
    pending: np.ndarray     # (lag, m) int8 ring: computed, not yet output commands
    fault_i: np.ndarray     # (n, 3, 5) FI_*
    fault_t: np.ndarray     # (n, 3, 2)
    omega: np.ndarray       # (n,) scratch: checked wheel speeds of a tick
    new: np.ndarray         # (m,) int8 scratch: commands computed at a tick


@njit
def block_sizes(n: int, m: int, roll: int, hist: int, lag: int) -> tuple[int, int, int]:
    """Lengths of an ECU's float, integer and int8 blocks."""
    return (N_FP + N_SC + 4 * m + 5 * n + 8 * m + 3 * roll + hist + 6 * n,
            N_SIZES + N_IP + N_CNT + n + 9 * m + 15 * n,
            3 * m + n + lag * m)


@njit
def ecu_views(fb: np.ndarray, ib: np.ndarray, cb: np.ndarray) -> EcuState:
    """The named views of an ECU's blocks (the layout of :func:`block_sizes`)."""
    n, m, roll, hist, lag = ib[Z_N], ib[Z_M], ib[Z_ROLL], ib[Z_HIST], ib[Z_LAG]
    o = N_FP + N_SC
    chp = fb[o:o + 4 * m].reshape((4, m))
    o += 4 * m
    wf = fb[o:o + 5 * n].reshape((5, n))
    o += 5 * n
    chf = fb[o:o + 8 * m].reshape((8, m))
    o += 8 * m
    rolling = fb[o:o + 3 * roll].reshape((roll, 3))
    o += 3 * roll
    history = fb[o:o + hist]
    o += hist
    fault_t = fb[o:o + 6 * n].reshape((n, 3, 2))
    q = N_SIZES + N_IP + N_CNT
    fault_slot = ib[q:q + n]
    q += n
    chi = ib[q:q + 9 * m].reshape((9, m))
    q += 9 * m
    fault_i = ib[q:q + 15 * n].reshape((n, 3, 5))
    return EcuState(fb[0:N_FP], ib[N_SIZES:N_SIZES + N_IP], chp[0], chp[1], chp[2], chp[3], fault_slot,
                    fb[N_FP:N_FP + N_SC], ib[N_SIZES + N_IP:N_SIZES + N_IP + N_CNT], cb[0:m], cb[m:2 * m],
                    wf[0], wf[1], wf[2], wf[3], cb[3 * m:3 * m + n], chf, chi, rolling, history,
                    cb[3 * m + n:3 * m + n + lag * m].reshape((lag, m)), fault_i, fault_t, wf[4], cb[2 * m:3 * m])


@njit
def py_min(a: float, b: float) -> float:
    """Python's ``min(a, b)`` of two floats: ``a`` unless ``b`` is smaller."""
    return b if b < a else a


@njit
def py_max(a: float, b: float) -> float:
    """Python's ``max(a, b)`` of two floats: ``a`` unless ``b`` is larger."""
    return b if b > a else a


@njit
def _ring_append(buf: np.ndarray, cnt: np.ndarray, head_at: int, len_at: int) -> int:
    """Make room at the end of a bounded ring (dropping the oldest when full, as a deque with a
    ``maxlen``); returns the row to write."""
    cap = buf.shape[0]
    if cnt[len_at] == cap:
        cnt[head_at] = (cnt[head_at] + 1) % cap
        cnt[len_at] -= 1
    row = (cnt[head_at] + cnt[len_at]) % cap
    cnt[len_at] += 1
    return row


@njit
def _set_condition(e: EcuState, slot: int, c: int, present: bool, time: float, wheel: int) -> None:
    fi = e.fault_i
    if present:
        if fi[slot, c, FI_EXISTS] == 0:
            fi[slot, c, FI_EXISTS] = 1
            fi[slot, c, FI_ORDER] = e.cnt[C_FAULTS]
            fi[slot, c, FI_WHEEL] = wheel
            e.cnt[C_FAULTS] += 1
            e.fault_t[slot, c, 0] = time
        if fi[slot, c, FI_ACTIVE] == 0:
            fi[slot, c, FI_COUNT] = min(fi[slot, c, FI_COUNT] + 1, 126)
        fi[slot, c, FI_ACTIVE] = 1
        e.fault_t[slot, c, 1] = time
    elif fi[slot, c, FI_EXISTS] != 0:
        fi[slot, c, FI_ACTIVE] = 0


@njit
def _check_sensor(e: EcuState, i: int, omega: float, time: float) -> float:
    fp = e.fp
    lost = omega != omega
    s = math.nan if lost else abs(omega)
    erratic = (not lost) and (math.isinf(s) or s * fp[F_RADIUS] > fp[F_MAX_SPEED])
    prev = e.prev_speed[i]
    has_prev = prev == prev
    rate = ((not lost) and (not erratic) and has_prev
            and abs(s - prev) * fp[F_RADIUS] > fp[F_MAX_RATE] * fp[F_PERIOD])
    slot = e.fault_slot[i]
    _set_condition(e, slot, 0, lost, time, i)
    _set_condition(e, slot, 1, erratic, time, i)
    _set_condition(e, slot, 2, rate, time, i)
    if lost or erratic or rate:
        e.wheel_failed[i] = 1
    if e.wheel_failed[i]:
        e.wheel_decel[i] = math.nan
        return math.nan
    e.prev_decel[i] = e.wheel_decel[i]
    e.wheel_decel[i] = (prev - s) / fp[F_PERIOD] if has_prev else math.nan
    e.prev_speed[i] = s
    return s


@njit
def _slope(e: EcuState, time: float, v: float, wheel: int) -> float:
    """AbsController._slope on the rolling-sample ring."""
    buf, cnt = e.rolling, e.cnt
    cap = buf.shape[0]
    row = _ring_append(buf, cnt, C_ROLL_HEAD, C_ROLL_LEN)
    buf[row, 0] = time
    buf[row, 1] = v
    buf[row, 2] = wheel
    while cnt[C_ROLL_LEN] > 2 and \
            buf[(cnt[C_ROLL_HEAD] + cnt[C_ROLL_LEN] - 1) % cap, 0] - buf[cnt[C_ROLL_HEAD], 0] > e.fp[F_WINDOW]:
        cnt[C_ROLL_HEAD] = (cnt[C_ROLL_HEAD] + 1) % cap
        cnt[C_ROLL_LEN] -= 1
    if cnt[C_ROLL_LEN] < 2:
        return math.nan
    first = cnt[C_ROLL_HEAD]
    last = (first + cnt[C_ROLL_LEN] - 1) % cap
    t0, v0 = buf[first, 0], buf[first, 1]
    t1, v1 = buf[last, 0], buf[last, 1]
    return (v0 - v1) / (t1 - t0) if t1 - t0 >= e.fp[F_MIN_SPAN] else math.nan


@njit
def _forget_wheel(e: EcuState, wheel: int) -> None:
    """AbsController._forget_wheel: drop ``wheel``'s samples (kept ones move to the ring's start)."""
    buf, cnt = e.rolling, e.cnt
    cap = buf.shape[0]
    head, n = cnt[C_ROLL_HEAD], cnt[C_ROLL_LEN]
    found = False
    for q in range(n):
        if buf[(head + q) % cap, 2] == wheel:
            found = True
    if not found:
        return
    kept = np.empty((n, 3))
    k = 0
    for q in range(n):
        r = (head + q) % cap
        if buf[r, 2] != wheel:
            kept[k] = buf[r]
            k += 1
    for q in range(k):
        buf[q] = kept[q]
    cnt[C_ROLL_HEAD] = 0
    cnt[C_ROLL_LEN] = k
    e.sc[S_DECEL] = e.history[cnt[C_HIST_HEAD]]


@njit
def _reference(e: EcuState, time: float, omega: np.ndarray) -> float:
    fp, chi, chf, sc = e.fp, e.chi, e.chf, e.sc
    n = omega.shape[0]
    T, r = fp[F_PERIOD], fp[F_RADIUS]
    i_max = -1
    for i in range(n):
        if omega[i] == omega[i] and (i_max < 0 or omega[i] > omega[i_max]):
            i_max = i
    v_wheel = omega[i_max] * r
    vref = sc[S_VREF]
    if vref != vref:
        _slope(e, time, v_wheel, i_max)
        sc[S_VREF] = v_wheel
        return v_wheel
    cycling = False
    for j in range(chi.shape[1]):
        if chi[CI_IN_CYCLE, j] != 0:
            cycling = True
    offset = fp[F_OFFSET] if cycling else fp[F_OFFSET_IDLE]
    ramp = vref - py_min(py_max(sc[S_DECEL] + offset, fp[F_DMIN]), fp[F_DMAX]) * T
    decel = sc[S_DECEL]
    i_roll = -1
    for i in range(n):
        if omega[i] == omega[i] and chi[CI_IN_CYCLE, i] == 0 and (i_roll < 0 or omega[i] > omega[i_roll]):
            i_roll = i
    if i_roll >= 0:
        a = _slope(e, time, omega[i_roll] * r, i_roll)
        if a == a:
            decel = a
    else:
        any_held = False
        best = 0.0
        for i in range(n):
            wd = e.wheel_decel[i]
            if omega[i] == omega[i] and chi[CI_HELD, i] >= e.ip[I_WINDOW_TICKS] and omega[i] > 0.0 \
                    and 0.0 < wd * r <= fp[F_DMAX] and wd <= chf[CF_HOLD_DECEL, i]:
                if not any_held or wd * r > best:
                    best = wd * r
                any_held = True
        if any_held:
            decel = best
    for i in range(n):
        if omega[i] != omega[i]:
            continue
        if chf[CF_PRESSURE, i] <= fp[F_RELEASE] * chf[CF_UNSTABLE, i]:
            chi[CI_RELEASED, i] = 1
        wd = e.wheel_decel[i]
        if not (chi[CI_DUMPED, i] != 0 and e.prev_decel[i] < 0.0 <= wd):
            continue
        v = (omega[i] + wd * T) * r
        released = chi[CI_RELEASED, i] != 0
        if released:
            t_prev, v_prev = chf[CF_TOP_T, i], chf[CF_TOP_V, i]
        else:
            t_prev, v_prev = chf[CF_ANY_T, i], chf[CF_ANY_V, i]
        if fp[F_MIN_SPAN] <= time - t_prev <= fp[F_TOP_WINDOW]:
            a = (v_prev - v) / (time - t_prev)
            decel = a if released else py_min(decel, a)
        chf[CF_ANY_T, i] = time
        chf[CF_ANY_V, i] = v
        if released:
            chf[CF_TOP_T, i] = time
            chf[CF_TOP_V, i] = v
            ramp = py_min(ramp, v - decel * T)
    vref = py_max(v_wheel, ramp)
    decel = py_min(decel, sc[S_DECEL] + fp[F_RISE] * T)
    sc[S_DECEL] = py_min(py_max(decel, 0.0), fp[F_DMAX])
    row = _ring_append(e.history, e.cnt, C_HIST_HEAD, C_HIST_LEN)
    e.history[row] = sc[S_DECEL]
    sc[S_VREF] = vref
    return vref


@njit
def _channel_commands(e: EcuState, time: float, out: np.ndarray) -> None:
    fp, ip, chi, chf = e.fp, e.ip, e.chi, e.chf
    vref = e.sc[S_VREF]
    above_cutout = vref == vref and vref > fp[F_MIN_SPEED]
    alpha_threshold = fp[F_K1] * py_max(e.sc[S_DECEL], 0.0) / fp[F_RADIUS] + fp[F_K2]
    for j in range(chi.shape[1]):
        i = j
        if e.wheel_failed[i]:
            chi[CI_FAILED, j] = 1
        if chi[CI_FAILED, j] != 0 or not above_cutout:
            chi[CI_IN_CYCLE, j] = 0
            chi[CI_DUMPED, j] = 0
            chi[CI_STEP_COUNT, j] = 0
            chf[CF_PRESSURE, j] = 1.0
            chf[CF_UNSTABLE, j] = 1.0
            chi[CI_LAST_CMD, j] = BUILD
            chi[CI_RELEASED, j] = 0
            chi[CI_HELD, j] = 0
            chi[CI_LAST_RAW, j] = BUILD
            e.abs_active[j] = 0
            out[j] = BUILD
            continue
        s = -e.slip[i]
        a = e.wheel_decel[i]
        alpha_high = a == a and a > alpha_threshold
        slip_high = s > e.dump[j]
        slip_optimum = e.hold[j] < s <= e.dump[j]
        raw = int(_TRUTH[4 * int(slip_high) + 2 * int(slip_optimum) + int(alpha_high)])
        if chi[CI_DUMPED, j] != 0 and a < 0.0 and (raw == DUMP or raw == BUILD):
            raw = HOLD
        if raw != BUILD:
            if raw != HOLD:
                if chi[CI_IN_CYCLE, j] == 0:
                    _forget_wheel(e, i)
                    chi[CI_IN_CYCLE, j] = 1
                if chi[CI_LAST_RAW, j] != DUMP and chi[CI_LAST_RAW, j] != FAULT:
                    chi[CI_DUMPS, j] += 1
                chi[CI_DUMPED, j] = 1
                chi[CI_STEP_COUNT, j] = 0
            chf[CF_LAST_MOD, j] = time
            cmd = raw
        elif chi[CI_IN_CYCLE, j] != 0 and time - chf[CF_LAST_MOD, j] > fp[F_CYCLE_EXIT]:
            chi[CI_IN_CYCLE, j] = 0
            chi[CI_DUMPED, j] = 0
            cmd = BUILD
        elif chi[CI_DUMPED, j] != 0:
            phase = chi[CI_STEP_COUNT, j] % (ip[I_BUILD_TICKS] + ip[I_HOLD_TICKS])
            chi[CI_STEP_COUNT, j] += 1
            cmd = BUILD if phase < ip[I_BUILD_TICKS] else HOLD
        else:
            cmd = BUILD
        chi[CI_LAST_RAW, j] = raw
        if cmd == BUILD:
            chf[CF_PRESSURE, j] += (1.0 - chf[CF_PRESSURE, j]) * e.fill[j]
        elif cmd != HOLD:
            if chi[CI_LAST_CMD, j] != DUMP and chi[CI_LAST_CMD, j] != FAULT:
                chf[CF_UNSTABLE, j] = chf[CF_PRESSURE, j]
                chi[CI_RELEASED, j] = 0
            chf[CF_PRESSURE, j] *= e.exhaust[j]
        chi[CI_HELD, j] = chi[CI_HELD, j] + 1 if cmd == HOLD else 0
        if chi[CI_HELD, j] == 1:
            chf[CF_HOLD_DECEL, j] = a
        chi[CI_LAST_CMD, j] = cmd
        e.abs_active[j] = chi[CI_IN_CYCLE, j] != 0
        out[j] = cmd


@njit
def ecu_due(fb: np.ndarray, time: float) -> bool:
    """Whether a control tick is due at ``time`` (s) for the ECU of float block ``fb``."""
    return time + 1e-9 >= fb[N_FP + S_NEXT_TICK]


@njit
def ecu_update(fb: np.ndarray, ib: np.ndarray, cb: np.ndarray, time: float, wheel_speed: np.ndarray,
               first: int) -> bool:
    """:meth:`AbsController.update` of the ECU of blocks ``fb, ib, cb`` with its sensed wheels
    ``wheel_speed[first:first + n]`` (rad/s, NaN = lost); True when it ticked (its commands may
    have changed)."""
    if not ecu_due(fb, time):
        return False
    e = ecu_views(fb, ib, cb)
    fp, sc = e.fp, e.sc
    sc[S_NEXT_TICK] += fp[F_PERIOD]
    if sc[S_NEXT_TICK] <= time:
        sc[S_NEXT_TICK] = (math.floor(time / fp[F_PERIOD]) + 1) * fp[F_PERIOD]
    e.cnt[C_TICKS] += 1
    if e.ip[I_OFF] != 0:
        return True
    omega = e.omega
    n = omega.shape[0]
    valid = 0
    for i in range(n):
        omega[i] = _check_sensor(e, i, float(wheel_speed[first + i]), time)
        if omega[i] == omega[i]:
            valid += 1
    if valid == 0:
        sc[S_VREF] = math.nan
        e.slip[:] = math.nan
    else:
        vref = _reference(e, time, omega)
        r = fp[F_RADIUS]
        for i in range(n):
            e.slip[i] = (omega[i] * r - vref) / vref if vref > 0 else 0.0
    new = e.new
    _channel_commands(e, time, new)
    lag = e.pending.shape[0]
    if lag > 0:
        h = e.cnt[C_PEND_HEAD]
        for j in range(new.shape[0]):
            out = e.pending[h, j]
            e.pending[h, j] = new[j]
            new[j] = out
        e.cnt[C_PEND_HEAD] = (h + 1) % lag
    e.commands[:] = new
    return True


@njit
def ecu_flags(ib: np.ndarray, cb: np.ndarray) -> tuple[bool, bool]:
    """(a channel has failed, a channel is in an ABS cycle) of the ECU of blocks ``ib``, ``cb``."""
    m = ib[Z_M]
    q = N_SIZES + N_IP + N_CNT + ib[Z_N] + CI_FAILED * m
    failed = False
    for j in range(m):
        if ib[q + j] != 0:
            failed = True
    active = False
    for j in range(m):
        if cb[m + j] != 0:
            active = True
    return failed, active


class CompiledAbsController(AbsEcuBase):
    """:class:`~sim_nodes.brakes.abs_controller.AbsController` with its tick compiled: the same
    constructor, :meth:`update`, :meth:`due`, :meth:`reset` and readable state (``commands``,
    ``abs_active``, ``slip``, ``wheel_decel``, ``reference_speed``, ``reference_decel``, ``ticks``,
    ``faults``, ``channel_failed``, ``dump_counts``). :attr:`blocks` are what compiled callers pass
    to :func:`ecu_update`, :attr:`state` their named views."""

    def __init__(self, params: AbsParams, rolling_radius: float, mode: str = 'on') -> None:
        super().__init__(params, rolling_radius, mode)
        n, m = self.n_sensed, self.n_channels
        k = ecu_constants(params, mode)
        T = params.control_period
        window_ticks = k.window_ticks
        p = params
        fp = np.array([T, self.radius, max(2 * T, 0.05), p.ref_decel_window, p.ref_decel_offset,
                       p.ref_decel_offset_idle, p.ref_decel_min, p.ref_decel_max, p.ref_decel_rise, p.ref_release,
                       p.ref_top_window, p.sensor_max_speed, p.sensor_max_rate, p.accel_k1, p.accel_k2,
                       p.cycle_exit, p.min_speed])
        ip = np.array([window_ticks, k.build_ticks, k.hold_ticks, int(mode == 'off')], dtype=np.int64)
        lag = p.computation_lag_periods
        sizes = (n, m, window_ticks + 2, window_ticks + 1, lag)
        nf, ni, nc = block_sizes(*sizes)
        #: The ECU's float, integer and int8 blocks: what compiled callers pass (:func:`ecu_update`).
        self.blocks = (np.zeros(nf), np.zeros(ni, dtype=np.int64), np.zeros(nc, dtype=np.int8))
        self.blocks[1][:N_SIZES] = sizes
        e = self.state = ecu_views(*self.blocks)
        e.fp[:] = fp
        e.ip[:] = ip
        e.hold[:], e.dump[:], e.fill[:], e.exhaust[:] = k.hold, k.dump, k.fill, k.exhaust
        e.fault_slot[:] = [p.sensor_spn.index(spn) for spn in p.sensor_spn]
        self.reset()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state['state']              # views: a copy views its own blocks
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.state = ecu_views(*self.blocks)

    def reset(self) -> None:
        """Power-on state: no reference speed yet, every channel building, faults cleared."""
        e = self.state
        e.sc[:] = (math.nan, 0.0, 0.0)
        e.cnt[:] = 0
        e.cnt[C_HIST_LEN] = 1
        e.history[0] = 0.0
        e.commands.fill(BUILD)
        e.abs_active.fill(0)
        for a in (e.slip, e.wheel_decel, e.prev_speed, e.prev_decel):
            a.fill(math.nan)
        e.wheel_failed.fill(0)
        e.chf[:] = np.array([-math.inf, math.nan, 1.0, 1.0, -math.inf, math.nan, -math.inf, math.nan])[:, None]
        e.chi[:] = np.array([0, 0, 0, 0, 0, BUILD, BUILD, 0, 0])[:, None]
        e.pending.fill(BUILD)
        e.fault_i.fill(0)
        e.fault_t.fill(math.nan)

    # ---- readable state
    @property
    def commands(self) -> np.ndarray:
        return self.state.commands

    @property
    def abs_active(self) -> np.ndarray:
        """(m,) channels inside an ABS cycle (a view of the state)."""
        return self.state.abs_active.view(np.bool_)

    @property
    def slip(self) -> np.ndarray:
        return self.state.slip

    @property
    def wheel_decel(self) -> np.ndarray:
        return self.state.wheel_decel

    @property
    def reference_speed(self) -> float:
        return float(self.state.sc[S_VREF])

    @property
    def reference_decel(self) -> float:
        return float(self.state.sc[S_DECEL])

    @property
    def ticks(self) -> int:
        return int(self.state.cnt[C_TICKS])

    @property
    def faults(self) -> list[FaultRecord]:
        """Every fault seen since reset (active and previously active), in the order they arose."""
        e, p = self.state, self.params
        found = []
        for slot, c in zip(*np.nonzero(e.fault_i[:, :, FI_EXISTS])):
            fi, ft = e.fault_i[slot, c], e.fault_t[slot, c]
            fmi = CONDITION_FMI[c]
            wheel = WHEEL_NAMES[p.topology.sensed_hubs[int(fi[FI_WHEEL])]]
            found.append((int(fi[FI_ORDER]), FaultRecord(
                spn=p.sensor_spn[slot], fmi=fmi, source_address=p.source_address,
                description=f'{p.name} ABS: wheel speed sensor {wheel}: {FMI_TEXT.get(fmi, "")}',
                occurrence_count=int(fi[FI_COUNT]), active=bool(fi[FI_ACTIVE]),
                first_time=float(ft[0]), last_time=float(ft[1]))))
        return [rec for _, rec in sorted(found, key=lambda item: item[0])]

    @property
    def active_faults(self) -> list[FaultRecord]:
        return [f for f in self.faults if f.active]

    @property
    def channel_failed(self) -> np.ndarray:
        """Channels in the safe state (no modulation, driver pressure passes)."""
        return self.state.chi[CI_FAILED] != 0

    @property
    def dump_counts(self) -> np.ndarray:
        """Number of dump onsets per channel since reset."""
        return self.state.chi[CI_DUMPS].copy()

    def flags(self) -> tuple[bool, bool]:
        """(a channel has failed, a channel is in an ABS cycle): ``channel_failed.any()``,
        ``abs_active.any()``."""
        return ecu_flags(self.blocks[1], self.blocks[2])

    # ---- control
    def due(self, time: float) -> bool:
        """Whether a control tick is due at simulation ``time`` (s)."""
        return time + 1e-9 >= self.state.sc[S_NEXT_TICK]

    def update(self, time: float, wheel_speed) -> np.ndarray:
        """:meth:`AbsController.update`: the commands in force after presenting ``wheel_speed``
        (sensed wheels in topology order, rad/s) at ``time`` (s); the controller's own array."""
        ecu_update(*self.blocks, float(time), np.asarray(wheel_speed, dtype=np.float64), 0)
        return self.state.commands
