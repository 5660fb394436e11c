"""Offered QoS profiles in the rosbag2 (metadata version 9, Jazzy) YAML form.

rosbag2 stores, per topic, the QoS profiles that the recorded publishers offered, so that
``ros2 bag play`` can offer the same. In an MCAP file this is the channel metadata entry
``offered_qos_profiles``: a YAML block sequence as yaml-cpp's ``YAML::Dump`` prints it, with the
policies as lower-case names (``keep_last``, ``reliable``, ``volatile``, ``automatic``, ``unknown``)
and durations as ``{sec, nsec}``. :func:`qos_yaml` prints exactly that.

A publisher's QoS as seen through discovery (``Node.get_publishers_info_by_topic``) has
history ``unknown`` and depth 0, since neither travels over DDS discovery: that is what a recorder
sees and what rosbag2 stores, and the defaults of :class:`OfferedQos` are that profile for a
default rclpy publisher.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

from jackknife_ros.bag.errors import BagWriteError
from jackknife_ros.bag.rosbag2_yaml import dump

#: rmw's "infinite" duration (``RMW_DURATION_INFINITE``), ns: 2**63 - 1.
INFINITE_NS = 2**63 - 1

# rmw enum values (rmw/types.h) → the names rmw_qos_*_policy_to_str gives and rosbag2 stores.
HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
               4: 'best_available'}
DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
              4: 'best_available'}
LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
              5: 'best_available'}


def _policy(name: str, value: Any, table: dict[int, str]) -> str:
    if isinstance(value, str):
        if value in table.values():
            return value
    elif (isinstance(value, int) and not isinstance(value, bool)) or hasattr(value, 'value'):
        code = int(getattr(value, 'value', value))
        if code in table:
            return table[code]
    raise BagWriteError(f'QoS {name}: {value!r} is not one of {sorted(table.values())}')


def _duration_ns(name: str, value: Any) -> int:
    ns = getattr(value, 'nanoseconds', value)
    if isinstance(ns, bool) or not isinstance(ns, int) or not 0 <= ns <= INFINITE_NS:
        raise BagWriteError(f'QoS {name}: {value!r} is not a duration in ns within 0..2**63-1')
    return ns


@dataclass(frozen=True)
class OfferedQos:
    """One offered QoS profile. Durations in ns; :data:`INFINITE_NS` means unset/infinite."""

    history: str = 'unknown'
    depth: int = 0
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for name, table in (('history', HISTORY), ('reliability', RELIABILITY),
                            ('durability', DURABILITY), ('liveliness', LIVELINESS)):
            object.__setattr__(self, name, _policy(name, getattr(self, name), table))
        for name in ('deadline_ns', 'lifespan_ns', 'liveliness_lease_duration_ns'):
            object.__setattr__(self, name, _duration_ns(name, getattr(self, name)))
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            raise BagWriteError(f'QoS depth: {self.depth!r} is not a non-negative integer')
        if not isinstance(self.avoid_ros_namespace_conventions, bool):
            raise BagWriteError('QoS avoid_ros_namespace_conventions: not a bool')

    @classmethod
    def from_profile(cls, profile: Any) -> OfferedQos:
        """Convert an rclpy ``QoSProfile`` (or anything with its attribute names) without rclpy.

        Policies may be rclpy enums, rmw integers or the rosbag2 names; durations may be rclpy
        ``Duration`` objects (``.nanoseconds``) or ints in ns.
        """
        if isinstance(profile, cls):
            return profile
        try:
            return cls(**{k: getattr(profile, k) for k in _POLICIES},
                       **{f'{k}_ns': getattr(profile, k) for k in _DURATIONS})
        except AttributeError as exc:
            raise BagWriteError(f'{profile!r} is not a QoS profile: {exc}') from None

    def as_dict(self) -> dict[str, Any]:
        """The profile as rosbag2 writes it into ``metadata.yaml`` (version 9)."""
        def t(ns: int) -> dict[str, int]:
            return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
        return {'history': self.history, 'depth': self.depth, 'reliability': self.reliability,
                'durability': self.durability, 'deadline': t(self.deadline_ns),
                'lifespan': t(self.lifespan_ns), 'liveliness': self.liveliness,
                'liveliness_lease_duration': t(self.liveliness_lease_duration_ns),
                'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> OfferedQos:
        """The inverse of :meth:`as_dict` (rosbag2's YAML form): missing entries take the defaults,
        durations beyond :data:`INFINITE_NS` are infinite; :class:`BagWriteError` if invalid."""
        if not isinstance(doc, dict):
            raise BagWriteError(f'QoS profile {doc!r} is not a mapping')

        def ns(name: str) -> int:
            t = doc[name]
            if not isinstance(t, dict) or not {'sec', 'nsec'} <= set(t):
                raise BagWriteError(f'QoS {name}: {t!r} is not {{sec, nsec}}')
            return min(int(t['sec']) * 1_000_000_000 + int(t['nsec']), INFINITE_NS)
        return cls(**{k: v for k, v in doc.items() if k in _POLICIES},
                   **{f'{k}_ns': ns(k) for k in _DURATIONS if doc.get(k) is not None})


_POLICIES = ('history', 'depth', 'reliability', 'durability', 'liveliness',
             'avoid_ros_namespace_conventions')
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def as_profiles(qos: Any) -> list[OfferedQos]:
    """Normalise what a caller passes as ``qos``: one profile or an iterable of profiles."""
    if isinstance(qos, (str, bytes)):
        raise BagWriteError('qos: pass OfferedQos/QoSProfile objects, not text')
    if isinstance(qos, Iterable) and not hasattr(qos, 'reliability'):
        return [OfferedQos.from_profile(q) for q in qos]
    return [OfferedQos.from_profile(qos)]


def qos_yaml(profiles: Iterable[OfferedQos]) -> str:
    """``offered_qos_profiles`` channel-metadata text, byte for byte as rosbag2 (Jazzy) writes it."""
    return dump([p.as_dict() for p in profiles])
