"""Study tasks: a scenario name, dotted overrides, a seed and study parameters → JSON-able rows.

Overrides use the vocabulary of ``config/scenarios/*.yaml`` (``speed_kph``, ``road.mu``,
``sensors.yaw_rate.bias``, ``duration`` …): the scenario's raw mapping is rebuilt from its file
(matrices expanded the same way :mod:`sim_nodes.scenarios` does), the overrides are set, and the
result is validated again by :func:`sim_nodes.scenarios.scenario_from_dict`, so an override gets the
same checks and error messages as a value typed into the file.
"""
from __future__ import annotations

import copy
import fnmatch
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from jackknife_ros.common.config import ConfigError
from jackknife_ros.common.numbers import number_problem
from jackknife_ros.common.paths import config_dir


class StudyError(Exception):
    """A user-facing study failure (bad selection, bad override, missing optional dependency)."""


@dataclass(frozen=True)
class Task:
    """One unit of work of a study.

    ``scenario``: scenario name in ``config/scenarios``; ``overrides``: ``(dotted key, value)``
    pairs applied to its YAML mapping; ``seed``: simulation seed (friction field, sensor noise);
    ``params``: ``(name, value)`` pairs the study's task function reads (payload factor, observer
    assumptions …); ``run_id``: unique label of the task's row(s) (default: the scenario name).
    Everything is hashable, picklable and JSON-able so a task can travel to a cluster worker.
    """

    scenario: str
    seed: int = 0
    overrides: tuple[tuple[str, Any], ...] = ()
    params: tuple[tuple[str, Any], ...] = ()
    run_id: str = ''

    def __post_init__(self) -> None:
        if not self.run_id:
            object.__setattr__(self, 'run_id', self.scenario)

    @property
    def param(self) -> dict[str, Any]:
        return dict(self.params)

    def as_dict(self) -> dict[str, Any]:
        return {'run_id': self.run_id, 'scenario': self.scenario, 'seed': self.seed,
                'overrides': dict(self.overrides), 'params': dict(self.params)}


# --------------------------------------------------------------------------------------------------
# Scenario mappings (raw, before validation) and overrides
# --------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _raw_scenarios(directory: str) -> dict[str, tuple[str, dict]]:
    """Scenario name → (source file, raw mapping with matrices expanded)."""
    from sim_nodes.scenarios import scenario_mappings

    out: dict[str, tuple[str, dict]] = {}
    for path in sorted(Path(directory).glob('*.yaml')):
        src = str(path)
        try:
            raw = scenario_mappings(path)
        except ConfigError as exc:
            raise StudyError(str(exc)) from None
        for d in raw:
            if isinstance(d.get('name'), str):
                out[d['name']] = (src, dict(d))
    return out


def scenario_names(directory: Path | None = None) -> list[str]:
    """All scenario names, in file order (files sorted by name)."""
    return list(_raw_scenarios(str(directory or config_dir() / 'scenarios')))


def _set_dotted(d: dict, key: str, value: Any) -> None:
    parts = key.split('.')
    if not all(parts):
        raise StudyError(f'override key {key!r} has an empty component')
    node = d
    for p in parts[:-1]:
        nxt = node.get(p)
        if nxt is None:
            nxt = node[p] = {}
        elif not isinstance(nxt, dict):
            raise StudyError(f'override {key!r}: {p!r} is not a mapping in the scenario')
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


def build_scenario(name: str, overrides: Iterable[tuple[str, Any]] = (), directory: Path | None = None):
    """The validated :class:`~sim_nodes.scenarios.Scenario` ``name`` with dotted overrides applied.

    Raises :class:`StudyError` for an unknown name and for an override the scenario validation
    rejects (the message names the key).
    """
    from sim_nodes.scenarios import scenario_from_dict

    raw = _raw_scenarios(str(directory or config_dir() / 'scenarios'))
    if name not in raw:
        close = [n for n in raw if name in n][:5]
        hint = f'; did you mean {", ".join(close)}?' if close else ''
        raise StudyError(f'no scenario named {name!r}{hint}')
    src, d = raw[name]
    d = copy.deepcopy(d)
    ov = list(overrides)
    for k, v in ov:
        if k == 'name':
            raise StudyError('an override cannot rename a scenario (use the task run_id)')
        if isinstance(v, float) and not math.isfinite(v):
            raise StudyError(f'override {k!r} must be finite, got {v!r}')
        _set_dotted(d, k, v)
    where = src if not ov else f'{src} (with overrides {", ".join(k for k, _ in ov)})'
    try:
        sc = scenario_from_dict(d, where)
    except ConfigError as exc:
        raise StudyError(str(exc)) from None
    return sc


def select(names: Sequence[str], only: str | None) -> list[str]:
    """Names matching ``only`` (comma-separated shell globs; ``None``/empty: all), order kept.

    A glob that matches nothing is an error, so that a typo cannot silently shrink a study.
    """
    if not only:
        return list(names)
    globs = [g.strip() for g in only.split(',') if g.strip()]
    if not globs:
        raise StudyError(f'--only {only!r} holds no pattern')
    for g in globs:
        if not any(fnmatch.fnmatchcase(n, g) for n in names):
            raise StudyError(f'--only pattern {g!r} matches none of the {len(names)} scenarios of this study')
    return [n for n in names if any(fnmatch.fnmatchcase(n, g) for g in globs)]


def check_seed(seed: int) -> None:
    """A study's ``--seed``: a non-negative integer, else :class:`StudyError`."""
    problem = number_problem(seed, ge=0, integer=True)
    if problem:
        raise StudyError(f'--seed {problem}')


def check_max_duration(max_duration: float | None) -> None:
    """A study's ``--max-duration`` (s): None or a positive number, else :class:`StudyError`."""
    problem = None if max_duration is None else number_problem(max_duration, gt=0, unit='s')
    if problem:
        raise StudyError(f'--max-duration {problem}')


def duration_override(name: str, max_duration: float | None) -> tuple[tuple[str, Any], ...]:
    """``(('duration', d),)`` shortening the scenario to ``max_duration`` (smoke tests), else ()."""
    if max_duration is None:
        return ()
    sc = build_scenario(name)
    return (('duration', float(max_duration)),) if sc.duration > max_duration else ()


def scenario_tasks(names: Sequence[str], seed: int, only: str | None, max_duration: float | None,
                   params: Callable[[str], tuple[tuple[str, Any], ...]] | None = None) -> list[Task]:
    """One task per scenario of ``names`` that ``only`` selects (:func:`select`), shortened to
    ``max_duration`` s (smoke tests); ``params(name)``: the task's parameters."""
    check_max_duration(max_duration)
    return [Task(scenario=n, seed=seed, overrides=duration_override(n, max_duration),
                 params=params(n) if params else ()) for n in select(names, only)]


@dataclass
class TaskOutput:
    """What a task function returns: result rows (JSON-able dicts) and, optionally, decimated time
    series for the driver's figures (numpy arrays by name)."""

    rows: list[dict[str, Any]]
    traces: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
