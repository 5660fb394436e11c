"""Plumbing shared by the node shells: declared parameters, the CAN node's lifetime, guarded
callbacks and a ``main()`` runner.

A node's parameters are a :class:`~jackknife_ros.common.config.Config` dataclass (type, unit,
bounds, default, doc and ``read_only`` per setting, in the node's module).
:func:`declare_parameters` turns it into ROS parameters with full descriptors (type, range,
read-only, description, constraints), checks the values the node was started with, and keeps
checking every later ``set_parameters``: a value outside its bounds, of the wrong type or breaking a
relation is rejected with the reason; an accepted change of a run-time parameter is handed to the
node. ROS imports are allowed here (this is node code, not a core module).
"""
from __future__ import annotations

import array
import contextlib
import math
import sys
from dataclasses import dataclass
from typing import Any, Callable, Iterator, MutableMapping, Sequence, TypeVar

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
    SetParametersResult,
)
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher

from jackknife_ros.can.transport import DEFAULT_UDP_PORT, INTERFACES, CanBusError
from jackknife_ros.common.config import Config, ConfigError, Setting, setting

P = TypeVar('P', bound=Config)

#: s: how long a node process's running thread keeps the GIL while another waits for it (Python's
#: default is 5 ms, half a control period). A CAN receive thread holding a brake answer or demand
#: then waits at most this long for the executor thread (building and publishing the period's
#: topics) instead of up to 5 ms; realtime bench_graph, loaded 2-core machine: periods answered in
#: time 84 % -> 89 % in the same session.
GIL_SWITCH_INTERVAL = 0.0005
#: s: how long an events executor spins before the context is checked for a shutdown.
EVENTS_SPIN_SLICE = 0.1

#: QoS-event callbacks for the nodes' own publishers and subscriptions: none. rclpy's default
#: handlers (two per publisher and subscription) log an incompatible QoS or message type, but the
#: executor builds each into its wait set and polls it on every wake-up: in the one-process
#: lockstep graph the plant's alone were 20 of the 78 entities of each period's wait. An
#: incompatible subscriber of a tool (``ros2 topic echo``, a recorder) reports it at its end, and a
#: node starved of an input reports the input STALE on ``/diagnostics``.
QUIET_PUBLISHER = PublisherEventCallbacks(use_default_callbacks=False)
QUIET_SUBSCRIPTION = SubscriptionEventCallbacks(use_default_callbacks=False)

_ROS_TYPE = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
             'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
             'floats': ParameterType.PARAMETER_DOUBLE_ARRAY, 'ints': ParameterType.PARAMETER_INTEGER_ARRAY,
             'strings': ParameterType.PARAMETER_STRING_ARRAY}
_VALUE_FIELD = {'bool': 'bool_value', 'int': 'integer_value', 'float': 'double_value', 'str': 'string_value',
                'floats': 'double_array_value', 'ints': 'integer_array_value',
                'strings': 'string_array_value'}


class NodeConfigError(ValueError):
    """A node parameter has an unusable value; the message names the node, the parameter, the
    value and what is allowed."""


@dataclass(frozen=True)
class CanParameters(Config):
    """The CAN bus of a node (base of the parameters of every node on the bus)."""

    can_interface: str = setting('virtual', '', 'python-can interface', choices=INTERFACES)
    can_channel: str = setting('', '', "bus name / multicast group / device; empty = the interface's "
                               'default (jackknife, the can.md group, vcan0)')
    can_port: int = setting(DEFAULT_UDP_PORT, '', 'UDP port (udp_multicast only)', ge=1, le=65535)
    can_batch: bool = setting(True, '', "udp_multicast: a send's frames in one datagram")

    def bus_kwargs(self) -> dict[str, Any]:
        """Extra arguments of :class:`~jackknife_ros.can.transport.CanEndpoint` for the interface."""
        return {'port': self.can_port} if self.can_interface == 'udp_multicast' else {}


