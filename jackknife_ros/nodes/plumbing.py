"""Plumbing shared by the jackknife_ros node shells: typed parameters and a ``main()`` runner.

ROS imports are allowed here (this is node code, not a core module).
"""
from __future__ import annotations

import math
import sys
from typing import Any, Callable, Sequence

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from jackknife_ros.can.transport import CanBusError
from jackknife_ros.common.config import ConfigError


class NodeConfigError(ValueError):
    """A node parameter has an unusable value; the message names the parameter."""


def declare(node: Node, name: str, default: Any, description: str) -> Any:
    """Declare a parameter with a description (shown by ``ros2 param describe``) and return its value."""
    node.declare_parameter(name, default, ParameterDescriptor(description=description))
    return node.get_parameter(name).value


def positive(name: str, value: Any) -> float:
    """``value`` as a finite positive float, else :class:`NodeConfigError` naming ``name``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise NodeConfigError(f'parameter {name!r} must be a positive number, got {value!r}')
    return x


def choice(name: str, value: Any, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise NodeConfigError(f'parameter {name!r} must be one of {", ".join(allowed)}; got {value!r}')
    return str(value)


def run(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Initialise rclpy, build the node, spin it on a single-threaded executor until SIGINT/SIGTERM
    or shutdown, clean up. Returns the process exit code (1 on a configuration error)."""
    rclpy.init(args=list(args) if args is not None else None)
    node: Node | None = None
    code = 0
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, NodeConfigError, CanBusError, FileNotFoundError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
