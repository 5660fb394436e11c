"""The CAN endpoint of a simulator node: threads where the bus needs them, none where it does not."""
from __future__ import annotations

from typing import Callable, Iterable

import can
from rclpy.node import Node
from std_msgs.msg import Empty

from jackknife_ros.can.transport import CanEndpoint
from jackknife_ros.nodes.plumbing import QUIET_PUBLISHER, QUIET_SUBSCRIPTION

#: Node-private hidden topic (``ros2 topic list`` and bag recorders skip it) by which a peer's
#: send on a ``virtual`` bus wakes the node's executor.
WAKE_TOPIC = '~/_can_wake'


def open_endpoint(node: Node, interface: str, channel: str, port: int, own_addresses: Iterable[int],
                  on_message: Callable[[can.Message], None], batch: bool, *,
                  answer_in_sender: bool = False) -> CanEndpoint:
    """``udp_multicast``/``socketcan``: ``on_message`` runs in the endpoint's receive thread.
    ``virtual``: no thread; a peer's send publishes an empty message on ``node``'s
    :data:`WAKE_TOPIC`, whose subscription polls the endpoint, so ``on_message`` runs in the
    executor thread — or, with ``answer_in_sender`` (a node that only reacts to frames, like a
    brake controller answering demands), right away in the sender's call, which saves an executor
    round per exchange.

    A topic rather than a guard condition: rclpy's ``EventsExecutor`` (which the one-process graph
    spins) takes no guard conditions, and a subscription event is queued behind the messages
    published before it (in-process delivery is synchronous), so the other nodes' callbacks on
    them run first under either executor; a timer, the other choice, fires from the events
    executor's timer thread and let the plant run ahead of the observer until its sensor queues
    overflowed. One wake is outstanding at a time: the frames of several sends are taken by one poll.

    :param channel: empty = the interface's default. :param port: udp_multicast only.
    :param batch: udp_multicast: the frames of one send in one datagram.
    :raises CanBusError: the bus cannot be opened.
    """
    if interface != 'virtual':
        kwargs = {'port': port} if interface == 'udp_multicast' else {}
        return CanEndpoint(interface, channel or None, own_addresses=own_addresses, on_message=on_message,
                           batch=batch, **kwargs)
    endpoint: CanEndpoint | None = None
    if answer_in_sender:
        def wake() -> None:
            if endpoint is not None:
                endpoint.poll()
    else:
        pending = [False]
        signal = Empty()
        publisher = node.create_publisher(Empty, WAKE_TOPIC, 10, event_callbacks=QUIET_PUBLISHER)

        def wake() -> None:
            if not pending[0]:
                pending[0] = True
                publisher.publish(signal)

        def on_wake(_msg: Empty) -> None:
            pending[0] = False         # frames sent while polling (answers to ours) wake again
            if endpoint is not None:
                endpoint.poll()
        node.create_subscription(Empty, WAKE_TOPIC, on_wake, 10, event_callbacks=QUIET_SUBSCRIPTION)
    endpoint = CanEndpoint(interface, channel or None, own_addresses=own_addresses, on_message=on_message,
                           wake=wake)
    return endpoint
