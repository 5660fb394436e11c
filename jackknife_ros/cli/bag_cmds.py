"""``jackknife bag info`` and ``jackknife replay``: look into a recorded bag, run the observer on it.

Neither needs ROS: the bag is read with :mod:`jackknife_ros.bag` and replayed with
:mod:`jackknife_ros.evaluation.replay`. Both say ``partial: true`` (exit status 3) when the bag is
damaged, cut or was never closed, and name the log-time ranges in which data was lost.
"""
from __future__ import annotations

import argparse
from typing import Any

from jackknife_ros.cli import CommandError, add_json_flag


def bag_info(path: str, quick: bool = False) -> dict[str, Any]:
    """Topics, message counts, time span and the recovery report of a bag (file or directory).

    Every chunk is decompressed and CRC-checked first, unless ``quick`` (then an intact summary
    gives status ``unverified``, never ``complete``).
    """
    import yaml

    from jackknife_ros.bag import BagError, BagReader
    try:
        with BagReader(path) as r:
            if not quick:
                r.verify()
            topics: dict[str, Any] = {}
            for name in sorted(r.topics):
                info = r.topics[name]
                try:
                    qos = yaml.safe_load(info.offered_qos_profiles) if info.offered_qos_profiles \
                        else []
                except yaml.YAMLError as exc:
                    qos = f'unreadable offered_qos_profiles: {exc}'
                topics[name] = {'type': info.msg_type, 'message_count': info.message_count,
                                'serialization_format': info.serialization_format,
                                'type_hash': info.type_hash, 'offered_qos_profiles': qos}
            start, end = r.start_time_ns, r.end_time_ns
            rep = r.recovery
            result: dict[str, Any] = {
                'path': str(r.path), 'status': rep.status, 'partial': rep.partial,
                'lost_time_ranges_s': rep.lost_ranges_s(start),
                'profile': r.profile, 'library': r.library,
                'message_count': r.message_count,
                'start_time_ns': start, 'end_time_ns': end,
                'duration_s': (end - start) / 1e9 if start is not None and end is not None else 0.0,
                'topics': topics,
                'recovery': rep.as_dict(start),
            }
    except BagError as exc:
        raise CommandError(str(exc)) from None
    return result


def replay_report(path: str, vehicle: str, observer_config: str | None,
                  time_source: str, order: str = 'time') -> dict[str, Any]:
    """The observer over a bag: warnings, modes, and hitch-angle error against ``/truth/hitch``."""
    from jackknife_ros.bag import BagError
    from jackknife_ros.evaluation.replay import replay_observer
    from jackknife_ros.common.config import ConfigError
    from jackknife_ros.vehicle.params import load_vehicle
    try:
        params = load_vehicle(vehicle)
        result = replay_observer(path, params, observer_config, time_source=time_source,
                                 order=order)
    except (BagError, ConfigError) as exc:
        raise CommandError(str(exc)) from None
    if not result.t.size:
        raise CommandError(f'{path}: no IMU message could be read, nothing to replay')
    out = {'vehicle': params.name}
    out.update(result.summary())
    return out


# argparse registration: the same shape in every *_cmds module by design.
def register(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser('bag', help='inspect a recorded MCAP bag',
                       description='Recorded rosbag2-compatible MCAP bags (no ROS needed).')
    bsub = b.add_subparsers(dest='bag_command', metavar='BAG_COMMAND', required=True)
    i = bsub.add_parser('info', help='topics, counts, duration and recovery report of a bag',
                        description='Topics, message counts, time span and status: complete '
                                    '(every chunk decompressed and CRC-checked) or partial (what '
                                    'could be recovered, and the time ranges lost; exit status '
                                    '3).')
    i.add_argument('path', help='.mcap file or rosbag2 bag directory')
    i.add_argument('--quick', action='store_true',
                   help='trust an intact summary without checking the chunks (status unverified)')
    add_json_flag(i)
    i.set_defaults(func=lambda a: bag_info(a.path, a.quick))

    r = sub.add_parser('replay', help='run the hitch observer offline over a recorded bag',
                       description='Rebuild the observer input from /vehicle/imu, /vehicle/steering '
                                   'and /vehicle/wheel_speeds, run the EKF and warning over it and, '
                                   'when the bag has /truth/hitch, score the hitch-angle estimate.')
    r.add_argument('path', help='.mcap file or rosbag2 bag directory')
    r.add_argument('--vehicle-model', default='half_gvw',
                   help='vehicle the observer assumes (YAML path or name in config/)')
    r.add_argument('--observer-config', default=None,
                   help='observer tuning YAML (default config/observer.yaml)')
    r.add_argument('--time-source', choices=('header', 'log'), default='header',
                   help='frame times from message stamps (header) or recorder receive times (log)')
    r.add_argument('--order', choices=('time', 'receive'), default='time',
                   help='sort messages by that time (time) or keep the order received (receive)')
    add_json_flag(r)
    r.set_defaults(func=lambda a: replay_report(a.path, a.vehicle_model, a.observer_config,
                                                a.time_source, a.order))
