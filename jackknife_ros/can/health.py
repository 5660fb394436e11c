"""What one J1939 consumer saw: frames decoded, problems by reason, and timeouts on caller time.

Nothing here reads the wall clock: simulation time works as well as a node clock.
"""
from __future__ import annotations

from collections import Counter
from typing import Any, Iterable, Mapping

from jackknife_ros.can.ids import MISSED_CYCLES_FOR_TIMEOUT

# Reasons counted by FrameHealth.
WRONG_DLC = 'wrong_dlc'
UNKNOWN_ID = 'unknown_id'
NOT_EXTENDED_ID = 'not_extended_id'
REMOTE_OR_ERROR_FRAME = 'remote_or_error_frame'
BAD_CHECKSUM = 'bad_checksum'
COUNTER_REPEAT = 'counter_repeat'
COUNTER_SKIP = 'counter_skip'
NOT_AVAILABLE = 'not_available'
ERROR_VALUE = 'error_value'
RESERVED_VALUE = 'reserved_value'
TRANSPORT_ERROR = 'transport_error'




class FrameHealth:
    """What one consumer saw: decoded frames, problems by reason, and stale (timed-out) frames.

    All times are the caller's (simulation or wall clock, but one of them consistently). A frame
    registered with :meth:`expect` is stale when more than ``3 × period`` has passed since its last
    valid copy (or since ``expect`` if none came). Frames that failed a check (checksum, counter
    repeat, DLC) do not refresh it.
    """

    def __init__(self, periods: Mapping[str, float | None]) -> None:
        self._periods = dict(periods)
        #: Valid frames decoded, by frame name.
        self.decoded: Counter[str] = Counter()
        #: Problems by reason (module constants such as ``BAD_CHECKSUM``, ``NOT_AVAILABLE``).
        self.problems: Counter[str] = Counter()
        #: Problems by frame name (``'0x18FEE6EE'`` style for unknown ids) and reason.
        self.problems_by_frame: dict[str, Counter[str]] = {}
        #: How often each expected frame went stale.
        self.timeouts: Counter[str] = Counter()
        self._expected: dict[str, float] = {}
        self._last_seen: dict[str, float] = {}
        self._stale: set[str] = set()

    def expect(self, names: Iterable[str], now: float, period: float | None = None) -> None:
        """Monitor these frames for timeouts from ``now`` on (period from the DBC unless given)."""
        for name in names:
            p = period if period is not None else self._periods.get(name)
            if p is None or not p > 0:
                raise ValueError(f'frame {name!r} has no nominal period; give one')
            self._expected[name] = float(p)
            self._last_seen.setdefault(name, float(now))

    def count(self, frame: str, reason: str, n: int = 1) -> None:
        self.problems[reason] += n
        self.problems_by_frame.setdefault(frame, Counter())[reason] += n

    def seen(self, name: str, now: float) -> None:
        self.decoded[name] += 1
        self._last_seen[name] = now
        self._stale.discard(name)

    def is_stale(self, name: str, now: float, period: float | None = None) -> bool:
        """True if ``name`` has had no valid copy for more than 3 periods (expected or not)."""
        p = period if period is not None else self._expected.get(name, self._periods.get(name))
        last = self._last_seen.get(name)
        if p is None or last is None:
            return False
        return now - last > MISSED_CYCLES_FOR_TIMEOUT * p

    def stale(self, now: float) -> tuple[str, ...]:
        """Expected frames that are stale at ``now``; counts each new timeout in ``timeouts``."""
        out = []
        for name, p in self._expected.items():
            if now - self._last_seen[name] > MISSED_CYCLES_FOR_TIMEOUT * p:
                out.append(name)
                if name not in self._stale:
                    self._stale.add(name)
                    self.timeouts[name] += 1
        return tuple(out)

    def summary(self, now: float | None = None) -> dict[str, Any]:
        """Plain-data snapshot (for diagnostics messages / JSON)."""
        out: dict[str, Any] = {
            'decoded': dict(self.decoded), 'problems': dict(self.problems),
            'problems_by_frame': {k: dict(v) for k, v in self.problems_by_frame.items()},
            'timeouts': dict(self.timeouts)}
        if now is not None:
            out['stale'] = list(self.stale(now))
        return out

