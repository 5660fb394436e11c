"""``jackknife demo`` / ``make demo``: the node graph, its bag, the offline replay and the in-process
run tell the same story, for the jackknife case without and with mitigation and the stable case
(mitigation on, nothing to do)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import next_domain_id

from jackknife_ros.cli import main
from jackknife_ros.cli.demo_cmds import _text


def test_demo_graph_bag_replay_and_in_process_run_agree(tmp_path, capsys, monkeypatch) -> None:
    # A domain of its own: a fixed one is shared with every other run of this test on the host.
    monkeypatch.setenv('ROS_DOMAIN_ID', str(next_domain_id()))
    code = main(['demo', '--out', str(tmp_path), '--json'])
    out = capsys.readouterr().out.strip().splitlines()[-1]
    assert code == 0
    runs = {(r['scenario'], r['mitigation']): r for r in json.loads(out)['runs']}
    jk_name, stable_name = 'bit-half-mu055-absoff-drum-half', 'bit-half-mu055-abson-drum-full'
    assert set(runs) == {(jk_name, False), (jk_name, True), (stable_name, True)}
    for r in runs.values():
        g, b, d = r['node_graph'], r['bag_replay'], r['in_process']
        assert Path(r['bag'], 'metadata.yaml').is_file() and Path(r['phase_plane_png']).stat().st_size > 10_000
        # The plant over CAN matches the in-process plant (the trailer ABS loop amplifies the
        # per-period torque averaging a little: same outcome, articulation within 2°).
        assert g['plant']['outcome'] == d['outcome']
        assert g['plant']['max_abs_hitch_deg'] == pytest.approx(d['max_abs_hitch_deg'], abs=2.0)
        # Live observer and offline replay of the recorded bag: the same warnings, a step apart at
        # most; with the stability controller's traffic in the graph two (measured: the live WARNING
        # 0.02 s after the replay's on the jackknife run, its CAUTION 0.01 s, as without mitigation).
        steps = 2 if r['mitigation'] else 1
        for level in ('caution', 'warning'):
            live, replay = g[f'first_{level}_t'], b['ekf'][f'first_{level}_t']
            assert (live is None) == (replay is None)
            if live is not None:
                assert live == pytest.approx(replay, abs=0.01 * steps + 0.001)
        assert b['recovery'] is None or not b['recovery'].get('truncated', False)
        iv_graph, iv_direct = r['node_graph']['intervention'], r['in_process']['intervention']
        assert (iv_graph is None) == (iv_direct is None) == (not r['mitigation'])
        if r['mitigation']:
            assert iv_graph['intervened'] == iv_direct['intervened']
    jk = runs[(jk_name, False)]
    assert jk['in_process']['outcome'] == 'jackknife'
    assert jk['bag_replay']['true_box_exit_t'] is not None
    assert jk['bag_replay']['ekf']['first_caution_t'] < jk['bag_replay']['true_box_exit_t']
    saved = runs[(jk_name, True)]
    assert saved['node_graph']['plant']['outcome'] == 'stable' and saved['node_graph']['intervention']['intervened']
    assert saved['node_graph']['intervention']['releases'].get('drive', 0) >= 1
    stable = runs[(stable_name, True)]
    assert stable['in_process']['outcome'] == 'stable'
    assert stable['node_graph']['first_warning_t'] is None and not stable['node_graph']['intervention']['intervened']
    text = _text(json.loads(out))
    assert 'mitigation OFF' in text and 'stability controller: first intervention' in text
    assert 'stability controller: no intervention' in text
    # A second demo replaces its own bags; --keep refuses.
    assert main(['demo', '--out', str(tmp_path), '--keep', '--scenario', stable_name, '--mitigation', 'on']) == 2
