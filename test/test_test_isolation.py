"""The test suite's own isolation: pytest-xdist workers never share a ROS domain id."""
from __future__ import annotations

import itertools

import conftest


def _ids(monkeypatch, worker: str, count: int, n: int = 200) -> set[int]:
    monkeypatch.setenv('PYTEST_XDIST_WORKER', worker)
    monkeypatch.setenv('PYTEST_XDIST_WORKER_COUNT', str(count))
    return set(itertools.islice(conftest._worker_domain_ids(), n))


def test_workers_draw_domain_ids_from_disjoint_valid_sets(monkeypatch):
    a, b = _ids(monkeypatch, 'gw0', 2), _ids(monkeypatch, 'gw1', 2)
    assert a and b and not a & b
    assert all(1 <= d <= 100 for d in a | b)        # Fast DDS on Linux: 0..101 (and 215..232)
    three = [_ids(monkeypatch, f'gw{i}', 3) for i in range(3)]
    assert not (three[0] & three[1] or three[0] & three[2] or three[1] & three[2])


def test_without_xdist_every_id_is_available(monkeypatch):
    monkeypatch.delenv('PYTEST_XDIST_WORKER', raising=False)
    monkeypatch.delenv('PYTEST_XDIST_WORKER_COUNT', raising=False)
    assert set(itertools.islice(conftest._worker_domain_ids(), 100)) == set(range(1, 101))
