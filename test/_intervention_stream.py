"""Intervention frames a hostile bus could carry, and an independent statement of their validity
(can.md and the DBC comments, bit by bit): shared by the receiver's and the brake arbitration's
10⁴-frame tests."""
from __future__ import annotations

import random

import can

# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.can.intervention import (
    AxleGroupCommand,
    AxleGroupIntervention,
    AxleGroupMode,
    ExternalBrakeRequest,
    InterventionEncoder,
    XbrControlMode,
)

XBR_ID = 0x0C040BFD          # priority 3, PGN 0x0400, to 0x0B, from 0xFD
AXLE_ID = 0x0CEF0BFD         # priority 3, PGN 0xEF00, to 0x0B, from 0xFD
CYCLE = 0.02


def checksum(data7: bytes, counter: int, ident: int) -> int:
    """can.md, written out again: bytes 1-7, the counter nibble and the 4 id bytes, folded."""
    s = sum(data7) + counter + (ident & 0xFF) + (ident >> 8 & 0xFF) + (ident >> 16 & 0xFF) + (ident >> 24)
    return ((s >> 4) + s) & 0x0F


def signed(ident: int, data7: bytes, counter: int) -> bytes:
    """A frame with a correct counter/checksum byte."""
    return bytes(data7) + bytes([checksum(data7, counter, ident) << 4 | counter])


class Oracle:
    """An independent statement of validity, from can.md and the DBC comments, bit by bit."""

    def __init__(self) -> None:
        self.seq: dict[int, tuple[int, float]] = {}

    def valid(self, ident: int, data: bytes, t: float) -> bool:
        if len(data) != 8:
            return False
        counter = data[7] & 0x0F
        if data[7] >> 4 != checksum(data[:7], counter, ident):
            return False
        key = ident & 0x03FFFFFF
        prev = self.seq.get(key)
        self.seq[key] = (counter, t)
        if prev is not None and t - prev[1] <= 3 * CYCLE and counter != (prev[0] + 1) % 16:
            return False
        return self._fields_ok(key, data)

    @staticmethod
    def _fields_ok(key: int, data: bytes) -> bool:
        if key == XBR_ID & 0x03FFFFFF:
            demand, urgency = int.from_bytes(data[:2], 'little'), data[3]
            mode, ebi = data[2] >> 4 & 3, data[2] & 3
            if mode == 3 or ebi == 3:
                return False
            if mode == 0:   # override disabled: not available allowed, nothing else out of range
                return (demand <= 0xFAFF or demand >= 0xFF00) and (urgency <= 250 or urgency == 0xFF)
            return demand <= 0xFAFF and urgency <= 250
        modes = (data[3] & 0x0F, data[3] >> 4, data[4] & 0x0F)
        return all(m <= 2 for m in modes) and all(f <= 250 or f == 0xFF for f in data[:3])


def stream(seed: int, n: int):
    """Frames a hostile bus could carry: the controller's own stream with drops, replays of old
    frames, reordering, bit flips, random payloads (some re-signed so only the fields are wrong),
    short frames, and gaps longer than the timeout."""
    rng = random.Random(seed)
    enc = InterventionEncoder()
    history: list[can.Message] = []
    t = 0.0
    for _ in range(n):
        t += rng.choice((0.0, 0.005, CYCLE, CYCLE, CYCLE, 2 * CYCLE, 0.1))
        roll = rng.random()
        if roll < 0.35 or not history:
            if rng.random() < 0.5:
                m = enc.encode_xbr(ExternalBrakeRequest(rng.choice(list(XbrControlMode)),
                                                        rng.uniform(-15, 15), rng.random()))
            else:
                m = enc.encode_axle_groups(AxleGroupIntervention(*(AxleGroupCommand(
                    rng.choice(list(AxleGroupMode)), rng.choice([None, rng.random()])) for _ in range(3))))
            history.append(m)
            ident, data = m.arbitration_id, bytes(m.data)
        elif roll < 0.5:
            old = rng.choice(history[-40:])                               # replayed
            ident, data = old.arbitration_id, bytes(old.data)
        elif roll < 0.65:
            old = rng.choice(history[-5:])
            flipped = bytearray(old.data)
            flipped[rng.randrange(8)] ^= 1 << rng.randrange(8)
            ident, data = old.arbitration_id, bytes(flipped)
        elif roll < 0.9:                                                  # random fields, signed
            ident = rng.choice((XBR_ID, AXLE_ID))
            data = signed(ident, rng.randbytes(7), rng.randrange(16))
        elif roll < 0.95:
            ident, data = rng.choice((XBR_ID, AXLE_ID)), rng.randbytes(rng.randrange(8))
        else:
            ident, data = rng.choice((XBR_ID, AXLE_ID)), rng.randbytes(8)
        yield ident, data, t
