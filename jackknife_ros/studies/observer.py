"""The studies' one door to the observer evaluation (:mod:`jackknife_ros.evaluation.scoring`).

:func:`observer_block` scores one run and checks that the answer has the layout the detection
study reads (``true_box_exit_t``, ``stable`` and one ``estimators`` block per estimator with
``first_caution_t``, ``lead_time_s`` … as documented in ``evaluate_observer``). Anything missing is
reported as a :class:`StudyError` that says what is missing, never read as a silent ``None``.
"""
from __future__ import annotations

from typing import Any, Sequence

from jackknife_ros.evaluation import scoring
from jackknife_ros.studies.tasks import StudyError

#: Keys the detection study reads from every estimator block.
ESTIMATOR_KEYS = ('hitch_angle_rms_error_deg', 'hitch_angle_max_error_deg', 'hitch_angle_rms_error_small_deg',
                  'hitch_rate_rms_error_deg_s', 'estimate_available_fraction', 'first_caution_t',
                  'first_warning_t', 'lead_time_s', 'warning_lead_time_s', 'false_alarm')
RUN_KEYS = ('true_box_exit_t', 'stable', 'estimators')


def check_block(block: Any, where: str = 'observer_block') -> dict[str, Any]:
    """Validate the layout of an observer block; raise :class:`StudyError` naming what is missing."""
    if not isinstance(block, dict):
        raise StudyError(f'{where} returned {type(block).__name__}, expected a dict')
    missing = [k for k in RUN_KEYS if k not in block]
    if missing:
        raise StudyError(f'{where} result lacks {", ".join(missing)} (keys: {", ".join(sorted(block))})')
    ests = block['estimators']
    if not isinstance(ests, dict) or not ests:
        raise StudyError(f'{where} result has no estimator blocks')
    for name, m in ests.items():
        gone = [k for k in ESTIMATOR_KEYS if not isinstance(m, dict) or k not in m]
        if gone:
            raise StudyError(f'{where} estimator {name!r} lacks {", ".join(gone)}')
    return block


def observer_block(frames: Sequence[Any], t: Any, hitch_angle: Any, hitch_rate: Any, vehicle: Any,
                   config: Any = None, estimators: Sequence[str] | None = None,
                   truth_speed: Any = None) -> dict[str, Any]:
    """Run the observer evaluation on one run.

    ``truth_speed`` (m/s on ``t``) makes a box exit while the warning is disarmed (walking-speed
    yard turn) not count as one. ``estimators`` (e.g. ``('ekf',)``) restricts the estimators run,
    which the warning-threshold sweep uses to save time; by default every estimator runs.
    """
    if estimators is not None:
        return check_block(scoring.evaluate_observer(frames, t, hitch_angle, hitch_rate, vehicle, config=config,
                                                     truth_speed=truth_speed, estimators=tuple(estimators)),
                           'evaluate_observer')
    return check_block(scoring.observer_block(frames, t, hitch_angle, hitch_rate, vehicle, config,
                                              truth_speed=truth_speed))


def default_config(brakes: str | None = None) -> Any:
    """``config/observer.yaml`` as an :class:`~jackknife_ros.observer.config.ObserverConfig`; with
    ``brakes`` (a brake configuration name, the scenario's) its brake-risk prediction set for the
    brakes fitted (:func:`sim_nodes.brakes.config.observer_config_for_brakes`)."""
    from jackknife_ros.common.config import ConfigError
    from jackknife_ros.observer.config import load_observer_config
    try:
        cfg = load_observer_config()
        if brakes is not None:
            from sim_nodes.brakes.config import observer_config_for_brakes
            cfg = observer_config_for_brakes(cfg, brakes)
        return cfg
    except (ConfigError, OSError) as exc:
        raise StudyError(f'observer configuration: {exc}') from None
