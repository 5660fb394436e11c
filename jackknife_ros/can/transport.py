"""CAN transports for the simulator nodes (spec ``can.md`` "Transports"), on python-can 4.6.

:func:`open_bus` makes a python-can bus; :class:`CanEndpoint` is what a node holds: one bus, one
``can.Notifier`` (python-can ≥ 4.6 allows only one per bus), an own-source-address filter, a bounded
thread-safe receive queue (or a callback), a ``send`` that counts transient bus errors instead of
raising, optional raw logging, and ``close``.

Interfaces:

``virtual``
    In-process only; ordered and reliable. A full receive queue blocks the sender, so every bus gets
    a bounded ``rx_queue_size`` and every send a timeout (``send_timeout``); a timed-out send is
    counted, not raised. ``channel`` is any name shared by the endpoints of one simulated bus.
    An endpoint opened with ``wake`` has no receive thread: a send by another endpoint of the
    channel calls its ``wake()``, and its owner takes the frames with :meth:`CanEndpoint.poll`
    in its own thread (nodes sharing one executor then hand frames over without thread switches
    and without waiting for the GIL).

``udp_multicast``
    Across processes on one host (needs ``msgpack``). Default group is the IPv6 group of can.md,
    ``ff15:7079:7468:6f6e:6465:6d6f:6d63:6173``; if IPv6 multicast cannot be set up, the default
    falls back to python-can's IPv4 group ``239.74.163.2`` (logged). A sender receives its own
    frames (python-can cannot switch that off), so the endpoint drops frames whose J1939 source
    address is one of its own. There is no delivery guarantee under bursts, and the receiver
    stamps frames with its own wall clock: carry simulation time in the payload or by counter
    where it matters. Simulations that must not hear each other need different ``port`` values.

``socketcan``
    The real-Linux choice, e.g. a virtual CAN device::

        sudo modprobe vcan
        sudo ip link add dev vcan0 type vcan
        sudo ip link set vcan0 up
        # then: CanEndpoint('socketcan', 'vcan0', own_addresses={0xFC})

    and ``candump -l vcan0`` to watch it. Not available on the project's build machines; opening
    it there raises :class:`CanBusError` with this hint.

Logging writes every frame this endpoint sends and every frame it accepts, through python-can's
writers chosen by suffix: candump ``.log``, ``.blf``, ``.asc``, ``.csv``.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
import weakref
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import can
import msgpack
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.virtual import VirtualBus

log = logging.getLogger(__name__)


def _fits_channel_field(channel: Any) -> bool:
    """Whether a log format with a 16-bit channel number can store ``channel`` as python-can
    converts it (None: the file's default channel)."""
    if channel is None:
        return True
    number = can.util.channel2int(channel)
    return number is not None and 0 <= number <= 0xFFFF

INTERFACES = ('virtual', 'udp_multicast', 'socketcan')
DEFAULT_VIRTUAL_CHANNEL = 'jackknife'
DEFAULT_UDP_GROUP = 'ff15:7079:7468:6f6e:6465:6d6f:6d63:6173'   # can.md default (IPv6)
FALLBACK_UDP_GROUP_IPV4 = '239.74.163.2'                        # python-can's IPv4 default
DEFAULT_UDP_PORT = 43113
DEFAULT_SOCKETCAN_CHANNEL = 'vcan0'
LOG_SUFFIXES = ('.log', '.blf', '.asc', '.csv')

_VCAN_HINT = ('SocketCAN needs Linux with the device up, e.g. `sudo modprobe vcan; sudo ip link add '
              'dev vcan0 type vcan; sudo ip link set vcan0 up`; use interface "virtual" (one process) '
              'or "udp_multicast" (several processes) where that is not possible')


#: Polled virtual endpoints of this process by channel (a send wakes the others).
_POLLED: dict[str, weakref.WeakSet[CanEndpoint]] = {}
_POLLED_LOCK = threading.Lock()


class CanBusError(RuntimeError):
    """A bus cannot be opened; the message names the interface, the channel and the cause."""


def open_bus(interface: str, channel: str | None = None, *, receive_own_messages: bool = False,
             rx_queue_size: int = 1000, port: int = DEFAULT_UDP_PORT, hop_limit: int = 1,
             **kwargs: Any) -> can.BusABC:
    """Open a python-can bus.

    :param interface: ``'virtual'``, ``'udp_multicast'`` or ``'socketcan'``.
    :param channel: virtual bus name, multicast group, or SocketCAN device; ``None`` = default
        (``'jackknife'``, the can.md IPv6 group with IPv4 fallback, ``'vcan0'``).
    :param receive_own_messages: deliver this bus's own frames back to it (virtual, socketcan).
        ``udp_multicast`` always does, whatever this says; filter by source address.
    :param rx_queue_size: bound of the virtual bus's receive queue (frames).
    :param port, hop_limit: udp_multicast only.
    :param kwargs: passed to ``can.Bus`` (e.g. ``preserve_timestamps`` for virtual).
    :raises ValueError: unknown interface. :raises CanBusError: the bus cannot be opened.
    """
    if interface == 'virtual':
        if rx_queue_size < 1:
            raise ValueError('rx_queue_size must be >= 1: an unbounded virtual queue can grow without '
                             'limit and a full one blocks its senders')
        ch = channel or DEFAULT_VIRTUAL_CHANNEL
        return _bus(interface, ch, receive_own_messages=receive_own_messages,
                    rx_queue_size=rx_queue_size, **kwargs)
    if interface == 'udp_multicast':
        group = channel or DEFAULT_UDP_GROUP
        try:
            bus = _bus(interface, group, port=port, hop_limit=hop_limit, **kwargs)
        except CanBusError as exc:
            if channel is not None:
                raise
            log.warning('IPv6 multicast group %s unusable (%s); falling back to IPv4 group %s',
                        DEFAULT_UDP_GROUP, exc.__cause__ or exc, FALLBACK_UDP_GROUP_IPV4)
            group = FALLBACK_UDP_GROUP_IPV4
            bus = _bus(interface, group, port=port, hop_limit=hop_limit, **kwargs)
        # python-can leaves this 'unknown'; say which group the fallback chose
        bus.channel_info = f'udp_multicast [{group}]:{port}'
        return bus
    if interface == 'socketcan':
        try:
            return _bus(interface, channel or DEFAULT_SOCKETCAN_CHANNEL,
                        receive_own_messages=receive_own_messages, **kwargs)
        except CanBusError as exc:
            raise CanBusError(f'{exc}. {_VCAN_HINT}') from exc.__cause__
    raise ValueError(f'unknown CAN interface {interface!r} (use one of {", ".join(INTERFACES)})')


def _bus(interface: str, channel: str, **kwargs: Any) -> can.BusABC:
    try:
        if interface == 'udp_multicast':
            return BatchingUdpMulticastBus(channel=channel, **kwargs)
        if interface == 'virtual':
            return CopyingVirtualBus(channel=channel, **kwargs)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ImportError) as exc:
        raise CanBusError(f'cannot open CAN interface {interface!r} channel {channel!r}: '
                          f'{type(exc).__name__}: {exc}') from exc


