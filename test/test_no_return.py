"""Point of no return (jackknife_ros.evaluation.no_return, ``jackknife no-return``): the bisection and
its monotonicity checks on prescribed outcome functions, the intervention interface of the
simulator, and one plant run whose answer is checked by independent full runs on both sides."""
from __future__ import annotations

import copy
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from jackknife_ros.evaluation import no_return as nr
from sim_nodes.interventions import BrakeRelease, Intervention, build, describe, resolve_family
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import ScenarioRun, new_brake_system, run_periods, simulate

#: Jackknifes (tractor ABS and trailer ABS off, half treadle): brakes at 2.87 s, seals about 4.5 s.
JACKKNIFE = 'bit-half-mu055-absoff-drum-half'


def short(name: str, duration: float):
    return replace(get_scenario(name), duration=duration)


# --------------------------------------------------------------------------------------------------
# Bisection on prescribed outcomes
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize('k_star', [100, 101, 137, 199])
def test_bisection_finds_the_last_stable_period(k_star):
    calls = []

    def stable_at(k):
        calls.append(k)
        return k <= k_star
    assert nr.bisect_latest(stable_at, 100, 200) == k_star
    assert len(calls) <= math.ceil(math.log2(100)) and all(100 < k < 200 for k in calls)


def test_bisection_needs_a_bracket():
    with pytest.raises(ValueError, match='bracket'):
        nr.bisect_latest(lambda k: True, 5, 5)


def test_probes_detect_a_second_change_of_outcome():
    assert nr.probe_points(0, 10, 2) == [3, 7] and nr.probe_points(0, 1, 3) == [] and nr.probe_points(0, 9, 0) == []
    # Stable on [0, 40] and again on [70, 100): the bisection finds one change, the probes the other.
    def stable_at(k):
        return k <= 40 or k >= 70
    k = nr.bisect_latest(stable_at, 0, 100)
    checks = nr.check_monotonic(stable_at, 0, k, 100, 2)
    bad = [c for c in checks if c['stable'] != c['expected']]
    assert k == 40 and bad and all(c['k'] >= 70 for c in bad)
    assert all(c['stable'] == c['expected'] for c in nr.check_monotonic(lambda j: j <= 40, 0, 40, 100, 3))


# --------------------------------------------------------------------------------------------------
# The intervention interface
# --------------------------------------------------------------------------------------------------
def test_families_resolve_and_bad_ones_are_one_clear_line():
    fam = resolve_family('release')
    iv = build(fam, 'release')
    assert isinstance(iv, Intervention) and math.isinf(iv.t_on) and 'brake pedal' in describe(fam)
    assert resolve_family('sim_nodes.interventions:BrakeRelease') is BrakeRelease
    for name, words in (('foo', 'unknown intervention'), ('no.such.module:X', 'cannot import'),
                        ('sim_nodes.interventions:Nope', 'has no')):
        with pytest.raises(ValueError, match=words) as exc:
            resolve_family(name)
        assert '\n' not in str(exc.value)
    with pytest.raises(ValueError, match='t_on = inf'):
        build(object, 'object')


def test_brake_release_drops_the_demand_and_the_chambers_exhaust():
    sc = short(JACKKNIFE, 4.5)
    iv = BrakeRelease()
    iv.t_on = 3.2
    res = simulate(sc, record_frames=False, intervention=iv)
    t, treadle, p = res.t, res.series['treadle'], res.series['chamber_pressure']
    assert treadle[np.searchsorted(t, 3.15)] > 0 and np.all(treadle[t >= 3.2 - 1e-9] == 0)
    # The pneumatic release takes time: chambers still pressurised just after, empty later.
    assert np.nanmax(p[np.searchsorted(t, 3.22)]) > 0.3 * np.nanmax(p[np.searchsorted(t, 3.19)])
    assert np.nanmax(p[-1]) < 0.05 * np.nanmax(p[np.searchsorted(t, 3.19)])


def test_a_run_copied_at_a_period_boundary_continues_identically():
    sc = short(JACKKNIFE, 4.0)
    ref = simulate(sc, record_frames=False)
    run = ScenarioRun(sc, record_frames=False)
    brakes = new_brake_system(run)
    assert not run_periods(run, brakes, until=lambda r: r.k + 1 >= 300)
    run2, brakes2 = copy.deepcopy((run, brakes))
    assert run_periods(run2, brakes2)
    res = run2.finish(brakes2.faults)
    for k in ('hitch_angle', 'speed', 'treadle', 'chamber_pressure', 'slip'):
        np.testing.assert_array_equal(res.series[k], ref.series[k])


