"""The simulator node graph against the wall clock: lockstep speed, realtime deadlines, latencies, CPU.

Phases (each printed with the baseline measured in the same run):

* **in-process simulator** (baseline): :func:`sim_nodes.simulation.simulate` of each scenario;
* **lockstep, one process**: :func:`sim_nodes.graph.run_graph` (plant, brake, observer, python-can
  ``virtual``) — real-time factor (simulated s / wall s) and its ratio to the simulator's;
  sensor → warning latency (the plant's ``/vehicle/imu`` publish → the ``/jackknife/warning``
  of that stamp arriving);
* **lockstep, three processes**: ``truck_plant``, ``brake_controller`` and ``ekf_observer`` as
  their installed console scripts over ``udp_multicast`` — real-time factor;
* **realtime, three processes**: the same for ``--duration`` s at 100 Hz — periods answered in
  time (after the first answer), deadline misses, late answers, stale periods, period jitter
  (how late each slot's tick came), answer latency, IMU → warning as seen by a subscriber in
  this process, CPU of each process (% of one core over the run);
* **one DDS hop** (baseline for the latencies): IMU publish → receive in one process, 100 Hz
  (``bench_observer_latency.run_phase('baseline')``).

``--executors`` also publishes bursts of three messages (back to back, at 500 Hz and at 100 Hz)
from a timer to a subscriber node in one process and counts what arrives under rclpy's
``SingleThreadedExecutor`` and ``EventsExecutor``: back to back, the latter runs the timer ahead
of the waiting subscriptions, which drop beyond their KEEP_LAST depth (the other reasons the nodes
do not use it: :func:`jackknife_ros.nodes.plumbing.run`).

``--hog`` runs the realtime phase a second time with a busy loop pinned to CPU 1
(``os.sched_setaffinity``): the issue's "2-core machine with a CPU hog on one core". ``--json``
prints one object. Timings depend on the machine and its load (printed); no test reads them.

    .venv/bin/python bench/bench_graph.py [--duration 10] [--hog] [--json]
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

REPO = Path(__file__).resolve().parent.parent
BIN = REPO / '.venv' / 'bin'
SCENARIOS = ('bit-empty-mu030-tractoroff-drum-half', 'bit-half-mu055-abson-drum-full')
_CLK_TCK = os.sysconf('SC_CLK_TCK')


def _hog() -> None:
    try:
        os.sched_setaffinity(0, {1})
    except (AttributeError, OSError):
        pass
    while True:
        pass


def _cpu_s(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def _q(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))] if s else math.nan


# ------------------------------------------------------------------------------ in-process --
def simulator_rtf(name: str) -> float:
    from dataclasses import replace

    from sim_nodes.scenarios import get_scenario
    from sim_nodes.simulation import simulate
    sc = get_scenario(name)
    simulate(replace(sc, duration=0.5), record_frames=False)
    t0 = time.perf_counter()
    res = simulate(sc)
    return res.summary['duration_s'] / (time.perf_counter() - t0)


def lockstep_in_process(name: str, domain: int) -> dict[str, Any]:
    """run_graph with the observer; IMU publish → warning arrival per stamp."""
    from sim_nodes.graph import run_graph
    from sim_nodes.nodes import truck_plant

    published: dict[int, float] = {}
    original = truck_plant.TruckPlantNode._begin

    def begin(self) -> list:
        pub = self.imu_pub.publish
        if not hasattr(pub, 'timed'):
            def timed(msg, _pub=pub) -> None:
                _pub(msg)
                published[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = time.monotonic()
            timed.timed = True
            self.imu_pub.publish = timed
        return original(self)
    arrived: dict[int, float] = {}
    truck_plant.TruckPlantNode._begin = begin
    from jackknife_ros import ros_messages as rm
    parse = rm.parse_warning

    def parse_timed(msg):
        arrived.setdefault(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, time.monotonic())
        return parse(msg)
    rm.parse_warning = parse_timed
    try:
        c0 = os.times()
        res = run_graph(name, observer=True, domain_id=domain)
        c1 = os.times()
    finally:
        truck_plant.TruckPlantNode._begin = original
        rm.parse_warning = parse
    lat = [arrived[k] - published[k] for k in arrived if k in published]
    sim = res.summary['duration_s']
    # From the plant's first period to its end (node start-up and kernel loading not counted).
    return {'rtf': res.summary['timing']['real_time_factor'], 'wall_s': res.wall_time, 'sim_s': sim,
            'latency_p50_ms': _q(lat, 0.5) * 1e3, 'latency_p99_ms': _q(lat, 0.99) * 1e3,
            'cpu_percent': 100 * (c1.user + c1.system - c0.user - c0.system) / res.wall_time}


# ---------------------------------------------------------------------------- cross-process --
def _start(exe: str, params: dict[str, Any], env: dict[str, str]) -> subprocess.Popen:
    # Strings quoted: ``-p x:=on`` is YAML for the boolean true.
    args = [str(BIN / exe), '--ros-args'] + [a for k, v in params.items() for a in (
        '-p', f"{k}:='{v}'" if isinstance(v, str) else f'{k}:={str(v).lower() if isinstance(v, bool) else v}')]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


def cross_process(name: str, mode: str, duration: float, domain: int) -> dict[str, Any]:
    """truck_plant, brake_controller, ekf_observer as processes over udp_multicast."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from jackknife_ros import ros_messages as rm
    from sim_nodes.scenarios import get_scenario

    sc = get_scenario(name)
    port = random.randrange(49000, 54000)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
    can = {'can_interface': 'udp_multicast', 'can_port': port}
    brake = _start('brake_controller', {**can, 'brakes': sc.brakes, 'tractor_abs': sc.tractor_abs,
                                        'trailer_abs': sc.trailer_abs, 'vehicle': sc.vehicle}, env)
    observer = _start('ekf_observer', {'vehicle': sc.vehicle, 'trigger': 'imu', 'use_sim_time': True}, env)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('graph_bench', context=ctx)
    imu_at: dict[int, float] = {}
    warn_at: dict[int, float] = {}

    def stamp(msg) -> int:
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    node.create_subscription(rm.Imu, rm.IMU_TOPIC, lambda m: imu_at.setdefault(stamp(m), time.monotonic()),
                             rm.SENSOR_QOS)
    node.create_subscription(rm.DiagnosticArray, rm.WARNING_TOPIC,
                             lambda m: warn_at.setdefault(stamp(m), time.monotonic()), rm.WARNING_QOS)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    plant = None
    try:
        # Both nodes up (kernels loaded, bus open, discovery done) before the plant starts.
        end = time.monotonic() + 120
        while node.count_publishers(rm.WARNING_TOPIC) == 0 or node.count_publishers(rm.DIAGNOSTICS_TOPIC) < 2:
            if time.monotonic() > end or brake.poll() is not None or observer.poll() is not None:
                raise RuntimeError('brake or observer process did not come up: ' + ' | '.join(
                    _stop(p)[-1500:] for p in (brake, observer)))
            ex.spin_once(timeout_sec=0.1)
        params = {**can, 'scenario': name, 'timing_mode': mode, 'exit_on_finish': True, 'start_delay': 1.0}
        if mode == 'realtime':
            params['duration'] = duration
        plant = _start('truck_plant', params, env)
        marks = {}
        t0 = time.monotonic()
        while plant.poll() is None and time.monotonic() - t0 < 600:
            ex.spin_once(timeout_sec=0.05)
            if not marks and imu_at:                 # the plant's first period
                marks = {'t': time.monotonic(), **{n: _cpu_s(p.pid) for n, p in
                                                   (('brake', brake), ('observer', observer))}}
        cpu_end = {n: _cpu_s(p.pid) for n, p in (('brake', brake), ('observer', observer))}
        t1 = time.monotonic()
        for _ in range(20):
            ex.spin_once(timeout_sec=0.02)
        out = _stop(plant)
    finally:
        for p in (plant, brake, observer):
            if p is not None:
                _stop(p)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    line = next((ln for ln in out.splitlines() if 'scenario finished: ' in ln), None)
    if line is None:
        raise RuntimeError(f'plant did not finish: {out[-2000:]}')
    summary = json.loads(line.split('scenario finished: ', 1)[1])
    lat = [warn_at[k] - imu_at[k] for k in warn_at if k in imu_at]
    span = t1 - marks['t'] if marks else math.nan
    timing = summary['timing']
    res = {'sim_s': summary['duration_s'], 'summary_can': summary['can'], 'rtf': timing['real_time_factor'],
           'imu_to_warning_p50_ms': _q(lat, 0.5) * 1e3, 'imu_to_warning_p99_ms': _q(lat, 0.99) * 1e3,
           'cpu_percent': {'plant': 100 * timing['process_cpu_s'] / timing['wall_time_s'],
                           **{n: 100 * (cpu_end[n] - marks[n]) / span for n in ('brake', 'observer')}}}
    return res


