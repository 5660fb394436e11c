"""Shared test fixtures: ROS isolation (fresh Context, unique domain id) and config paths."""
from __future__ import annotations

import itertools
import os
from pathlib import Path

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'

# Domain ids 0..101 and 215..232 are valid for Fast DDS on Linux; spread tests by process id so two
# pytest runs on one host do not share a domain.
_domain_ids = itertools.count(10 + (os.getpid() % 40) * 2)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line('markers', 'slow: long-running test (simulation sweeps, subprocesses)')


@pytest.fixture
def ros_context():
    """A fresh, initialised rclpy Context on a domain id no other test in this run uses."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    domain = next(_domain_ids) % 100 + 1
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
