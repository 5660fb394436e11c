"""What one J1939 consumer saw: frames decoded, problems by reason, and timeouts on caller time.

Nothing here reads the wall clock: simulation time works as well as a node clock.
"""
from __future__ import annotations

from collections import Counter
from typing import Any, Iterable, Mapping

from jackknife_ros.can.ids import MISSED_CYCLES_FOR_TIMEOUT

# Reasons counted by FrameHealth, per frame name. The frame names are the DBC's plus
# ``TP.CM``/``TP.DT`` and ``bus`` (error frames), so the problem table is bounded by the DBC.
WRONG_DLC = 'wrong_dlc'
ERROR_FRAME = 'error_frame'
BAD_CHECKSUM = 'bad_checksum'
COUNTER_REPEAT = 'counter_repeat'
COUNTER_SKIP = 'counter_skip'
NOT_AVAILABLE = 'not_available'
ERROR_VALUE = 'error_value'
RESERVED_VALUE = 'reserved_value'
TRANSPORT_ERROR = 'transport_error'
#: Reasons that are legal J1939 content, not faults: a sender says it has no value for a signal
#: (a 4x2 tractor sends its second rear axle as "not available"). Counted, but no cause for alarm.
INFORMATIONAL_REASONS = frozenset({NOT_AVAILABLE})
#: Key of the problems that belong to no frame (error frames).
BUS = 'bus'


class TopCounts:
    """Counts of keys from an unbounded set in bounded memory (Space-Saving: Metwally, Agrawal and
    El Abbadi, 2005): :attr:`total` is exact; at most ``capacity`` keys are tracked, and every key
    seen more than ``total / capacity`` times is among them.

    A key that entered when the table was full inherits the count of the key it replaced, so its
    count is an upper bound, high by at most its ``overcount``.
    """

    def __init__(self, capacity: int = 16) -> None:
        if capacity < 1:
            raise ValueError(f'capacity must be at least 1, got {capacity}')
        self.capacity = capacity
        self.total = 0
        self._count: dict[str, int] = {}
        self._over: dict[str, int] = {}

    def add(self, key: str, n: int = 1) -> None:
        self.total += n
        if key in self._count:
            self._count[key] += n
            return
        floor = 0
        if len(self._count) >= self.capacity:
            victim = min(self._count, key=self._count.__getitem__)
            floor = self._count.pop(victim)
            del self._over[victim]
        self._count[key] = floor + n
        self._over[key] = floor

    def top(self, n: int) -> list[tuple[str, int, int]]:
        """The ``n`` most frequent keys as ``(key, count, overcount)``, most frequent first."""
        ranked = sorted(self._count.items(), key=lambda kv: (-kv[1], kv[0]))[:n]
        return [(k, c, self._over[k]) for k, c in ranked]

    def __len__(self) -> int:
        return len(self._count)


class FrameHealth:
    """What one consumer saw: decoded frames, problems by reason, foreign traffic, stale frames.

    All times are the caller's (simulation or wall clock, but one of them consistently). A frame
    registered with :meth:`expect` is stale when more than ``3 × period`` has passed since its last
    valid copy (or since ``expect`` if none came). Frames that failed a check (checksum, counter
    repeat, DLC) do not refresh it.

    Traffic this consumer does not read — identifiers it has no layout for (other ECUs, groups
    from a source address it was not configured for), 11-bit and remote frames, transport sessions
    of other groups — is not a problem: it is tallied in :attr:`unknown`, in bounded memory.
    """

    def __init__(self, periods: Mapping[str, float | None], unknown_capacity: int = 16) -> None:
        self._periods = dict(periods)
        #: Valid frames decoded, by frame name.
        self.decoded: Counter[str] = Counter()
        #: Problems by reason (module constants such as ``BAD_CHECKSUM``, ``NOT_AVAILABLE``).
        self.problems: Counter[str] = Counter()
        #: Problems by frame name (DBC names, ``TP.CM``, ``TP.DT``, :data:`BUS`) and reason.
        self.problems_by_frame: dict[str, Counter[str]] = {}
        #: Frames not read, by identifier (``0x18FEF100``; 11-bit ``0x123``; ``... RTR``).
        self.unknown = TopCounts(unknown_capacity)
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
            'unknown_frames': self.unknown.total,
            'unknown_top': {k: c for k, c, _ in self.unknown.top(5)},
            'timeouts': dict(self.timeouts)}
        if now is not None:
            out['stale'] = list(self.stale(now))
        return out

