"""What ``bag_player`` and ``mcap_recorder`` decide without ROS: QoS adaptation and playback timing.

QoS (as rosbag2 does it, Jazzy ``rosbag2_transport::Rosbag2QoS``):

* recording: subscribe reliable only if every publisher offers reliable (a reliable subscription
  does not match a best-effort publisher), transient-local only if every publisher offers it;
* playback: offer what the recorded publishers offered when they agree; when they differ, the
  least demanding of them (best effort if any was, volatile if any was), so that every subscriber
  that matched one of the originals matches the player. Discovery does not carry history or depth,
  so a recorded ``unknown`` history becomes keep-last with the player's default depth.

Timing: a message logged at ``L`` (ns) is due ``(L − S − start_offset) / rate`` seconds after
playback started, ``S`` being the bag's first log time; the bag clock (``/clock``) at wall time
``w`` after the start is ``S + start_offset + w · rate``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

from jackknife_ros.bag import BagError, OfferedQos

_NS = 1_000_000_000


class PlaybackError(BagError):
    """Invalid playback option (rate, start offset, topic selection)."""


def parse_offered_qos(text: str) -> list[OfferedQos]:
    """The ``offered_qos_profiles`` YAML of a rosbag2 channel → profiles.

    Raises :class:`PlaybackError` for YAML that is not a list of rosbag2 profiles (a damaged or
    foreign bag); an empty text is an empty list (QoS unknown).
    """
    import yaml
    try:
        doc = yaml.safe_load(text or '')
    except yaml.YAMLError as exc:
        raise PlaybackError(f'offered_qos_profiles is not YAML: {exc}') from None
    if doc is None:
        return []
    if not isinstance(doc, list):
        raise PlaybackError(f'offered_qos_profiles is a {type(doc).__name__}, not a list')
    out = []
    for i, p in enumerate(doc):
        try:
            out.append(OfferedQos.from_dict(p))
        except (BagError, TypeError, ValueError) as exc:
            raise PlaybackError(f'offered_qos_profiles[{i}]: {exc}') from None
    return out


def _known(values: Sequence[str]) -> list[str]:
    return [v for v in values if v not in ('unknown', 'system_default', 'best_available')]


def playback_qos(offers: Sequence[OfferedQos], default_depth: int = 10) -> OfferedQos:
    """The (keep-last) QoS the player offers for a topic recorded with ``offers``."""
    if default_depth < 1:
        raise PlaybackError(f'default QoS depth must be ≥ 1, got {default_depth}')
    rel = _known([o.reliability for o in offers])
    dur = _known([o.durability for o in offers])
    depths = [o.depth for o in offers if o.history == 'keep_last' and o.depth > 0]
    choice = OfferedQos(history='keep_last', depth=max(depths) if depths else default_depth,
                        reliability='best_effort' if 'best_effort' in rel else 'reliable',
                        durability='volatile' if (not dur or 'volatile' in dur) else 'transient_local')
    if offers and all(o == offers[0] for o in offers):
        o = offers[0]
        live = o.liveliness if o.liveliness in ('automatic', 'manual_by_topic') else 'automatic'
        return replace(choice, deadline_ns=o.deadline_ns, lifespan_ns=o.lifespan_ns, liveliness=live,
                       liveliness_lease_duration_ns=o.liveliness_lease_duration_ns)
    return choice


def recording_qos(offers: Sequence[OfferedQos], depth: int) -> OfferedQos:
    """The (keep-last) QoS a recorder subscribes with so that it matches every publisher in
    ``offers``."""
    reliable = bool(offers) and all(o.reliability == 'reliable' for o in offers)
    latched = bool(offers) and all(o.durability == 'transient_local' for o in offers)
    return OfferedQos(history='keep_last', depth=depth,
                      reliability='reliable' if reliable else 'best_effort',
                      durability='transient_local' if latched else 'volatile')


@dataclass(frozen=True)
class PlaybackTiming:
    """Maps bag log times (ns) to playback seconds and back, for one pass through the bag."""

    bag_start_ns: int
    start_offset_s: float = 0.0
    rate: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise PlaybackError(f'rate must be a positive number, got {self.rate!r}')
        if not (math.isfinite(self.start_offset_s) and self.start_offset_s >= 0):
            raise PlaybackError(f'start_offset must be ≥ 0 s, got {self.start_offset_s!r}')

    @property
    def first_ns(self) -> int:
        """First log time played, ns."""
        return self.bag_start_ns + int(round(self.start_offset_s * _NS))

    def due_s(self, log_time_ns: int) -> float:
        """Seconds after the playback start at which a message logged at ``log_time_ns`` is due."""
        return (log_time_ns - self.first_ns) / _NS / self.rate

    def bag_time_ns(self, elapsed_s: float) -> int:
        """Bag clock, ns, ``elapsed_s`` wall seconds after the playback start."""
        return self.first_ns + int(round(elapsed_s * self.rate * _NS))