class CopyingVirtualBus(VirtualBus):
    """python-can's ``virtual`` bus, its receivers' copies made directly.

    One channel with python-can's own virtual buses (a stock ``can.Bus(interface='virtual')`` on
    the same channel name sees every frame, and this bus every one of theirs); only ``send`` differs:
    python-can hands each receiver a ``copy.deepcopy`` of the frame, which went through the
    generic copy protocol for the data bytes and was about a tenth of the one-process lockstep
    graph's CAN time (13 frames per period). Here each copy is a new :class:`can.Message` with the
    same fields and its own copy of the data, the receiver's ``timestamp``, ``channel`` and
    ``is_rx`` set as python-can sets them.
    """

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            own = bus_queue is self.queue
            if own and not self.receive_own_messages:
                continue
            copy = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                               is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                               is_error_frame=msg.is_error_frame, channel=self.channel_id, dlc=msg.dlc,
                               data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=not own,
                               bitrate_switch=msg.bitrate_switch,
                               error_state_indicator=msg.error_state_indicator, check=False)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError('Could not send message to one or more recipients')


def _frame_map(msg: can.Message) -> dict[str, Any]:
    """The map python-can's udp_multicast puts in a datagram for one frame (its ``pack_message``)."""
    return {'timestamp': msg.timestamp, 'arbitration_id': msg.arbitration_id,
            'is_extended_id': msg.is_extended_id, 'is_remote_frame': msg.is_remote_frame,
            'is_error_frame': msg.is_error_frame, 'channel': msg.channel, 'dlc': msg.dlc,
            'data': msg.data, 'is_fd': msg.is_fd, 'bitrate_switch': msg.bitrate_switch,
            'error_state_indicator': msg.error_state_indicator}