class CanNode(Node):
    """A node that owns a CAN endpoint (``self.endpoint``, set by the subclass): destroying the
    node stops the endpoint's reader first."""

    endpoint: Any

    def close(self) -> None:
        """Stop the CAN reader (idempotent); the node can then be destroyed."""
        self.endpoint.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _typed(s: Setting, value: Any) -> Any:
    """A parameter value in the declared ROS type (an integer given for a float is accepted)."""
    if s.kind == 'float':
        return float(value)
    if s.kind == 'floats':
        return [float(x) for x in value]
    if s.kind in ('ints', 'strings'):
        return list(value)
    return value


def descriptor(s: Setting) -> ParameterDescriptor:
    """The ROS descriptor of a setting: type, description with unit, constraints, range, read-only."""
    unit = f' [{s.unit}]' if s.unit else ''
    d = ParameterDescriptor(name=s.key, type=_ROS_TYPE[s.kind], description=s.doc + unit,
                            additional_constraints=s.allowed(), read_only=s.read_only)
    lo = s.gt if s.gt is not None else s.ge
    hi = s.lt if s.lt is not None else s.le
    if lo is None and hi is None:
        return d
    if s.kind in ('int', 'ints'):
        # ROS ranges are inclusive: an exclusive integer bound moves by one.
        lo_i = -2 ** 63 if lo is None else int(math.floor(lo)) + (1 if s.gt is not None else 0)
        hi_i = 2 ** 63 - 1 if hi is None else int(math.ceil(hi)) - (1 if s.lt is not None else 0)
        d.integer_range = [IntegerRange(from_value=lo_i, to_value=hi_i, step=1)]
    elif s.kind in ('float', 'floats'):
        # Exclusive float bounds are enforced by the set-parameters check (the reason says so).
        d.floating_point_range = [FloatingPointRange(
            from_value=-sys.float_info.max if lo is None else float(lo),
            to_value=sys.float_info.max if hi is None else float(hi), step=0.0)]
    return d


def _plain(value: Any) -> Any:
    # rclpy hands numeric arrays out as array.array; the schema checks lists.
    return list(value) if isinstance(value, array.array) else value


def _parameter_value(s: Setting, value: Any) -> ParameterValue:
    pv = ParameterValue(type=_ROS_TYPE[s.kind])
    setattr(pv, _VALUE_FIELD[s.kind], _typed(s, value))
    return pv


def declare_parameters(node: Node, cls: type[P], on_change: Callable[[P], None] | None = None) -> P:
    """Declare every setting of ``cls`` as a parameter of ``node`` and return the values.

    The start values (defaults or overrides) are checked against the declaration:
    :class:`NodeConfigError` names the node, the parameter, the value and what is allowed. Later
    ``set_parameters`` calls are checked the same way and rejected with that reason (read-only
    parameters by rclpy); accepted changes go to ``on_change`` as the new ``cls`` instance.
    """
    settings = {s.key: s for s in cls.settings()}
    state: dict[str, Any] = {'declared': False, 'reason': ''}
    name = node.get_name()

    def current() -> dict[str, Any]:
        # A required parameter nobody gave is None here: left out, so the check says it is missing.
        values = {k: _plain(node.get_parameter(k).value) for k in settings}
        return {k: v for k, v in values.items() if v is not None}

    def problem(params: list[Parameter]) -> str:
        for p in params:
            s = settings.get(p.name)
            if s is None or (p.value is None and s.required):
                continue
            why = s.problem(_plain(p.value))
            if why:
                return f'{name}: parameter {p.name!r}: {why}'
        if state['declared']:
            values = current()
            values.update({p.name: _plain(p.value) for p in params if p.name in settings})
            try:
                _config(cls, values, name)
            except NodeConfigError as exc:
                return str(exc)
        return ''

    def on_set(params: list[Parameter]) -> SetParametersResult:
        why = problem(params)
        state['reason'] = why
        return SetParametersResult(successful=not why, reason=why)

    node.add_on_set_parameters_callback(on_set)
    for key, s in settings.items():
        default = list(s.default) if isinstance(s.default, tuple) else s.default
        try:
            # Typed from the value first, so that the check above (not rclpy's type test) speaks
            # to a wrong start value; the full static descriptor is applied right after.
            node.declare_parameter(key, default, ParameterDescriptor(dynamic_typing=True))
        except ParameterException as exc:
            raise NodeConfigError(state['reason'] or f'{name}: parameter {key!r}: {exc}') from None
    cfg = _config(cls, current(), name)
    for key, s in settings.items():
        node.set_descriptor(key, descriptor(s), _parameter_value(s, _plain(node.get_parameter(key).value)))
    state['declared'] = True
    if on_change is not None:
        def post_set(params: list[Parameter]) -> None:
            if any(p.name in settings for p in params):
                on_change(_config(cls, current(), name))
        node.add_post_set_parameters_callback(post_set)
    return cfg


