"""The closed loop as a node graph (issue #11, "The graph"): plant, brake controller, observer,
stability controller and recorder in lockstep on one SingleThreadedExecutor, joined by a private
``virtual`` CAN bus, in a fresh Context on a unique domain.

On a jackknife scenario of the brake-in-turn matrix (both ABS off, full treadle: it jackknifes
without mitigation) the run ends stable; the intervention is in the bag (``/brakes/state`` shows the
drive tandem released by a valid request, ``/diagnostics`` the arbitration acting); and the
in-process simulator with the same controller and arbitration reaches the same outcome, with the
first intervention within a few control periods of the graph's.
"""
from __future__ import annotations

import math

import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from jackknife_ros import ros_messages as rm
from jackknife_ros.bag import BagReader
from jackknife_ros.mitigation.in_process import StabilityIntervention
from sim_nodes.graph import run_graph
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import simulate

SCENARIO = 'bit-half-mu055-absoff-drum-half'
RELEASE = 2.0            # /brakes/state group joint velocity of a release


@pytest.fixture(scope='module')
def in_process():
    sc = get_scenario(SCENARIO)
    off = simulate(sc, 0, record_frames=False)
    iv = StabilityIntervention(t_on=0.0)
    on = simulate(sc, 0, record_frames=False, intervention=iv)
    return off.summary, on.summary, iv.report()


@pytest.mark.slow
def test_the_graph_saves_the_jackknife_run_and_agrees_with_the_in_process_loop(ros_context, tmp_path, in_process):
    off, on, report = in_process
    assert off['outcome'] == 'jackknife' and on['outcome'] == 'stable'        # the scenario is one to save
    bag = tmp_path / 'bag'
    res = run_graph(SCENARIO, 0, mitigation=True, record_to=bag, context=ros_context,
                    recorder_params={'use_sim_time': True}, plant_params={'lockstep_timeout': 10.0},
                    timeout=600.0)
    s = res.summary
    assert s['end_reason'] == 'stopped' and s['outcome'] == 'stable', s
    m = res.mitigation
    assert m['intervened'] and m['brake_periods_limited'] > 50
    assert m['receiver'].get('AxleGroupIntervention.accepted', 0) > 25
    assert not any(k.endswith(('timeout', 'bad_checksum', 'counter_skip')) for k in m['receiver'])
    # Same controller, same arbitration: the same outcome, the first intervention within 5 periods.
    assert s['outcome'] == on['outcome']
    assert abs(m['first_t'] - report['first_t']) <= 0.05 + 1e-9
    assert set(m['releases']) >= {'drive'} and set(report['releases']) >= {'drive'}
    assert s['max_abs_hitch_deg'] < 15.0 and on['max_abs_hitch_deg'] < 15.0

    with BagReader(bag) as r:
        states = [deserialize_message(x.data, JointState) for x in r.messages('/brakes/state')]
        diags = [deserialize_message(x.data, rm.DiagnosticArray) for x in r.messages(rm.DIAGNOSTICS_TOPIC)]
    assert states and list(states[0].name[-3:]) == ['steer_group', 'drive_group', 'trailer_group']
    released = [st for st in states if st.velocity[-2] == RELEASE]
    assert len(released) > 5
    for st in released:
        drive = [st.position[st.name.index(h)] for h in ('L2', 'R2', 'L3', 'R3')]
        assert st.position[-2] == 0.0 and all(math.isfinite(p) for p in drive)
    arbitration = [v for d in diags for v in d.status if v.name == 'brake_controller: stability arbitration']
    assert any(v.message.startswith('stability intervention') for v in arbitration)
    controller = [v for d in diags for v in d.status if v.name == 'stability_controller: controller']
    assert any(v.message.startswith('intervening') for v in controller)