class BatchingUdpMulticastBus(UdpMulticastBus):
    """python-can's ``udp_multicast`` bus that also sends and receives several frames per datagram.

    A batch datagram is a msgpack array of the maps python-can packs for single frames; a receiver
    hands its frames out one by one, each with the datagram's receive timestamp. Single-frame
    datagrams (python-can's format) are sent for one frame and read as python-can reads them.
    """

    #: Datagram payload limit, bytes: python-can's receiver reads at most 4096 bytes per datagram.
    MAX_DATAGRAM = 4096

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._backlog: deque[can.Message] = deque()

    def datagrams(self, msgs: list[can.Message]) -> list[tuple[bytes, int]]:
        """``msgs`` packed, in order, into as few datagrams as the size limit allows:
        ``(payload, number of frames)`` each."""
        packed = [msgpack.packb(_frame_map(m), use_bin_type=True) for m in msgs]
        out: list[tuple[bytes, int]] = []
        start, size = 0, 3                          # 3 bytes: the largest array header used here
        for i, p in enumerate(packed + [b'']):
            if i == len(packed) or (i > start and size + len(p) > self.MAX_DATAGRAM):
                chunk = packed[start:i]
                head = b'' if len(chunk) == 1 else msgpack.Packer().pack_array_header(len(chunk))
                out.append((head + b''.join(chunk), len(chunk)))
                start, size = i, 3
            size += len(p)
        return out

    def send_datagram(self, data: bytes, timeout: float | None = None) -> None:
        """Send one payload from :meth:`datagrams`. :raises can.CanError: as :meth:`send`."""
        self._multicast.send(data, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._backlog:
            return self._backlog.popleft(), False
        result = self._multicast.recv(timeout)
        if not result:
            return None, False
        data, _, timestamp = result
        try:
            obj = msgpack.unpackb(data, raw=False)
            maps = obj if isinstance(obj, list) else [obj]
            msgs = [can.Message(check=True, **{**m, 'timestamp': timestamp}) for m in maps]
        except Exception as exc:
            raise can.CanOperationError('could not unpack received datagram') from exc
        if not msgs:
            return None, False
        self._backlog.extend(msgs[1:])
        return msgs[0], False


def source_address(msg: can.Message) -> int | None:
    """J1939 source address of a frame (None for 11-bit frames)."""
    return msg.arbitration_id & 0xFF if msg.is_extended_id else None


@dataclass
class EndpointStats:
    """Transport counters of one endpoint (reset never; read them, e.g. for diagnostics)."""

    sent: int = 0
    received: int = 0
    own_dropped: int = 0
    queue_overflow: int = 0
    send_errors: Counter[str] = field(default_factory=Counter)
    receive_errors: Counter[str] = field(default_factory=Counter)
    callback_errors: int = 0
    log_errors: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {'sent': self.sent, 'received': self.received, 'own_dropped': self.own_dropped,
                'queue_overflow': self.queue_overflow, 'send_errors': dict(self.send_errors),
                'receive_errors': dict(self.receive_errors), 'callback_errors': self.callback_errors,
                'log_errors': self.log_errors}


class _Listener(can.Listener):
    """Runs in the notifier's thread; hands frames to the endpoint and keeps the thread alive."""

    def __init__(self, endpoint: CanEndpoint) -> None:
        self._endpoint = endpoint

    def on_message_received(self, msg: can.Message) -> None:
        self._endpoint._on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self._endpoint.stats.receive_errors[type(exc).__name__] += 1
        log.debug('CAN receive error: %s', exc)
        # A bus that fails on every recv would otherwise spin the reader thread.
        time.sleep(0.01)

    def stop(self) -> None:
        pass


class CanEndpoint:
    """A node's connection to the bus.

    :param interface, channel: see :func:`open_bus` (ignored when ``bus`` is given).
    :param own_addresses: J1939 source addresses this node sends as; frames from them are dropped
        on receipt (``stats.own_dropped``): on udp_multicast a sender hears itself.
    :param on_message: if given, called in the notifier thread (or in :meth:`poll`) with every
        accepted frame, and nothing is queued. An exception in it is counted, not propagated.
    :param wake: ``virtual`` only: no notifier thread; ``wake()`` is called in the sender's
        thread, after its frames are on the bus, when another endpoint of this process sends on
        the channel, and :meth:`poll` takes the frames (from ``wake`` itself, or later, e.g. from
        an executor that ``wake`` signalled).
    :param queue_size: receive queue bound; when full the *oldest* frame goes
        (``stats.queue_overflow``): a controller wants the newest data.
    :param send_timeout: per-frame send timeout, s (a full virtual queue, a busy socket).
    :param batch: send the frames of one :meth:`send` call together where the bus can
        (udp_multicast: one datagram); ``False`` = one datagram per frame, python-can's format.
    :param log_path: candump ``.log``, ``.blf``, ``.asc`` or ``.csv`` file to record traffic to.
    :param bus: an already opened bus to own instead of opening one.
    :param bus_kwargs: passed to :func:`open_bus` (``port``, ``rx_queue_size``, ...).

    Thread safety: ``send``, ``receive`` and ``drain`` may be called from any thread.
    """

    def __init__(self, interface: str = 'virtual', channel: str | None = None, *,
                 own_addresses: Iterable[int] = (),
                 on_message: Callable[[can.Message], None] | None = None,
                 wake: Callable[[], None] | None = None,
                 queue_size: int = 1000, send_timeout: float = 0.01, batch: bool = True,
                 log_path: str | Path | None = None, bus: can.BusABC | None = None,
                 **bus_kwargs: Any) -> None:
        if queue_size < 1:
            raise ValueError('queue_size must be >= 1')
        self.own_addresses = frozenset(int(a) for a in own_addresses)
        for a in self.own_addresses:
            if not 0 <= a <= 0xFD:
                raise ValueError(f'{a:#x} is not a J1939 node source address (0x00-0xFD)')
        self.stats = EndpointStats()
        self.send_timeout = float(send_timeout)
        self._on_message = on_message
        self._queue: deque[can.Message] = deque(maxlen=queue_size)
        self._ready = threading.Condition()
        self._log_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._writer: can.Listener | None = None
        self._closed = False
        self._numbered_log = False
        if log_path is not None:
            suffix = Path(log_path).suffix.lower()
            if suffix not in LOG_SUFFIXES:
                raise ValueError(f'{log_path}: log format must be one of {", ".join(LOG_SUFFIXES)}')
            self._writer = can.Logger(str(log_path))
            # BLF and ASC store a channel number: python-can takes the trailing digits of a channel
            # name, and a name ending in a long number (a virtual bus named by a UUID, an address)
            # overflows the field — the writer raised and the frame was lost. Such frames go to the
            # file's default channel instead (_log).
            self._numbered_log = suffix in ('.blf', '.asc')
        try:
            self.bus = bus if bus is not None else open_bus(interface, channel, **bus_kwargs)
        except BaseException:
            if self._writer is not None:
                self._writer.stop()
            raise
        self._batched = batch and isinstance(self.bus, BatchingUdpMulticastBus)
        self._virtual = isinstance(self.bus, VirtualBus)
        self._channel = str(self.bus.channel_info)
        self.notifier: can.Notifier | None = None
        self._wake = wake
        self._due = 0               # frames sent to this polled endpoint and not yet polled
        if wake is None:
            self.notifier = can.Notifier(self.bus, [_Listener(self)], timeout=0.1)
        elif not self._virtual:
            self.bus.shutdown()
            raise ValueError('wake (a polled endpoint) needs the virtual interface: other buses are '
                             'read by a receive thread')
        else:
            with _POLLED_LOCK:
                _POLLED.setdefault(self._channel, weakref.WeakSet()).add(self)

    # -- receive -----------------------------------------------------------------------------
    def _on_frame(self, msg: can.Message) -> None:
        if msg.is_extended_id and (msg.arbitration_id & 0xFF) in self.own_addresses:
            self.stats.own_dropped += 1
            return
        self._log(msg)              # before the count: whoever sees the count finds the frame logged
        self.stats.received += 1
        if self._on_message is not None:
            try:
                self._on_message(msg)
            except Exception:  # a node's bug must not kill the bus reader
                self.stats.callback_errors += 1
                log.exception('CAN on_message callback failed')
            return
        with self._ready:
            if len(self._queue) == self._queue.maxlen:
                self.stats.queue_overflow += 1
            self._queue.append(msg)
            self._ready.notify()

    def poll(self) -> int:
        """Take the frames other endpoints of this process had sent to this one when the call
        began (filtered and handed on as by the receive thread); returns how many were read.
        Frames sent meanwhile — e.g. answers to what ``on_message`` sent — wait for the next
        call, so one poll is one round of the exchange. For an endpoint opened with ``wake``."""
        with self._ready:
            due, self._due = self._due, 0
        n = 0
        while n < due and not self._closed:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError) as exc:
                self.stats.receive_errors[type(exc).__name__] += 1
                break
            if msg is None:
                break
            n += 1
            self._on_frame(msg)
        return n

    def receive(self, timeout: float | None = 0.0) -> can.Message | None:
        """Oldest queued frame, waiting up to ``timeout`` s (None = forever); None if none came."""
        with self._ready:
            if not self._queue and timeout != 0.0:
                self._ready.wait_for(lambda: bool(self._queue) or self._closed, timeout)
            return self._queue.popleft() if self._queue else None

    def drain(self, max_messages: int | None = None) -> list[can.Message]:
        """All queued frames (or the oldest ``max_messages``), without waiting."""
        with self._ready:
            n = len(self._queue) if max_messages is None else min(max_messages, len(self._queue))
            return [self._queue.popleft() for _ in range(n)]

    # -- send --------------------------------------------------------------------------------
    def send(self, msgs: can.Message | Iterable[can.Message]) -> int:
        """Send one frame or several in order; returns how many went out.

        Never raises on a bus error (a full virtual queue, a socket error, a closed endpoint):
        each frame that did not go out is counted in ``stats.send_errors`` by exception type.
        """
        batch = [msgs] if isinstance(msgs, can.Message) else list(msgs)
        sent: list[can.Message] = []
        with self._send_lock:
            if self._closed:
                self.stats.send_errors['closed'] += len(batch)
                return 0
            if self._batched and len(batch) > 1:
                start = 0
                for data, n in self.bus.datagrams(batch):
                    try:
                        self.bus.send_datagram(data, timeout=self.send_timeout)
                        sent += batch[start:start + n]
                    except (can.CanError, OSError) as exc:
                        self.stats.send_errors[type(exc).__name__] += n
                    start += n
            else:
                for msg in batch:
                    try:
                        self.bus.send(msg, timeout=self.send_timeout)
                    except (can.CanError, OSError) as exc:
                        self.stats.send_errors[type(exc).__name__] += 1
                        continue
                    sent.append(msg)
            self.stats.sent += len(sent)
            if self._writer is not None:
                for msg in sent:
                    self._log(can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id,
                                          is_extended_id=msg.is_extended_id, dlc=msg.dlc,
                                          data=msg.data, is_rx=False, channel=msg.channel))
        if sent and self._virtual:
            self._wake_peers(len(sent))
        return len(sent)

    def _wake_peers(self, n: int) -> None:
        with _POLLED_LOCK:
            peers = [p for p in _POLLED.get(self._channel, ()) if p is not self]
        for p in peers:
            with p._ready:
                p._due += n
            p._wake()

    def _log(self, msg: can.Message) -> None:
        if self._writer is None:
            return
        with self._log_lock:
            if self._writer is None:
                return
            if self._numbered_log and not _fits_channel_field(msg.channel):
                msg = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                  is_extended_id=msg.is_extended_id, dlc=msg.dlc, data=msg.data,
                                  is_rx=msg.is_rx, channel=None)
            try:
                self._writer.on_message_received(msg)
            except Exception:  # a full disk must not stop the node
                self.stats.log_errors += 1

    # -- lifetime ----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the notifier, shut the bus down and close the log file. Idempotent."""
        if self._closed:
            return
        with self._send_lock:
            self._closed = True
        if self.notifier is not None:
            self.notifier.stop(timeout=2.0)
        with _POLLED_LOCK:
            peers = _POLLED.get(self._channel)
            if peers is not None:
                peers.discard(self)
                if not peers:
                    del _POLLED[self._channel]
        try:
            self.bus.shutdown()
        except (can.CanError, OSError) as exc:
            log.warning('CAN bus shutdown failed: %s', exc)
        with self._log_lock:
            if self._writer is not None:
                self._writer.stop()
                self._writer = None
        with self._ready:
            self._ready.notify_all()

    # The closable-resource protocol (closed, context manager), the same in each such class.
    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> CanEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
