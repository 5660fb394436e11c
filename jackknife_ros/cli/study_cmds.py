"""``jackknife study brake-in-turn``, ``detection`` and ``mitigation``: the reproducible studies."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from jackknife_ros.cli import SEED, CommandError, add_json_flag, number_arg

EXECUTOR_CHOICES = ('pool', 'ray', 'dask')


def _common(p: argparse.ArgumentParser, default_out: str) -> None:
    p.add_argument('--out', default=default_out, help=f'output directory (default: {default_out})')
    p.add_argument('--jobs', type=number_arg(ge=1, le=512, integer=True), default=1,
                   help='worker processes (default 1; 2 on the build machine)')
    p.add_argument('--seed', type=SEED, default=0, help='simulation seed; the same seed gives identical tables')
    p.add_argument('--only', metavar='GLOB', help='comma-separated scenario name globs, e.g. "bit-half-*"')
    p.add_argument('--executor', choices=EXECUTOR_CHOICES, default='pool',
                   help='pool: local worker processes (default); ray / dask: a cluster (optional packages, '
                        'see docs/studies.md)')
    p.add_argument('--address', help='ray/dask cluster address (default: RAY_ADDRESS / DASK_SCHEDULER_ADDRESS, '
                                     'else a local cluster of --jobs workers)')
    p.add_argument('--no-figures', action='store_true', help='write tables only')
    p.add_argument('--max-duration', type=number_arg(gt=0, le=3600, unit='s'), metavar='S',
                   help='cut every run to S seconds (smoke tests; results are not the study)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    add_json_flag(p)


def _split_arguments(p: argparse.ArgumentParser, train: int, test: int, train_role: str, test_role: str) -> None:
    """``--train-runs`` and ``--test-runs`` of a study with a training / held-out split."""
    runs = number_arg(ge=0, le=100_000, integer=True)
    p.add_argument('--train-runs', type=runs, default=train,
                   help=f'Monte-Carlo training runs: {train_role} (default {train})')
    p.add_argument('--test-runs', type=runs, default=test, help=f'held-out Monte-Carlo runs: {test_role} (default {test})')


def _check_executor(name: str) -> None:
    from jackknife_ros.studies.executors import _require
    from jackknife_ros.studies.tasks import StudyError
    if name != 'pool':
        try:
            _require(name)
        except StudyError as exc:
            raise CommandError(str(exc)) from None


def _run(study: str, a: argparse.Namespace) -> dict[str, Any]:
    from jackknife_ros.studies.tasks import StudyError
    _check_executor(a.executor)
    progress = not a.no_progress and sys.stderr.isatty()
    try:
        if study == 'brake-in-turn':
            from jackknife_ros.studies.brake_in_turn import run_study
            info = run_study(a.out, jobs=a.jobs, seed=a.seed, only=a.only, executor=a.executor, address=a.address,
                             progress=progress, figures=not a.no_figures, per_run_figures=not a.no_run_figures,
                             max_duration=a.max_duration)
        elif study == 'mitigation':
            from jackknife_ros.studies.detection_config import DetectionStudyConfig
            from jackknife_ros.studies.mitigation import run_study
            cfg = DetectionStudyConfig(train_runs=a.train_runs, test_runs=a.test_runs)
            info = run_study(a.out, jobs=a.jobs, seed=a.seed, cfg=cfg, only=a.only, executor=a.executor,
                             address=a.address, progress=progress, figures=not a.no_figures,
                             max_duration=a.max_duration)
        else:
            from jackknife_ros.studies.detection import run_study
            from jackknife_ros.studies.detection_config import DetectionStudyConfig
            try:
                cfg = DetectionStudyConfig(train_runs=a.train_runs, test_runs=a.test_runs)
            except ValueError as exc:
                raise StudyError(f'--{str(exc).replace("_", "-")}') from None
            info = run_study(a.out, jobs=a.jobs, seed=a.seed, cfg=cfg, only=a.only, executor=a.executor,
                             address=a.address, progress=progress, figures=not a.no_figures,
                             max_duration=a.max_duration, sensitivity=not a.no_sensitivity)
    except StudyError as exc:
        raise CommandError(str(exc)) from None
    if not a.json:
        rtf = info.get('real_time_factor')
        print(f'{study}: {info["runs"]} runs, wall time {info["wall_s"]:.1f} s, simulated {info["simulated_s"]:.1f} s, '
              f'real-time factor {rtf:.2f}' if rtf else f'{study}: {info["runs"]} runs, wall time {info["wall_s"]:.1f} s',
              file=sys.stderr)
    return info


# argparse registration: the same shape in every *_cmds module by design.
def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('study', help='reproducible studies: brake-in-turn matrix, jackknife detection, mitigation',
                       description='Regenerate every table and figure of a study from the simulator.')
    ss = p.add_subparsers(dest='study', metavar='STUDY', required=True)
    b = ss.add_parser('brake-in-turn', help='the 48-run brake-in-turn matrix (spec §9, Dunn 2003 Ch. 4)',
                      description='Run the brake-in-turn matrix; write results.csv, results.md and figures.')
    _common(b, 'study-results/brake-in-turn')
    b.add_argument('--no-run-figures', action='store_true', help='skip the per-run figures (grids only)')
    b.set_defaults(func=lambda a: _run('brake-in-turn', a))
    d = ss.add_parser('detection', help='observer and baselines over the matrix, manoeuvres and Monte Carlo',
                      description='Run the jackknife-detection study (fixed runs, training and held-out '
                                  'Monte-Carlo runs, points of no return); write detection.csv, detection.md, '
                                  'detection_run.json and figures.')
    _common(d, 'study-results/detection')
    _split_arguments(d, 200, 480, 'the threshold is chosen on these only', 'every reported number')
    d.add_argument('--no-sensitivity', action='store_true', help='skip the wrong-payload / wrong-μ runs')
    d.set_defaults(func=lambda a: _run('detection', a), no_run_figures=False)
    m = ss.add_parser('mitigation', help='every run without and with the stability controller',
                      description='Run the matrix, the unbraked manoeuvres and Monte-Carlo runs without and with '
                                  'mitigation; write mitigation.csv, mitigation.md, mitigation_run.json and figures.')
    _common(m, 'study-results/mitigation')
    _split_arguments(m, 160, 80, 'the controller was tuned on these', 'never tuned on')
    m.set_defaults(func=lambda a: _run('mitigation', a), no_run_figures=False)
