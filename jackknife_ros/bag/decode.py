"""Decode CDR message bytes into Python objects without rclpy (``mcap_ros2.decoder``).

The objects have the message's field names as attributes (``msg.header.stamp.sec``); arrays come
back as lists (``uint8[]`` as ``bytes``). Decoders are built from a ``ros2msg`` schema text, the
bag's own (:meth:`BagReader.decode`) or the installed ``.msg`` files (:func:`decode`), once per
definition: a definition that does not parse (a damaged bag) is one :class:`DecodeError`, raised
for every message of its type without parsing it again.
"""
from __future__ import annotations

import contextlib
import functools
import io
from typing import Any, Callable

from jackknife_ros.bag.definitions import ENCODING_MSG, full_text
from jackknife_ros.bag.errors import DecodeError


@functools.lru_cache(maxsize=256)
def _decoder(msg_type: str, schema_text: str) -> Callable[[bytes], Any] | DecodeError:
    """The decoder, or the error to raise (which lru_cache keeps, where it would not cache a raise)."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    schema = Schema(id=1, name=msg_type, encoding=ENCODING_MSG, data=schema_text.encode())
    # The parser mcap_ros2 vendors prints every bad line to stderr before raising; the error
    # raised says the same, once.
    with contextlib.redirect_stderr(io.StringIO()):
        try:
            return DecoderFactory().decoder_for('cdr', schema) or DecodeError(
                f'no CDR decoder for {msg_type}')
        except Exception as exc:  # noqa: BLE001 - the parser raises several unrelated types
            return DecodeError(f'the message definition of {msg_type} does not parse '
                               f'(damaged?): {exc}')


def decoder_for(msg_type: str, schema_text: str) -> Callable[[bytes], Any]:
    """The decoder of ``msg_type`` from its ``ros2msg`` text; :class:`DecodeError` if the text
    does not parse."""
    decoder = _decoder(msg_type, schema_text)
    if isinstance(decoder, DecodeError):
        raise DecodeError(str(decoder))   # a fresh one: a raised error keeps its traceback
    return decoder


def decode(msg_type: str, data: bytes, *, schema_text: str | None = None,
           schema_encoding: str = ENCODING_MSG) -> Any:
    """Decode ``data`` (CDR bytes) as ``msg_type`` (``'sensor_msgs/msg/Imu'``).

    ``schema_text`` is the rosbag2 ``ros2msg`` definition (as stored in a bag); by default it is
    built from the installed ``.msg`` files. Raises :class:`DecodeError` when the bytes do not
    decode (truncated, wrong type), when the definition does not parse, and for IDL-only
    definitions, which mcap_ros2 cannot parse.
    """
    if schema_text is None:
        schema_encoding, schema_text = full_text(msg_type)
    if schema_encoding != ENCODING_MSG:
        raise DecodeError(f'{msg_type}: schema encoding {schema_encoding!r} cannot be decoded '
                          f'(only {ENCODING_MSG!r})')
    decoder = decoder_for(msg_type, schema_text)
    try:
        return decoder(bytes(data))
    except Exception as exc:  # noqa: BLE001 - struct.error, IndexError, UnicodeDecodeError, …
        raise DecodeError(f'{len(data)} bytes do not decode as {msg_type}: '
                          f'{type(exc).__name__}: {exc}') from None