def listened(publisher: Publisher) -> bool:
    """Whether any subscription is matched to ``publisher``: a message for a volatile topic that
    nobody receives need not be built (one that is transient local must be, for late joiners)."""
    return publisher.get_subscription_count() > 0


def guarded(node: Node, counts: MutableMapping[str, int], fn: Callable[..., None]) -> Callable[..., None]:
    """``fn`` wrapped so that no exception reaches the executor: it is counted in
    ``counts['callback_error']`` and logged (throttled); the node reports the count on /diagnostics."""
    def wrapped(*args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - a bad message must not stop the node
            counts['callback_error'] = counts.get('callback_error', 0) + 1
            node.get_logger().error(f'{fn.__name__} failed: {type(exc).__name__}: {exc}',
                                    throttle_duration_sec=1.0)
    wrapped.__name__ = fn.__name__
    return wrapped


def _config(cls: type[P], values: dict[str, Any], node_name: str) -> P:
    try:
        return cls.from_mapping(values, node_name)
    except ConfigError as exc:
        raise NodeConfigError(f'{node_name}: parameter {exc.key!r}: {exc.problem}') from None


@contextlib.contextmanager
def _quiet_interrupts() -> Iterator[None]:
    """While a node is built, a SIGINT that lands inside numba's compiler callbacks is printed by
    Python as an ignored exception with a traceback, although the stop itself works (rclpy shuts
    the context down and the node exits once built). A Ctrl-C during start-up is a stop, not an
    error: keep those reports quiet, everything else reported as usual."""
    previous = sys.unraisablehook

    def hook(info: Any) -> None:
        if not isinstance(info.exc_value, KeyboardInterrupt):
            previous(info)
    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


def run(factory: Callable[[], Node], args: Sequence[str] | None = None, events: bool = False) -> int:
    """Set the GIL switch interval (:data:`GIL_SWITCH_INTERVAL`), initialise rclpy, build the node,
    spin it until SIGINT/SIGTERM or shutdown, clean up. Returns the process exit code (1 on a
    configuration error, printed as one line).

    The executor is single-threaded unless ``events``: rclpy's ``EventsExecutor``, which does not
    rebuild a wait set of every entity on each wake-up and serves subscriptions with less CPU (the
    ``ekf_observer`` process at 100 Hz, ``bench_observer_latency.py``: 28 % of a core against 49 %
    on the same machine). Only a node made of plain subscriptions, publishers and timers may ask
    for it: in these wheels it rejects guard conditions (the CAN endpoints' receive wake-up), fails
    on a callback that takes the message info (the recorder), and under a burst its timers run
    ahead of the waiting subscriptions, which then drop beyond their KEEP_LAST depth
    (``bench/bench_graph.py --executors``, back to back). Its ``spin()`` returns neither on a
    context shutdown nor on SIGTERM (the process stayed up, 25-30 % of a core busy, until
    killed), so it spins in slices of :data:`EVENTS_SPIN_SLICE` and checks the context between
    them. The one-process graph uses it too (:mod:`sim_nodes.graph`)."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    rclpy.init(args=list(args) if args is not None else None)
    node: Node | None = None
    code = 0
    try:
        with _quiet_interrupts():
            node = factory()
        if events:
            executor = EventsExecutor(context=node.context)
            executor.add_node(node)
            while rclpy.ok(context=node.context):
                executor.spin_once(timeout_sec=EVENTS_SPIN_SLICE)
        else:
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, NodeConfigError, CanBusError, OSError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 1
    except Exception:
        # SIGINT while the node was being built (loading its kernels takes seconds) shuts the
        # context down under the constructor, which then fails on it: that is a stop, not a crash.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
