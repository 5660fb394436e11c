"""The simulator's fast path reproduces the reference path exactly.

``simulate(..., reference=True)`` steps the plain-Python ABS ECUs, the brake system and the plant
one call per 1 ms step and runs the driver, road look-ups, records and sensors on the Python
objects; the default path runs each period's ECU ticks, brake and plant steps in one compiled
call and its driver, road, records and sensors in another (sim_nodes.period_kernel). The
studies in ``docs/`` are generated from the default path, so every recorded number must be the
same to the last bit: trajectories, hub series, sensor frames (noise streams included), events
and summary.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from jackknife_ros.common import yamlio
from jackknife_ros.mitigation.in_process import StabilityIntervention
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_FAILED
from jackknife_ros.studies.tasks import build_scenario
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes import compiled_period as compiled_period_module
from sim_nodes.period_kernel import interp, lane_point
from sim_nodes.plant.dynamics import IOMEGA
from sim_nodes.simulation import ScenarioRun, new_brake_system, run_periods, simulate
from sim_nodes.world.road import FrictionField, LanePath, LateralOffset, Segment

#: A Monte-Carlo-like run: sensor noise and biases off their defaults, a friction variation, a
#: lost wheel-speed sensor (the ABS falls back), the seed drives every noise stream.
NOISY = (('sensors.yaw_rate.noise_std', 0.006), ('sensors.lateral_accel.noise_std', 0.09),
         ('sensors.handwheel.bias', 0.004), ('sensors.yaw_rate.bias', -0.002),
         ('sensors.longitudinal_accel.dropout_prob', 0.02), ('road.mu_variation', 0.06),
         ('faults.wheel_lost', {2: 2.0}))


def assert_same_run(fast, ref) -> None:
    assert fast.series.keys() == ref.series.keys()
    for name, values in ref.series.items():
        np.testing.assert_array_equal(fast.series[name], values, err_msg=name)
    assert len(fast.frames) == len(ref.frames)
    for a, b in zip(fast.frames, ref.frames):
        for field, value in vars(b).items():
            np.testing.assert_array_equal(getattr(a, field), value, err_msg=f'frame t={b.t} {field}')
    assert repr(fast.events) == repr(ref.events)
    assert fast.summary == ref.summary


@pytest.mark.parametrize('name, seed, overrides', [
    ('dlc-curve', 0, ()),
    ('bit-half-mu055-abson-drum-full', 3, ()),
    ('bit-half-mu055-absoff-drum-full', 3, ()),
    ('bit-empty-mu030-abson-disc-half', 11, NOISY),
    # Open-loop steering profiles (step, sine, ramp), a yard turn, a straight stop to standstill.
    ('step-2deg', 1, ()),
    ('sine-2deg', 2, (('sensors.wheel_speed.dropout_prob', 0.05),)),
    ('ramp-4p5deg', 0, ()),
    ('yard-turn', 4, ()),
    ('stop60-half-absoff', 6, ()),
    # Brakes applied a while after the first steering input; noise-free sensors.
    ('dlc-curve', 7, (('braking', {'treadle_psi': 70.0, 'ramp_s': 0.2, 'trigger': 'after_steer',
                                   'value': 0.5}),
                      ('sensors.yaw_rate.noise_std', 0.0), ('sensors.handwheel.noise_std', 0.0))),
    # A sensor latency: the world runs on the Python objects, the ECUs and steps compiled.
    ('bit-half-mu030-abson-drum-half', 8, (('sensors.yaw_rate.latency', 0.02),)),
])
def test_fast_path_reproduces_the_reference_run(name, seed, overrides):
    sc = build_scenario(name, overrides)
    ref = simulate(sc, seed=seed, reference=True)
    fast = simulate(sc, seed=seed)
    assert_same_run(fast, ref)
    # The runs exercised what they are meant to: braking with the ABS cycling, or not braking.
    if sc.braking is not None:
        assert ref.events['brake_time'] is not None
        assert np.nanmax(ref.series['brake_torque']) > 0
    if sc.tractor_abs == 'on' and sc.braking is not None:
        assert any(ABS_ACTIVE in (f.tractor_abs, f.trailer_abs) for f in ref.frames)
    if sc.wheel_lost_from:
        assert ref.frames[-1].tractor_abs == ABS_FAILED


def test_fast_path_reproduces_the_reference_run_with_mitigation():
    """A stability intervention adds the brake arbitration mid-run: those periods take the
    step-by-step path in both, the periods before it the compiled one."""
    sc = build_scenario('bit-half-mu030-absoff-drum-full')
    nominal = load_vehicle(sc.vehicle)
    runs = []
    for reference in (True, False):
        iv = StabilityIntervention(vehicle=nominal, friction=sc.road.mu, t_on=0.0)
        runs.append((simulate(sc, seed=5, intervention=iv, reference=reference), iv.report()))
    (ref, ref_report), (fast, fast_report) = runs
    assert ref_report['intervened']
    assert repr(fast_report) == repr(ref_report)
    assert_same_run(fast, ref)


def test_a_paused_fast_run_resumes_where_the_reference_would_be():
    """run_periods stops at a period boundary and resumes (the no-return bisection copies runs
    there): stopping and resuming the fast path changes nothing."""
    sc = build_scenario('bit-half-mu055-abson-drum-half')
    ref = simulate(sc, seed=2, reference=True)
    run = ScenarioRun(sc, seed=2)
    brakes = new_brake_system(run)
    assert not run_periods(run, brakes, until=lambda r: r.k >= 300)
    assert run_periods(run, brakes)
    assert_same_run(run.finish(brakes.faults), ref)


def test_a_copied_fast_run_continues_as_the_reference():
    """The no-return bisection deep-copies runs at period boundaries and runs the copies on."""
    sc = build_scenario('bit-half-mu055-abson-drum-full', NOISY[:2])
    ref = simulate(sc, seed=9, reference=True)
    run = ScenarioRun(sc, seed=9)
    brakes = new_brake_system(run)
    run_periods(run, brakes, until=lambda r: r.k >= 420)
    run_copy, brakes_copy = copy.deepcopy((run, brakes))
    assert run_periods(run_copy, brakes_copy)
    assert_same_run(run_copy.finish(brakes_copy.faults), ref)
    assert run_periods(run, brakes)                 # the original is untouched by its copy
    assert_same_run(run.finish(brakes.faults), ref)


def test_periods_the_python_objects_take_over_continue_the_same_run(monkeypatch):
    """A period the compiled world declines (a plant state that is not finite) runs on the Python
    objects, which must then hold the driver, lane, hitch-reference and noise-stream state the
    compiled periods left, and hand it back."""
    sc = build_scenario('bit-empty-mu030-abson-disc-half', NOISY)
    ref = simulate(sc, seed=12, reference=True)
    run = ScenarioRun(sc, seed=12)
    brakes = new_brake_system(run)
    period = run._period
    compiled_world, compiled_batch = period.run_period, compiled_period_module.run_batch
    declined = set()

    def decline(k):
        return 100 <= k < 103 or k == 160 or k % 97 == 0

    def sometimes_declined_world(r, t):
        if decline(r.k):
            declined.add(r.k)
            return None
        return compiled_world(r, t)

    def batch_to_the_next_declined(n, first_k, *args):
        # A batch stops before the next declined period; one starting there hands it to Python.
        ahead = next((j for j in range(n) if decline(first_k + j)), n)
        if ahead == 0:
            return (compiled_period_module.START_IN_PYTHON, *compiled_batch(0, first_k, *args)[1:])
        return compiled_batch(ahead, first_k, *args)

    monkeypatch.setattr(period, 'run_period', sometimes_declined_world)
    monkeypatch.setattr(compiled_period_module, 'run_batch', batch_to_the_next_declined)
    run_periods(run, brakes)
    assert len(declined) > 5
    assert_same_run(run.finish(brakes.faults), ref)


def test_a_non_finite_hub_speed_under_the_brake_is_refused_on_both_paths():
    sc = build_scenario('bit-half-mu055-abson-drum-full')
    errors = []
    for reference in (True, False):
        run = ScenarioRun(sc, seed=0, record_frames=False, reference=reference)
        brakes = new_brake_system(run)
        run_periods(run, brakes, until=lambda r: r.events['brake_time'] is not None and r.k > 150)
        run.plant.y[IOMEGA + 6] = math.nan
        with pytest.raises(ValueError, match='hub speed must be finite') as exc:
            run_periods(run, brakes)
        errors.append((str(exc.value), run.k, brakes.steps))
    assert errors[0] == errors[1]


def test_compiled_lane_projection_equals_numpy():
    offset = LateralOffset(60.0, 50.0, 1.4)
    segs = [Segment(40.0), Segment(45.0, 152.4, spiral=True), Segment(100.0, 152.4), Segment(60.0, -40.0)]
    fast, ref = LanePath(segs, offset=offset), LanePath(segs, offset=offset, reference=True)
    rng = np.random.default_rng(4)
    # Along the lane with lateral scatter, then jumps that force the global search.
    s_walk = np.concatenate([np.linspace(-5.0, fast.length + 5.0, 700), rng.uniform(0, fast.length, 60)])
    for s in s_walk:
        x, y, h, _ = ref.point(s)
        e = rng.normal(0.0, 3.0)
        q = (x - e * math.sin(h), y + e * math.cos(h))
        assert fast.project(*q) == ref.project(*q)
    assert fast._hint == ref._hint


def test_compiled_lane_point_and_interpolation_equal_the_python_ones():
    offset = LateralOffset(60.0, 50.0, 1.4)
    segs = [Segment(40.0), Segment(45.0, 152.4, spiral=True), Segment(100.0, 152.4), Segment(60.0, -40.0)]
    path = LanePath(segs, offset=offset)
    rng = np.random.default_rng(8)
    for s in np.concatenate([rng.uniform(-20.0, path.length + 20.0, 2000), path.s[:50], [0.0, path.length]]):
        assert lane_point(path.s, path.x, path.y, path.heading, path.curvature, path.length, s) == path.point(s)
    xp = np.array([0.5, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0])
    fp = np.array([5.1, 5.3, 5.6, 6.2, 6.9, 7.8, 8.9, 10.1, 13.0])
    for x in np.concatenate([rng.uniform(-5.0, 50.0, 2000), xp, [math.nan, math.inf, -math.inf]]):
        assert repr(interp(x, xp, fp)) == repr(float(np.interp(x, xp, fp)))


def test_compiled_friction_lookup_equals_numpy():
    kw = dict(relative_std=0.05, correlation=4.0, seed=9, split_right_mean=0.3, length=400.0)
    fast, ref = FrictionField(0.55, **kw), FrictionField(0.55, **kw, reference=True)
    rng = np.random.default_rng(1)
    side = np.array([0, 1] * 5)
    for s0 in np.concatenate([rng.uniform(-150.0, 450.0, 300), [-100.0, 0.0, 399.5, 1e4]]):
        s = s0 - np.linspace(0.0, 14.0, 10)
        np.testing.assert_array_equal(fast.mu(s, side), ref.mu(s, side))
    assert ref.mu(np.array([0.0, 1.0]), np.array([0, 1])).tolist() == fast.mu([0.0, 1.0], [0, 1]).tolist()


def test_yaml_read_once_per_text_gives_independent_copies(tmp_path):
    path = tmp_path / 'c.yaml'
    path.write_text('a: {b: [1, 2]}\n', encoding='utf-8')
    first = yamlio.read_yaml(path)
    first['a']['b'].append(3)
    assert yamlio.read_yaml(path) == {'a': {'b': [1, 2]}}
    path.write_text('a: {b: [4]}\n', encoding='utf-8')
    assert yamlio.read_yaml(path) == {'a': {'b': [4]}}
    path.write_text('a: [\n', encoding='utf-8')
    with pytest.raises(yamlio.YamlError, match='not valid YAML'):
        yamlio.read_yaml(path)
