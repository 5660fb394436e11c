"""The CAN endpoint of a simulator node: threads where the bus needs them, none where it does not."""
from __future__ import annotations

from typing import Callable, Iterable

import can
from rclpy.node import Node

from jackknife_ros.can.transport import CanEndpoint


def open_endpoint(node: Node, interface: str, channel: str, port: int, own_addresses: Iterable[int],
                  on_message: Callable[[can.Message], None], batch: bool, *,
                  answer_in_sender: bool = False) -> CanEndpoint:
    """``udp_multicast``/``socketcan``: ``on_message`` runs in the endpoint's receive thread.
    ``virtual``: no thread; a peer's send triggers a guard condition of ``node`` and its executor
    polls the endpoint, so ``on_message`` runs in the executor thread — or, with
    ``answer_in_sender`` (a node that only reacts to frames, like a brake controller answering
    demands), right away in the sender's call, which saves an executor round per exchange.

    :param channel: empty = the interface's default. :param port: udp_multicast only.
    :param batch: udp_multicast: the frames of one send in one datagram.
    :raises CanBusError: the bus cannot be opened.
    """
    if interface != 'virtual':
        kwargs = {'port': port} if interface == 'udp_multicast' else {}
        return CanEndpoint(interface, channel or None, own_addresses=own_addresses, on_message=on_message,
                           batch=batch, **kwargs)
    endpoint: CanEndpoint | None = None

    def poll() -> None:
        if endpoint is not None:
            endpoint.poll()
    wake = poll if answer_in_sender else node.create_guard_condition(poll).trigger
    endpoint = CanEndpoint(interface, channel or None, own_addresses=own_addresses, on_message=on_message,
                           wake=wake)
    return endpoint