def realtime_figures(can: dict[str, Any]) -> dict[str, Any]:
    link = can['brake_link']
    answers = link['answers']
    counted = link['periods'] - can['before_first_answer']
    rt = can.get('realtime', {})
    return {'periods': link['periods'], 'answered_in_time': answers.get('complete', 0),
            'answered_fraction': answers.get('complete', 0) / max(counted - 1, 1),
            'deadline_misses': can['deadline_misses'], 'late_answers': answers.get('late', 0),
            'stale_periods': can['stale_periods'], 'overruns': can['overruns'],
            'before_first_answer': can['before_first_answer'],
            'jitter_p50_ms': rt.get('slot_lateness_p50_ms'), 'jitter_p99_ms': rt.get('slot_lateness_p99_ms'),
            'answer_latency_p50_ms': rt.get('answer_latency_p50_ms'),
            'answer_latency_p99_ms': rt.get('answer_latency_p99_ms')}


def executor_delivery(events: bool, period: float, n: int, domain: int) -> dict[str, Any]:
    """Bursts of one Imu + two JointState from a timer every ``period`` s (0 = back to back) to a
    subscriber node; how many of the ``n`` per topic arrive."""
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    from jackknife_ros import ros_messages as rm
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    src, dst = Node('burst_src', context=ctx), Node('burst_dst', context=ctx)
    topics = (('/bench/a', rm.Imu), ('/bench/b', rm.JointState), ('/bench/c', rm.JointState))
    pubs = [src.create_publisher(ty, t, rm.SENSOR_QOS) for t, ty in topics]
    got = {t: 0 for t, _ in topics}
    for t, ty in topics:
        dst.create_subscription(ty, t, lambda _m, t=t: got.__setitem__(t, got[t] + 1), rm.SENSOR_QOS)
    sent = [0]

    def burst() -> None:
        timer.cancel()
        for p in pubs:
            p.publish(p.msg_type())
        sent[0] += 1
        if sent[0] < n:
            timer.reset()
    timer = src.create_timer(period, burst, clock=Clock(clock_type=ClockType.STEADY_TIME))
    timer.cancel()
    ex = EventsExecutor(context=ctx) if events else SingleThreadedExecutor(context=ctx)
    try:
        ex.add_node(dst)
        ex.add_node(src)
        end = time.monotonic() + 1.0
        while time.monotonic() < end and not all(p.get_subscription_count() for p in pubs):
            ex.spin_once(timeout_sec=0.05)
        timer.reset()
        end = time.monotonic() + n * period + 5.0
        while time.monotonic() < end and (sent[0] < n or min(got.values()) < n):
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
        src.destroy_node()
        dst.destroy_node()
        rclpy.shutdown(context=ctx)
    return {'sent': sent[0], 'delivered_min': min(got.values())}


