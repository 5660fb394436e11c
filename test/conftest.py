"""Shared test fixtures and helpers: ROS isolation (fresh Context, unique domain id), config paths,
the ``--json`` command line, the numba/pure-Python comparison and spinning a node graph."""
from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'

def _worker_domain_ids() -> Iterator[int]:
    """Domain ids 1..100 (Fast DDS on Linux accepts 0..101 and 215..232) for this test process.

    Under pytest-xdist each worker takes its own residue class modulo the number of workers, so
    two workers never share a domain; the start is spread by process id so that two test runs on
    one host are unlikely to meet.
    """
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    count = max(1, int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1') or 1))
    slots = [d for d in range(1, 101) if (d - 1) % count == index % count]
    start = os.getpid() % len(slots)
    for i in itertools.count():
        yield slots[(start + i) % len(slots)]


_domain_ids = _worker_domain_ids()


def next_domain_id() -> int:
    """A ROS domain id no other test of this run (in any xdist worker) is using."""
    return next(_domain_ids)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line('markers', 'slow: long-running test (simulation sweeps, subprocesses)')


@pytest.fixture
def ros_context():
    """A fresh, initialised rclpy Context on a domain id no other test in this run uses."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    domain = next_domain_id()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.fixture
def half_gvw():
    from jackknife_ros.vehicle.params import load_vehicle
    return load_vehicle(CONFIG / 'vehicle_half_gvw.yaml')


@pytest.fixture
def empty_vehicle():
    from jackknife_ros.vehicle.params import load_vehicle
    return load_vehicle(CONFIG / 'vehicle_empty.yaml')


def run_json(capsys: pytest.CaptureFixture, argv: list[str]) -> tuple[int, Any]:
    """``jackknife ARGV --json``: the exit code and the one JSON object it printed."""
    from jackknife_ros.cli import main
    rc = main(argv + ['--json'])
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out
    return rc, json.loads(lines[0])


def with_and_without_numba(script: str) -> dict[str, Any]:
    """The JSON ``script`` prints, run compiled (``'0'``) and as plain Python (``'1'``,
    ``JACKKNIFE_NO_NUMBA=1``) in fresh interpreters; skips where numba is not installed."""
    from jackknife_ros.common.jit import HAVE_NUMBA
    if not HAVE_NUMBA:
        pytest.skip('numba not installed: only the pure-Python path exists')
    out = {}
    for flag in ('0', '1'):
        env = dict(os.environ, JACKKNIFE_NO_NUMBA=flag)
        proc = subprocess.run([sys.executable, '-c', script], env=env, capture_output=True, text=True,
                              timeout=600, check=True, cwd=REPO)
        out[flag] = json.loads(proc.stdout)
    return out


def spin_until(ex: Any, done: Callable[[], bool], timeout: float, linger: float = 0.5) -> None:
    """Spin ``ex`` until ``done()`` or ``timeout`` s, then ``linger`` s more (late messages land)."""
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    stop = time.monotonic() + linger
    while time.monotonic() < stop:
        ex.spin_once(timeout_sec=0.02)


def tear_down(ex: Any, nodes: Sequence[Any]) -> None:
    """Remove and destroy ``nodes``, then shut ``ex`` down."""
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown()
