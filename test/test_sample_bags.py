"""The committed sample bags (bags/) stay readable and tell their story through the observer."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from jackknife_ros.bag.reader import BagReader
from jackknife_ros.evaluation.replay import replay_observer

BAGS = Path(__file__).resolve().parents[1] / 'bags'
JACKKNIFE = BAGS / 'bit-empty-mu030-tractoroff-drum-half-seed0'
STABLE = BAGS / 'bit-half-mu055-abson-drum-full-seed0'
TOPICS = {'/vehicle/imu', '/vehicle/steering', '/vehicle/wheel_speeds', '/jackknife/hitch', '/jackknife/warning',
          '/truth/hitch', '/brakes/state', '/clock', '/visualization/rig', '/diagnostics'}


def _box_exit(t: np.ndarray, g: np.ndarray, q: np.ndarray) -> float | None:
    out = (np.abs(g) > np.radians(8.0)) | (np.abs(q) > np.radians(8.0))
    return float(t[np.argmax(out)]) if out.any() else None


def test_sample_bags_are_complete_and_hold_every_topic() -> None:
    for bag in (JACKKNIFE, STABLE):
        reader = BagReader(bag)
        try:
            names = set(reader.topics)            # topic name -> TopicInfo
            assert TOPICS <= names, bag
            assert sum(1 for _ in reader.messages('/vehicle/imu')) > 800
        finally:
            reader.close()


def test_the_jackknife_bag_warns_before_the_box_exit_and_the_stable_bag_stays_quiet() -> None:
    jk = replay_observer(JACKKNIFE, 'empty')
    truth = jk.bag.truth
    exit_t = _box_exit(truth.t, truth.hitch_angle, truth.hitch_rate)
    s = jk.summary()
    assert exit_t is not None and s['first_caution_t'] is not None and s['first_caution_t'] < exit_t
    assert s['recovery']['complete']
    st = replay_observer(STABLE, 'half_gvw').summary()
    assert st['first_warning_t'] is None
    assert st['hitch_angle_rms_error_deg'] < 1.0
