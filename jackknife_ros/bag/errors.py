"""Errors raised by the bag module; every one is a :class:`BagError`."""
from __future__ import annotations


class BagError(Exception):
    """Base class of every error the bag module raises on purpose."""


class BagWriteError(BagError):
    """The writer was used wrongly: unknown topic, closed writer, invalid timestamp or QoS."""


class BagUnreadableError(BagError):
    """The file holds nothing that can be recovered (not MCAP, empty, or no readable record)."""


class DefinitionNotFoundError(BagError):
    """No ``.msg``/``.idl`` file (or type description) for a message type on the search path."""


class DecodeError(BagError):
    """Serialized CDR bytes could not be decoded with the given message definition."""