# --------------------------------------------------------------------------------------------------
# A plant run
# --------------------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def found():
    sc = short(JACKKNIFE, 8.0)
    return sc, nr.find_no_return(sc, seed=0, probes=1)


def test_no_return_brackets_a_change_of_outcome(found):
    sc, r = found
    assert r['status'] == 'found' and r['outcome'] == 'jackknife' and r['monotonic'] is True
    assert r['resolution_s'] <= 0.01 + 1e-12 and r['settled_shortcut_confirmed'] is True
    assert r['brake_t'] < r['no_return_t'] < r['sealed_t'] and r['window_s'] == pytest.approx(
        r['no_return_t'] - r['brake_t'])
    assert r['box_exit_t'] is not None and len(r['probes']) == 2
    # Independent full runs, no snapshots and no shortcut: released at the point of no return the
    # run ends stable, one period later it does not.
    outcomes = []
    for t_on in (r['no_return_t'], r['no_return_t'] + r['resolution_s']):
        iv = BrakeRelease()
        iv.t_on = t_on
        outcomes.append(simulate(sc, record_frames=False, intervention=iv).summary['outcome'])
    assert outcomes[0] == 'stable' and outcomes[1] != 'stable'


def test_stable_runs_and_runs_nothing_saves_say_so():
    r = nr.find_no_return(short('step-1deg', 3.0))
    assert r['status'] == 'stable_anyway' and r['no_return_t'] is None and 'stable without' in r['message']

    class Inert:
        """Does nothing, ever."""

        def __init__(self):
            self.t_on = math.inf

        def __call__(self, run, brakes, command):
            return command
    r = nr.find_no_return(short(JACKKNIFE, 6.0), intervention=Inert)
    assert r['status'] == 'not_saved' and r['no_return_t'] is None and 'brake application' in r['message']
    assert r['intervention'] == 'Inert' and r['intervention_description'] == 'Does nothing, ever.'


def test_releasing_brakes_never_applied_saves_nothing():
    """A lane change that jackknifes without braking: the release is a no-op at every time, so no
    time saves the run (the settled shortcut once vouched for the start of the run, before the
    manoeuvre, and the bisection reported a point of no return at t = 0)."""
    from jackknife_ros.evaluation.scoring import scale_trailer_payload
    from jackknife_ros.studies.tasks import build_scenario
    from jackknife_ros.vehicle.params import load_vehicle

    sc = build_scenario('dlc-curve', (('road.mu', 0.626857), ('speed_kph', 72.3662), ('driver.preview_time', 0.460484),
                                      ('driver.lag', 0.142038), ('driver.steer_gain', 0.934048),
                                      ('road.lane_change.amplitude', 0.835056), ('road.lane_change.length', 40.797),
                                      ('road.lane_change.start', 141.8021)))
    truck = scale_trailer_payload(load_vehicle(sc.vehicle), 0.624238)
    ref = simulate(sc, seed=3923987763, vehicle=truck, record_frames=False)
    assert ref.events['brake_time'] is None and ref.summary['outcome'] != 'stable'
    r = nr.find_no_return(sc, 3923987763, 'release', probes=0, vehicle=truck)
    assert r['status'] == 'not_saved' and r['no_return_t'] is None, r['message']


@pytest.mark.parametrize('kw, words', [({'seed': -1}, '--seed'), ({'probes': -2}, '--probes'),
                                       ({'intervention': 'foo'}, 'unknown intervention')])
def test_bad_arguments(kw, words):
    with pytest.raises(ValueError, match=words):
        nr.find_no_return(short('step-1deg', 1.0), **kw)


def test_cli(capsys):
    from jackknife_ros.cli import main
    assert main(['no-return', '--scenario', 'step-1deg', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['status'] == 'stable_anyway' and {'no_return_t', 'box_exit_t', 'brake_t', 'outcome'} <= set(out)
    for argv, words in ((['--scenario', 'nope'], 'no scenario named'),
                        (['--scenario', 'step-1deg', '--intervention', 'foo'], 'unknown intervention'),
                        (['--scenario', '/no/such.yaml'], 'no such scenario file')):
        assert main(['no-return', *argv, '--json']) == 2
        err = json.loads(capsys.readouterr().out)['error']
        assert words in err and '\n' not in err
