"""``config/j1939.dbc`` as the codec needs it: frame and signal layouts, lookups, raw value screening.

The DBC holds the layouts; this module adds what a DBC cannot say: which raw values a J1939 signal
reserves ("not available" all ones, "error" 0xFE.., 2-bit ``10``, 4-bit ``1110``, measured values
above 0xFA..) and the SI factor of each DBC unit. cantools decodes such raw values as ordinary
numbers, so every signal is screened raw (``scaling=False``) before it is scaled.

Raw values go into and out of the payload through :meth:`FrameLayout.pack` / :meth:`FrameLayout.unpack`:
every J1939 signal is an unsigned little-endian integer (checked when the DBC loads), so a frame is
one integer, each signal a shift and a mask, and the unused bits ones — what cantools'
``encode(..., scaling=False, padding=True)`` and ``decode(..., scaling=False)`` do, at a fraction of
their cost (they run for every frame of every control period).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import cantools

from jackknife_ros.can.groups import (
    ABS_STATUS_FRAMES,
    APPLIED_FRAMES,
    DM1_FRAMES,
    HRW_FRAMES,
    INTERVENTION_FRAMES,
    MODULATOR_COMMAND_FRAMES,
    SINGLE_FRAMES,
    WHEEL_SPEED_FRAMES,
)
from jackknife_ros.can.health import ERROR_VALUE, NOT_AVAILABLE, RESERVED_VALUE
from jackknife_ros.can.ids import KMH, unpack_id
from jackknife_ros.common.config import ConfigError
from jackknife_ros.common.paths import config_dir

#: DBC unit -> factor to SI.
SI_FACTOR = {'': 1.0, 'km/h': KMH, 'kPa': 1.0e3, '%': 1.0e-2, 'rad': 1.0, 'rad/s': 1.0,
             'm/s2': 1.0, 'N.m': 1.0}

MEASURED, STATE, DISCRETE, PLAIN = 'measured', 'state', 'discrete', 'plain'


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """One signal: its J1939 kind (measured, 2-bit state, 4-bit discrete, plain), scaling and the
    raw range its DBC minimum/maximum allow."""

    name: str
    kind: str
    length: int
    scale: float
    offset: float
    si: float          # SI per DBC unit
    raw_min: int
    raw_max: int


@dataclass(frozen=True, slots=True)
class FrameLayout:
    """One DBC message with its identifier split up and its signals classified."""

    name: str
    message: Any       # cantools Message
    frame_id: int      # 29-bit id as sent (with the DBC's priority)
    pgn: int
    source: int
    length: int
    period: float | None
    signals: tuple[SignalLayout, ...]
    by_name: Mapping[str, SignalLayout]
    counter: str | None
    checksum: str | None
    #: ``(signal name, start bit, mask)`` per signal, start bit counted from byte 1 bit 1 (LSB first).
    bits: tuple[tuple[str, int, int], ...]
    #: The payload's unused bits as ones (J1939 fills what no signal uses with ones).
    padding: int

    def pack(self, raw: Mapping[str, int]) -> bytearray:
        """Payload from the raw value of every signal (bits beyond a signal's length are dropped).
        :raises KeyError: a signal is missing."""
        word = self.padding
        for name, start, mask in self.bits:
            word |= (raw[name] & mask) << start
        return bytearray(word.to_bytes(self.length, 'little'))

    def unpack(self, data: bytes) -> dict[str, int]:
        """Raw signal values of a payload of :attr:`length` bytes."""
        word = int.from_bytes(data, 'little')
        return {name: (word >> start) & mask for name, start, mask in self.bits}


def _signal_kind(name: str, length: int, message: str) -> str:
    if name in (f'{message}_Counter', f'{message}_Checksum') or name.startswith('DTC'):
        return PLAIN
    if length == 2:
        return STATE
    if length == 4:
        return DISCRETE
    if length >= 8:
        return MEASURED
    return PLAIN


def _measured_raw_limit(length: int) -> int:
    """Largest valid raw value of an n-bit measured parameter (0xFA, 0xFAFF, ...)."""
    return ((0xFA + 1) << (length - 8)) - 1


class J1939Database:
    """``config/j1939.dbc`` (or another DBC with the same message names) plus lookup tables.

    Frames are looked up by identifier *without* the priority bits (J1939 receivers ignore
    priority), i.e. by PGN, destination and source address.
    """

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else config_dir() / 'j1939.dbc'
        src = str(self.path)
        try:
            self.db = cantools.database.load_file(str(self.path), strict=True)
        except FileNotFoundError as exc:
            raise ConfigError(src, '<file>', 'DBC file not found') from exc
        except Exception as exc:  # cantools raises several parser error types
            raise ConfigError(src, '<file>', f'cannot load DBC: {exc}') from exc
        self._layouts: dict[str, FrameLayout] = {}
        self._by_key: dict[int, FrameLayout] = {}
        for m in self.db.messages:
            layout = self._make_layout(src, m)
            self._layouts[m.name] = layout
            twin = self._by_key.setdefault(layout.frame_id & 0x03FFFFFF, layout)
            if twin is not layout:
                raise ConfigError(src, m.name, f'same PGN, destination and source as {twin.name}')
        control = list(MODULATOR_COMMAND_FRAMES.values()) + ['BrakeDemand'] + list(INTERVENTION_FRAMES)
        needed = (list(WHEEL_SPEED_FRAMES) + list(APPLIED_FRAMES) + control
                  + list(ABS_STATUS_FRAMES.values()) + list(HRW_FRAMES.values())
                  + list(DM1_FRAMES.values()) + list(SINGLE_FRAMES))
        for name in needed:
            if name not in self._layouts:
                raise ConfigError(src, name, 'message missing from the DBC')
        for name in control:
            lay = self._layouts[name]
            c, k = lay.by_name.get(lay.counter or ''), lay.by_name.get(lay.checksum or '')
            if c is None or k is None:
                raise ConfigError(src, name, 'control frame needs <name>_Counter and <name>_Checksum')
            if (lay.message.get_signal_by_name(c.name).start, c.length) != (56, 4) or \
                    (lay.message.get_signal_by_name(k.name).start, k.length) != (60, 4):
                raise ConfigError(src, name, 'counter must be byte 8 bits 1-4, checksum bits 5-8')

    @staticmethod
    def _make_layout(src: str, m: Any) -> FrameLayout:
        if not m.is_extended_frame:
            raise ConfigError(src, m.name, 'J1939 frames need 29-bit ids (0x80000000 set)')
        if m.protocol != 'j1939':
            raise ConfigError(src, m.name, 'message must be marked VFrameFormat = J1939PG')
        ident = unpack_id(m.frame_id)
        sigs = []
        for s in m.signals:
            key = f'{m.name}.{s.name}'
            if s.byte_order != 'little_endian' or s.is_signed or s.is_float:
                raise ConfigError(src, key, 'J1939 signals are unsigned little-endian integers')
            unit = s.unit or ''
            if unit not in SI_FACTOR:
                raise ConfigError(src, key, f'unit {unit!r} has no SI conversion '
                                            f'(known: {", ".join(sorted(SI_FACTOR))})')
            kind = _signal_kind(s.name, s.length, m.name)
            scale, offset = float(s.scale), float(s.offset)
            lo = s.minimum if s.minimum is not None else offset
            hi = s.maximum if s.maximum is not None else ((1 << s.length) - 1) * scale + offset
            raw_min = max(0, math.ceil((lo - offset) / scale - 1e-9))
            raw_max = min((1 << s.length) - 1, math.floor((hi - offset) / scale + 1e-9))
            if kind == MEASURED and raw_max > _measured_raw_limit(s.length):
                raise ConfigError(src, key, f'maximum {hi:g} {unit} reaches raw {raw_max:#x}, into '
                                            f'the J1939 reserved/error/not-available range')
            sigs.append(SignalLayout(s.name, kind, s.length, scale, offset, SI_FACTOR[unit],
                             raw_min, raw_max))
        by_name = {s.name: s for s in sigs}
        bits = tuple((s.name, s.start, (1 << s.length) - 1) for s in m.signals)
        used = 0
        for _, start, mask in bits:
            if used & (mask << start) or start + mask.bit_length() > 8 * m.length:
                raise ConfigError(src, m.name, 'signals overlap or run past the payload')
            used |= mask << start
        padding = ((1 << 8 * m.length) - 1) & ~used
        counter = f'{m.name}_Counter' if f'{m.name}_Counter' in by_name else None
        checksum = f'{m.name}_Checksum' if f'{m.name}_Checksum' in by_name else None
        period = m.cycle_time / 1000.0 if m.cycle_time else None
        return FrameLayout(m.name, m, m.frame_id, ident.pgn, ident.source, m.length, period,
                       tuple(sigs), by_name, counter, checksum, bits, padding)

    def layout(self, name: str) -> FrameLayout:
        try:
            return self._layouts[name]
        except KeyError:
            raise ValueError(f'no frame {name!r} in {self.path}') from None

    def lookup(self, arbitration_id: int) -> FrameLayout | None:
        """The DBC frame with exactly this identifier (priority ignored), if any."""
        return self._by_key.get(arbitration_id & 0x03FFFFFF)

    def group_names(self, pgn: int) -> tuple[str, ...]:
        """Names of the DBC frames of parameter group ``pgn`` (any sender or destination)."""
        return tuple(n for n, lay in self._layouts.items() if lay.pgn == pgn)

    @property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(self._layouts)

    def period(self, name: str) -> float | None:
        """Nominal cycle time of a frame, s (DBC ``GenMsgCycleTime``)."""
        return self.layout(name).period

    def frames_from(self, source: int) -> tuple[str, ...]:
        """Names of the frames the given source address sends (for :meth:`FrameHealth.expect`)."""
        return tuple(n for n, lay in self._layouts.items() if lay.source == source)


@lru_cache(maxsize=8)
def _cached_database(path: str | None) -> J1939Database:
    return J1939Database(path)


def load_database(path: str | Path | None = None) -> J1939Database:
    """The project DBC (or ``path``), loaded once per process."""
    return _cached_database(None if path is None else str(Path(path).resolve()))


def frames_from(source: int) -> tuple[str, ...]:
    """Names of the frames ``source`` sends in the project DBC."""
    return load_database().frames_from(source)


# --------------------------------------------------------------------------------------------------
# Raw value screening

def screen(sig: SignalLayout, raw: int) -> tuple[Any, str | None]:
    """Raw bus value -> (domain value, issue). Domain value is SI float, bool or raw int."""
    kind = sig.kind
    if kind == MEASURED:
        top = raw >> (sig.length - 8)
        if top == 0xFF:
            return None, NOT_AVAILABLE
        if top == 0xFE:
            return None, ERROR_VALUE
        if top > 0xFA or raw < sig.raw_min or raw > sig.raw_max:
            return None, RESERVED_VALUE
        return (raw * sig.scale + sig.offset) * sig.si, None
    if kind == STATE:
        if raw == 3:
            return None, NOT_AVAILABLE
        if raw == 2:
            return None, ERROR_VALUE
        return raw == 1, None
    if kind == DISCRETE:
        if raw == 15:
            return 15, NOT_AVAILABLE
        if raw == 14:
            return 14, ERROR_VALUE
        if raw < sig.raw_min or raw > sig.raw_max:
            return 14, RESERVED_VALUE
        return raw, None
    return raw, None

