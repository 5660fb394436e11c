"""Reproducible studies over the in-process simulator (no ROS): the brake-in-turn matrix and the
jackknife-detection study.

A study is a list of :class:`~jackknife_ros.studies.tasks.Task` (scenario name, dotted overrides,
seed, study-specific parameters), a top-level task function that turns one task into JSON-able
result rows, and a report built from the rows in task order. The executor layer
(:mod:`jackknife_ros.studies.executors`) runs the same task list serially, in a local process pool,
or on a Ray or Dask cluster; every result depends only on its task, so the same seed gives the same
tables whatever the executor and the number of workers.
"""
from __future__ import annotations

from jackknife_ros.studies.tasks import StudyError, Task

__all__ = ['StudyError', 'Task']
