"""Offered QoS profiles in the rosbag2 (metadata version 9, Jazzy) YAML form.

rosbag2 stores, per topic, the QoS profiles that the recorded publishers offered, so that
``ros2 bag play`` can offer the same. In an MCAP file this is the channel metadata entry
``offered_qos_profiles``: a YAML block sequence as yaml-cpp's ``YAML::Dump`` prints it, with the
policies as lower-case names (``keep_last``, ``reliable``, ``volatile``, ``automatic``, ``unknown``)
and durations as ``{sec, nsec}``. :func:`qos_yaml` prints exactly that, through :func:`dump`: PyYAML
set up to print yaml-cpp's block layout (a sequence under a key indented by two, ``""`` for the
empty string, ``~`` for null), which also keeps a ``metadata.yaml`` written here diffable against
one written by ``ros2 bag record``.

A publisher's QoS as seen through discovery (``Node.get_publishers_info_by_topic``) has
history ``unknown`` and depth 0, since neither travels over DDS discovery: that is what a recorder
sees and what rosbag2 stores, and the defaults of :class:`OfferedQos` are that profile for a
default rclpy publisher.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Iterable

import yaml

from jackknife_ros.bag.errors import BagWriteError

#: rmw's "infinite" duration (``RMW_DURATION_INFINITE``), ns: 2**63 - 1.
INFINITE_NS = 2**63 - 1
_NS = 1_000_000_000

# rmw enum values (rmw/types.h) → the names rmw_qos_*_policy_to_str gives and rosbag2 stores.
_POLICY_NAMES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


class _YamlCppDumper(yaml.SafeDumper):
    """PyYAML with yaml-cpp's choices: indented sequences, no anchors, ``~`` and ``""``."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)

    def ignore_aliases(self, data: Any) -> bool:
        return True


_YamlCppDumper.add_representer(
    type(None), lambda d, _: d.represent_scalar('tag:yaml.org,2002:null', '~'))
_YamlCppDumper.add_representer(
    str, lambda d, s: d.represent_scalar('tag:yaml.org,2002:str', s, style='"' if not s else None))


def dump(node: Any) -> str:
    """``YAML::Dump``-style text of a map or a sequence (no trailing newline, as yaml-cpp)."""
    return yaml.dump(node, Dumper=_YamlCppDumper, sort_keys=False, default_flow_style=False,
                     width=2**31, allow_unicode=True).rstrip('\n')


def _policy(name: str, value: Any) -> str:
    table = _POLICY_NAMES[name]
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
    """One offered QoS profile: the fields of rclpy's ``QoSProfile`` and rosbag2's YAML, in its
    order. Durations in ns (``_ns`` added to the name); :data:`INFINITE_NS` means unset/infinite."""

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
        for name in _POLICY_NAMES:
            object.__setattr__(self, name, _policy(name, getattr(self, name)))
        for name in _DURATIONS:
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
            return cls(**{name: getattr(profile, name.removesuffix('_ns')) for name in _FIELDS})
        except AttributeError as exc:
            raise BagWriteError(f'{profile!r} is not a QoS profile: {exc}') from None

    def as_dict(self) -> dict[str, Any]:
        """The profile as rosbag2 writes it into ``metadata.yaml`` (version 9)."""
        def value(name: str) -> Any:
            v = getattr(self, name)
            return {'sec': v // _NS, 'nsec': v % _NS} if name in _DURATIONS else v
        return {name.removesuffix('_ns'): value(name) for name in _FIELDS}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> OfferedQos:
        """The inverse of :meth:`as_dict` (rosbag2's YAML form): missing entries take the defaults,
        durations beyond :data:`INFINITE_NS` are infinite; :class:`BagWriteError` if invalid."""
        if not isinstance(doc, dict):
            raise BagWriteError(f'QoS profile {doc!r} is not a mapping')

        def value(name: str, v: Any) -> Any:
            if name not in _DURATIONS:
                return v
            if not isinstance(v, dict) or not {'sec', 'nsec'} <= set(v):
                raise BagWriteError(f'QoS {name}: {v!r} is not {{sec, nsec}}')
            return min(int(v['sec']) * _NS + int(v['nsec']), INFINITE_NS)
        return cls(**{name: value(name, doc[key]) for name in _FIELDS
                      if doc.get(key := name.removesuffix('_ns')) is not None})


_FIELDS = tuple(f.name for f in fields(OfferedQos))
_DURATIONS = tuple(name for name in _FIELDS if name.endswith('_ns'))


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
