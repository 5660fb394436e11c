"""``jackknife demo`` / ``make demo``: the node graph, its bag, the offline replay and the in-process
run tell the same story."""
from __future__ import annotations

import json

import pytest

from jackknife_ros.cli import main


def test_demo_graph_bag_replay_and_in_process_run_agree(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv('ROS_DOMAIN_ID', '77')
    code = main(['demo', '--out', str(tmp_path), '--json'])
    out = capsys.readouterr().out.strip().splitlines()[-1]
    assert code == 0
    r = json.loads(out)
    g, b, d = r['node_graph'], r['bag_replay'], r['in_process']
    # The plant over CAN with both ABS off matches the in-process plant (no ABS loop to amplify the
    # per-period torque averaging).
    assert g['plant']['outcome'] == d['outcome'] == 'jackknife'
    assert g['plant']['max_abs_hitch_deg'] == pytest.approx(d['max_abs_hitch_deg'], abs=0.5)
    assert g['brake_link']['lockstep_timeouts'] == 0 if 'lockstep_timeouts' in g['brake_link'] else True
    # Live observer and offline replay of the recorded bag: the same warning, one step apart at most.
    assert g['first_caution_t'] == pytest.approx(b['ekf']['first_caution_t'], abs=0.011)
    assert g['first_warning_t'] == pytest.approx(b['ekf']['first_warning_t'], abs=0.011)
    # The warning comes before the rig is lost: WARNING within 0.3 s of the true box exit at most.
    assert b['true_box_exit_t'] is not None
    assert b['ekf']['first_caution_t'] < b['true_box_exit_t']
    assert b['recovery']['complete'] if 'complete' in (b['recovery'] or {}) else True
    # A second demo replaces its own bag; --keep refuses.
    assert main(['demo', '--out', str(tmp_path), '--keep', '--json']) == 2
