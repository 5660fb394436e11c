"""Benchmark: sensor message → ``/jackknife/warning`` latency of the ``ekf_observer`` node at 100 Hz.

The observer steps on every IMU message (``trigger: imu``) with the IMU header stamp as frame time,
and stamps its warning with that frame time. So a test node that stamps each IMU message with the
system clock just before publishing it, and reads the clock again when the warning for that stamp
arrives, measures the whole path: publish → DDS → observer callback (input parsing, observer step,
hitch + warning messages) → DDS → subscriber callback.

Phases, each ``--duration`` s of 100 Hz sensor sets (steering, wheel speeds, then IMU), measured in
this run (the first ``--warmup`` s of each are not counted):

* **baseline**: one DDS hop in-process, IMU publish → IMU receive, no observer (what the graph
  costs without any work);
* **in-process**: publisher, ``EkfObserverNode`` and subscriber in one process on one
  SingleThreadedExecutor; CPU is the whole process's (publisher and subscriber included);
* **cross-process**: the observer as its own process (``.venv/bin/ekf_observer --ros-args -p
  trigger:=imu``), publisher and subscriber here; CPU is the observer process's own
  (``/proc/<pid>/stat`` utime + stime; psutil is not installed).

Also the core alone (``HitchObserver.step`` via :func:`_timing.time_call` on the same frames).
Drops: IMU messages published (after warm-up) whose warning never arrived. Inputs: the synthetic
truth of ``sine_2deg_60kph`` (0.5 Hz steering sine at 60 km/h, sensor noise), the periodic part
(4–12 s, four whole periods) looped, re-stamped with the wall clock.

Run it without ``ROS_PYTHON_CHECK_FIELDS`` (a test-time check of every message field) for the
numbers a deployment sees; the header line says whether it was set (it reaches the observer
process too). Issue 6 targets: in-process p99 ≤ 2 ms, observer CPU ≤ 10 % of a core, zero drops. The numbers are
printed against them, never asserted. Usage: ``bench_observer_latency.py [--duration 600]``.
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table, time_call  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
OBSERVER_EXE = REPO / '.venv' / 'bin' / 'ekf_observer'
RATE = 100.0                      # Hz, sensor sets per second
_NS = 1_000_000_000
_CLK_TCK = os.sysconf('SC_CLK_TCK')


# ------------------------------------------------------------------------------------- inputs --
def sensor_frames():
    """Periodic 100 Hz sensor frames of the sine manoeuvre (frame times relative to the loop)."""
    from jackknife_ros.evaluation import scoring as ev
    from jackknife_ros.vehicle.params import load_vehicle
    veh = load_vehicle('half_gvw')
    run = ev.simulate_truth(ev.scenario_library(veh)['sine_2deg_60kph'], veh)
    frames = [f for f in ev.make_frames(run) if 4.0 <= f.t < 12.0 - 1e-9]
    return veh, frames


def _stamped(frame, t: float):
    """The frame re-timed to ``t`` (s, system clock): every sensor measured now."""
    return replace(frame, t=t, imu_stamp=t, steering_stamp=t, wheel_speed_stamp=t)


# ------------------------------------------------------------------------------- measurement --
class Stats:
    """Latencies (µs) and counts of one phase."""

    def __init__(self) -> None:
        self.sent: dict[int, int] = {}        # stamp ns // 10 µs → stamp ns (counted messages)
        self.latency_us: list[float] = []
        self.received: set[int] = set()

    def receive(self, stamp_ns: int, now_ns: int) -> None:
        # The observer's frame time is a float (s since the epoch: ~240 ns resolution), so the
        # warning stamp can be a few hundred ns off the IMU stamp: match the nearest sent stamp
        # within 5 µs (sends are 10 ms apart), looking in the neighbouring 10 µs buckets too.
        b = stamp_ns // 10_000
        for key in (b, b - 1, b + 1):
            sent = self.sent.get(key)
            if sent is not None and abs(sent - stamp_ns) < 5_000:
                if key not in self.received:
                    self.received.add(key)
                    self.latency_us.append((now_ns - sent) / 1000.0)
                return

    def row(self) -> dict[str, float]:
        s = sorted(self.latency_us) or [float('nan')]
        return {'median_us': statistics.median(s), 'p99_us': s[min(len(s) - 1, int(0.99 * len(s)))],
                'mean_us': statistics.fmean(s), 'max_us': s[-1]}

    @property
    def dropped(self) -> int:
        return len(self.sent) - len(self.received)


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, s (fields 14 and 15 of /proc/<pid>/stat)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


class Harness:
    """A node publishing the sensor sets at 100 Hz from a timer and timing what comes back."""

    def __init__(self, ctx, frames, *, observe: bool, warmup: float, duration: float) -> None:
        from rclpy.node import Node

        from jackknife_ros import ros_messages as rm
        self.rm = rm
        self.node = Node('latency_bench', context=ctx)
        n = self.node
        self.imu = n.create_publisher(rm.Imu, rm.IMU_TOPIC, rm.SENSOR_QOS)
        self.steer = n.create_publisher(rm.JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS)
        self.wheels = n.create_publisher(rm.JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS)
        self.stats = Stats()
        if observe:
            n.create_subscription(rm.DiagnosticArray, rm.WARNING_TOPIC, self._on_stamped, rm.WARNING_QOS)
        else:
            n.create_subscription(rm.Imu, rm.IMU_TOPIC, self._on_stamped, rm.SENSOR_QOS)
        self.frames = frames
        self.k = 0
        self.warmup, self.duration = warmup, duration
        self.t_start = None
        self.published = 0
        self.timer = None
        self.observe = observe

    def ready(self) -> bool:
        if self.observe:
            return (all(p.get_subscription_count() > 0 for p in (self.imu, self.steer, self.wheels))
                    and self.node.count_publishers(self.rm.WARNING_TOPIC) > 0)
        return self.imu.get_subscription_count() > 0

    def start(self) -> None:
        self.t_start = time.monotonic()
        self.timer = self.node.create_timer(1.0 / RATE, self._tick)

    def done(self) -> bool:
        return self.t_start is not None and time.monotonic() - self.t_start >= self.warmup + self.duration

    def _tick(self) -> None:
        if self.done():
            self.timer.cancel()
            return
        rm = self.rm
        fr = self.frames[self.k % len(self.frames)]
        self.k += 1
        now_ns = time.time_ns()
        f = _stamped(fr, now_ns / _NS)
        imu, steer, wheels = rm.frame_messages(f)
        # The exact publish instant goes into the IMU stamp (the frame time the observer uses).
        imu.header.stamp.sec, imu.header.stamp.nanosec = divmod(time.time_ns(), _NS)
        stamp_ns = imu.header.stamp.sec * _NS + imu.header.stamp.nanosec
        steer.header.stamp = wheels.header.stamp = imu.header.stamp
        if time.monotonic() - self.t_start >= self.warmup:
            self.stats.sent[stamp_ns // 10_000] = stamp_ns
        self.steer.publish(steer)
        self.wheels.publish(wheels)
        self.imu.publish(imu)
        self.published += 1

    def _on_stamped(self, msg) -> None:
        now = time.time_ns()
        st = msg.header.stamp
        self.stats.receive(st.sec * _NS + st.nanosec, now)


def run_phase(frames, veh, *, mode: str, duration: float, warmup: float, domain: int,
              observer_params: dict[str, str] | None = None) -> dict:
    """One phase (``baseline`` / ``in_process`` / ``cross_process``); returns stats and CPU.

    ``observer_params``: extra observer parameters (name → value as text, YAML-typed as on the
    command line), e.g. ``{'rate': '10.0'}`` for a slower stale-input watchdog timer.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []
    proc = None
    try:
        observe = mode != 'baseline'
        h = Harness(ctx, frames, observe=observe, warmup=warmup, duration=duration)
        nodes.append(h.node)
        obs = None
        if mode == 'in_process':
            import yaml

            from jackknife_ros.nodes.ekf_observer import EkfObserverNode
            extra = [Parameter(k, value=yaml.safe_load(v)) for k, v in (observer_params or {}).items()]
            obs = EkfObserverNode(context=ctx, parameter_overrides=[
                Parameter('trigger', value='imu'), Parameter('vehicle', value=veh.name), *extra])
            nodes.insert(0, obs)
        elif mode == 'cross_process':
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                       ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
            proc = subprocess.Popen([str(OBSERVER_EXE), '--ros-args', '-p', 'trigger:=imu',
                                     '-p', f'vehicle:={veh.name}',
                                     *[a for k, v in (observer_params or {}).items()
                                       for a in ('-p', f'{k}:={v}')]], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for n in nodes:
            ex.add_node(n)
        # CPU over the counted window only: sample at the end of warm-up and at the end.
        marks: list[tuple[float, float]] = []

        def sample() -> tuple[float, float]:
            c = _cpu_s(proc.pid) if proc is not None else time.process_time()
            return time.monotonic(), c
        end = time.monotonic() + 15.0
        while not h.ready():
            if time.monotonic() > end or (proc is not None and proc.poll() is not None):
                raise RuntimeError(f'{mode}: discovery timed out' +
                                   (f'; observer: {proc.stderr.read()[-2000:]}' if proc and proc.poll() is not None else ''))
            ex.spin_once(timeout_sec=0.05)
        h.start()
        while not h.done():
            ex.spin_once(timeout_sec=0.05)
            if not marks and time.monotonic() - h.t_start >= warmup:
                marks.append(sample())
        marks.append(sample())
        stop = time.monotonic() + 1.0
        while time.monotonic() < stop:
            ex.spin_once(timeout_sec=0.02)
        (w0, c0), (w1, c1) = marks[0], marks[-1]
        cpu = {'cpu_percent': 100.0 * (c1 - c0) / (w1 - w0) if w1 > w0 else float('nan'),
               'cpu_of': 'observer process' if proc is not None else 'whole bench process'}
        res = {'mode': mode, **h.stats.row(), 'sent': len(h.stats.sent),
               'received': len(h.stats.received), 'dropped': h.stats.dropped, **cpu}
        if obs is not None:
            res['observer_counts'] = dict(obs.counts)
            res['observer_steps'] = obs.steps
        lost = sorted(set(h.stats.sent) - h.stats.received)
        order = {k: i for i, k in enumerate(sorted(h.stats.sent))}
        res['dropped_at'] = [order[k] for k in lost][:20]
        return res
    finally:
        if proc is not None:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            res_rc = proc.returncode
            if res_rc not in (0, None):
                print(f'observer process exited {res_rc}', file=sys.stderr)
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
        rclpy.shutdown(context=ctx)


def core_step(veh, frames) -> dict[str, float]:
    """``HitchObserver.step`` alone on the same frames (µs)."""
    from jackknife_ros.observer.config import load_observer_config
    from jackknife_ros.observer.ekf import HitchObserver
    obs = HitchObserver(veh, load_observer_config('observer'))
    state = {'k': 0}

    def step() -> None:
        k = state['k']
        state['k'] = k + 1
        obs.step(_stamped(frames[k % len(frames)], k / RATE))
    return time_call(step, repeat=3000, warmup=300)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=600.0,
                    help='counted s per phase (in-process and cross-process); default 600')
    ap.add_argument('--baseline-duration', type=float, default=None,
                    help='counted s of the DDS-hop baseline; default min(duration, 30)')
    ap.add_argument('--warmup', type=float, default=2.0, help='s not counted at the start of a phase')
    ap.add_argument('--observer-param', action='append', default=[], metavar='NAME:=VALUE',
                    help='extra ekf_observer parameter for both observer phases (repeatable)')
    args = ap.parse_args(argv)
    extra: dict[str, str] = {}
    for item in args.observer_param:
        name, sep, value = item.partition(':=')
        if not sep or not name:
            ap.error(f'--observer-param wants NAME:=VALUE, got {item!r}')
        extra[name] = value
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    # Fast DDS also allows 215..232 on Linux; the tests use 1..100.
    domain = 215 + os.getpid() % 18
    veh, frames = sensor_frames()
    print(f'{len(frames)} frames looped at {RATE:g} Hz; {args.duration:g} s per phase '
          f'(+{args.warmup:g} s warm-up); ROS_PYTHON_CHECK_FIELDS='
          f'{os.environ.get("ROS_PYTHON_CHECK_FIELDS", "unset")} (field checks cost CPU; unset in '
          f'production); observer parameters: trigger=imu {extra or ""}', flush=True)
    core = core_step(veh, frames)
    base_d = args.baseline_duration if args.baseline_duration is not None else min(args.duration, 30.0)
    phases = [run_phase(frames, veh, mode='baseline', duration=base_d, warmup=args.warmup, domain=domain)]
    for mode in ('in_process', 'cross_process'):
        phases.append(run_phase(frames, veh, mode=mode, duration=args.duration, warmup=args.warmup,
                                domain=domain, observer_params=extra))
        print(f'  {mode} done', flush=True)
    names = {'baseline': 'DDS hop imu->sub, in-process (baseline)',
             'in_process': 'imu->warning, in-process',
             'cross_process': 'imu->warning, cross-process'}
    rows = [(names[p['mode']], p) for p in phases] + [('HitchObserver.step (core, time_call)', core)]
    print()
    print_table(rows, baseline=names['baseline'])
    print()
    print(f'{"phase":30s} {"max µs":>9s} {"sent":>7s} {"recv":>7s} {"dropped":>8s} {"CPU %":>7s}  CPU of')
    for p in phases:
        print(f'{names[p["mode"]][:30]:30s} {p["max_us"]:9.0f} {p["sent"]:7d} {p["received"]:7d} '
              f'{p["dropped"]:8d} {p["cpu_percent"]:7.1f}  {p["cpu_of"]}')
    inp = next(p for p in phases if p['mode'] == 'in_process')
    cross = next(p for p in phases if p['mode'] == 'cross_process')
    print()
    print('targets (issue 6), not asserted:')
    print(f'  in-process p99 ≤ 2 ms: {inp["p99_us"] / 1000:.3f} ms '
          f'({"met" if inp["p99_us"] <= 2000 else "NOT met"})')
    print(f'  observer CPU ≤ 10 % of a core: {cross["cpu_percent"]:.1f} % (observer process) '
          f'({"met" if cross["cpu_percent"] <= 10 else "NOT met"})')
    drops = inp['dropped'] + cross['dropped']
    print(f'  zero drops: in-process {inp["dropped"]}, cross-process {cross["dropped"]} '
          f'({"met" if drops == 0 else "NOT met"})')
    for p in phases:
        if p['dropped']:
            print(f'  {p["mode"]}: dropped sensor sets #{p["dropped_at"]} of {p["sent"]}')
    print(f'  in-process observer: {inp.get("observer_steps")} steps (of {inp["sent"]} counted sets '
          f'+ warm-up), counts {inp.get("observer_counts")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
