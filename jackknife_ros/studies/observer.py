"""The studies' one door to the observer evaluation (:mod:`jackknife_ros.evaluation.scoring`).

:func:`observer_block` calls ``jackknife_ros.evaluation.scoring.observer_block(frames, t, hitch_angle,
hitch_rate, vehicle, config=None)`` and checks that its answer has the layout the detection study
reads (``true_box_exit_t``, ``stable`` and one ``estimators`` block per estimator with
``first_caution_t``, ``lead_time_s`` … as documented in ``evaluate_observer``). Anything missing is
reported as a :class:`StudyError` that says what to fix, never read as a silent ``None``.
"""
from __future__ import annotations

import inspect
from typing import Any, Sequence

from jackknife_ros.studies.tasks import StudyError

#: Keys the detection study reads from every estimator block.
ESTIMATOR_KEYS = ('hitch_angle_rms_error_deg', 'hitch_angle_max_error_deg', 'hitch_angle_rms_error_small_deg',
                  'hitch_rate_rms_error_deg_s', 'estimate_available_fraction', 'first_caution_t',
                  'first_warning_t', 'lead_time_s', 'warning_lead_time_s', 'false_alarm')
RUN_KEYS = ('true_box_exit_t', 'stable', 'estimators')


def _evaluation():
    try:
        from jackknife_ros.evaluation import scoring as evaluation
    except ImportError as exc:
        raise StudyError(f'the observer evaluation (jackknife_ros.evaluation.scoring) cannot be imported: {exc}') from None
    return evaluation


def available() -> tuple[bool, str]:
    """(True, '') if ``observer_block`` can be called here, else (False, why)."""
    try:
        ev = _evaluation()
    except StudyError as exc:
        return False, str(exc)
    if not hasattr(ev, 'observer_block'):
        return False, ('jackknife_ros.evaluation.scoring has no observer_block(frames, t, hitch_angle, hitch_rate, '
                       'vehicle, config=None) yet: the detection study needs it (observer evaluation issue)')
    return True, ''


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

    ``truth_speed`` (m/s on ``t``) is passed on when the evaluation accepts it, so that a box exit
    while the warning is disarmed (walking-speed yard turn) does not count as one. ``estimators``
    (e.g. ``('ekf',)``) restricts the estimators run when the evaluation supports it
    (``evaluate_observer(estimators=…)``), which the warning-threshold sweep uses to save time; by
    default every estimator of ``observer_block`` runs.
    """
    ok, why = available()
    if not ok:
        raise StudyError(why)
    ev = _evaluation()
    if estimators is not None and hasattr(ev, 'evaluate_observer'):
        params = inspect.signature(ev.evaluate_observer).parameters
        if 'estimators' in params:
            kw: dict[str, Any] = {'config': config, 'estimators': tuple(estimators)}
            if truth_speed is not None and 'truth_speed' in params:
                kw['truth_speed'] = truth_speed
            return check_block(ev.evaluate_observer(frames, t, hitch_angle, hitch_rate, vehicle, **kw),
                               'evaluate_observer')
    kw = {'config': config}
    if truth_speed is not None and 'truth_speed' in inspect.signature(ev.observer_block).parameters:
        kw['truth_speed'] = truth_speed
    return check_block(ev.observer_block(frames, t, hitch_angle, hitch_rate, vehicle, **kw))


def default_config() -> Any:
    """``config/observer.yaml`` as an :class:`~jackknife_ros.observer.config.ObserverConfig`."""
    from jackknife_ros.observer.config import load_observer_config
    from jackknife_ros.common.config import ConfigError
    try:
        return load_observer_config()
    except (ConfigError, OSError) as exc:
        raise StudyError(f'observer configuration: {exc}') from None