def dds_hop(domain: int) -> dict[str, float]:
    from bench_observer_latency import run_phase, sensor_frames
    veh, frames = sensor_frames()
    r = run_phase(frames, veh, mode='baseline', duration=10.0, warmup=1.0, domain=domain)
    return {'p50_ms': r['median_us'] / 1e3, 'p99_ms': r['p99_us'] / 1e3}


# -------------------------------------------------------------------------------------- main --
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=10.0, help='realtime run, simulated s (default 10)')
    ap.add_argument('--scenarios', nargs='+', default=list(SCENARIOS), help='lockstep scenarios (the demo\'s)')
    ap.add_argument('--hog', action='store_true', help='realtime again with a busy loop pinned to CPU 1')
    ap.add_argument('--executors', action='store_true', help='burst delivery, SingleThreaded vs Events executor')
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    args = ap.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    domain = random.Random(os.getpid() ^ time.monotonic_ns()).randrange(215, 233)
    load0 = os.getloadavg()[0]
    sim = {n: simulator_rtf(n) for n in args.scenarios}
    inproc = {n: lockstep_in_process(n, domain) for n in args.scenarios}
    cross_lock = {n: cross_process(n, 'lockstep', 0.0, domain) for n in args.scenarios}
    rt_name = args.scenarios[-1]
    cross_rt = cross_process(rt_name, 'realtime', args.duration, domain)
    hop = dds_hop(domain)
    hogged = None
    if args.hog:
        hog = multiprocessing.Process(target=_hog, daemon=True)
        hog.start()
        try:
            hogged = cross_process(rt_name, 'realtime', args.duration, domain)
        finally:
            hog.terminate()
            hog.join()
    rt = realtime_figures(cross_rt['summary_can'])
    out: dict[str, Any] = {
        'machine': {'cpus': os.cpu_count(), 'load_average_start': load0, 'load_average_end': os.getloadavg()[0]},
        'simulate_real_time_factor': sim,
        'lockstep_in_process_real_time_factor': min(r['rtf'] for r in inproc.values()),
        'lockstep_in_process_vs_simulate': min(inproc[n]['rtf'] / sim[n] for n in sim),
        'lockstep_in_process': inproc,
        'lockstep_cross_process_real_time_factor': min(r['rtf'] for r in cross_lock.values()),
        'lockstep_cross_process_vs_simulate': min(cross_lock[n]['rtf'] / sim[n] for n in sim),
        'sensor_to_warning_in_process_p99_ms': max(r['latency_p99_ms'] for r in inproc.values()),
        'sensor_to_warning_in_process_p50_ms': max(r['latency_p50_ms'] for r in inproc.values()),
        'imu_to_warning_cross_process_p50_ms': cross_rt['imu_to_warning_p50_ms'],
        'imu_to_warning_cross_process_p99_ms': cross_rt['imu_to_warning_p99_ms'],
        'dds_hop_p50_ms': hop['p50_ms'], 'dds_hop_p99_ms': hop['p99_ms'],
        'realtime_scenario': rt_name, 'realtime_duration_s': args.duration,
        **{f'realtime_{k}': v for k, v in rt.items()},
        'realtime_periods_answered_fraction': rt['answered_fraction'],
        'realtime_cpu_percent': cross_rt['cpu_percent'],
        'lockstep_cross_process_cpu_percent': {n: r['cpu_percent'] for n, r in cross_lock.items()},
    }
    if args.executors:
        out['executor_delivery'] = {
            f'{"events" if ev else "single_threaded"}_{label}': executor_delivery(ev, period, 300, domain)
            for ev in (False, True) for label, period in (('back_to_back', 0.0), ('500hz', 0.002), ('100hz', 0.01))}
    if hogged is not None:
        out.update({f'realtime_hog_{k}': v for k, v in realtime_figures(hogged['summary_can']).items()})
        out['realtime_hog_cpu_percent'] = hogged['cpu_percent']
    if args.json:
        print(json.dumps(out, default=float))
        return 0
    m = out['machine']
    print(f"{m['cpus']} CPUs, load average {m['load_average_start']:.1f} -> {m['load_average_end']:.1f}")
    print(f'\n{"lockstep real-time factor":40s} {"simulate":>9s} {"1 process":>10s} {"3 processes":>12s}')
    for n in args.scenarios:
        print(f'{n:40s} {sim[n]:9.1f} {inproc[n]["rtf"]:10.2f} {cross_lock[n]["rtf"]:12.2f}')
    print('lockstep, 3 processes, CPU % of a core: ' + '; '.join(
        f'{n}: ' + ', '.join(f'{k} {v:.0f}' for k, v in r.items()) for n, r in out['lockstep_cross_process_cpu_percent'].items()))
    print(f'\nrealtime, three processes, {args.duration:g} s of {rt_name}:')
    for k, v in rt.items():
        print(f'  {k:24s} {v:.3f}' if isinstance(v, float) else f'  {k:24s} {v}')
    print(f"  CPU % of a core          {cross_rt['cpu_percent']}")
    if hogged is not None:
        print('realtime again, a busy loop pinned to CPU 1:')
        for k, v in realtime_figures(hogged['summary_can']).items():
            print(f'  {k:24s} {v:.3f}' if isinstance(v, float) else f'  {k:24s} {v}')
        print(f"  CPU % of a core          {hogged['cpu_percent']}")
    print(f"\nsensor -> warning in one process, lockstep (paced by the graph): p50 {out['sensor_to_warning_in_process_p50_ms']:.2f} ms, "
          f"p99 {out['sensor_to_warning_in_process_p99_ms']:.2f} ms")
    print(f"IMU -> warning seen from a third process: p50 {out['imu_to_warning_cross_process_p50_ms']:.2f} ms, "
          f"p99 {out['imu_to_warning_cross_process_p99_ms']:.2f} ms")
    print(f"one DDS hop (baseline): p50 {hop['p50_ms']:.2f} ms, p99 {hop['p99_ms']:.2f} ms")
    for k, v in out.get('executor_delivery', {}).items():
        print(f"bursts of 3 topics, {k}: {v['delivered_min']} of {v['sent']} delivered per topic")
    return 0


if __name__ == '__main__':
    sys.exit(main())
