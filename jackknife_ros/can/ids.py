"""J1939 identifiers and the bus's fixed numbers: addresses, hubs, channels, transport protocol.

29-bit id = priority(3) | EDP(1) | DP(1) | PF(8) | PS(8) | SA(8) (spec ``can.md``). PF < 240 (PDU1):
PS is the destination address; PF ≥ 240 (PDU2): broadcast, PS is part of the PGN.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import cantools.j1939

# --------------------------------------------------------------------------------------------------
# Addresses, hubs, channels (spec can.md "Source addresses", models.md §0 and §6)

SA_TRACTOR_ABS = 0x0B   #: tractor brake system controller, 4s/4m ABS
SA_TRAILER_ABS = 0xC8   #: trailer #1 brakes, 2s/2m ABS
SA_VDC = 0x3E           #: vehicle dynamics sensor cluster
SA_PLANT = 0xFC         #: simulated plant I/O ("reserved for experimental use")
#: Stability controller (jackknife mitigation). J1939 has no preferred address for such a function
#: and reserves 253 for OEM use: the project is this function's OEM, and like the plant's 0xFC the
#: address impersonates no real ECU.
SA_STABILITY = 0xFD
ADDRESS_GLOBAL = 0xFF
ADDRESS_NULL = 0xFE     #: "cannot claim an address"; never a sender of parameter groups
ADDRESS_MAX = 0xFD      #: highest address a sender of parameter groups can have

#: Brake positions front to rear (models.md §0); hub indices in this module index this tuple.
HUBS = ('L1', 'R1', 'L2', 'R2', 'L3', 'R3', 'L4', 'R4', 'L5', 'R5')
N_HUBS = len(HUBS)
#: Hubs whose applied torque / chamber pressure each brake system reports.
BRAKE_SYSTEM_HUBS: Mapping[int, tuple[int, ...]] = {SA_TRACTOR_ABS: (0, 1, 2, 3, 4, 5),
                                                    SA_TRAILER_ABS: (6, 7, 8, 9)}
#: Modulator channels per ABS: tractor L1, R1, left drive tandem, right drive tandem; trailer left,
#: right. Slip in the ABS status frame is that of the channel's sensed wheel (L1 R1 L2 R2 / L4 R4).
ABS_CHANNELS: Mapping[int, int] = {SA_TRACTOR_ABS: 4, SA_TRAILER_ABS: 2}

KMH = 1.0 / 3.6  # m/s per km/h

# (Constants as J1939 numbers them: alike in shape to the value tables by design.)
# Transport protocol (J1939-21): connection management and data transfer, broadcast (BAM) only.
PGN_TP_CM = 0xEC00
PGN_TP_DT = 0xEB00
PGN_DM1 = 0xFECA
TP_BAM = 0x20
TP_PRIORITY = 7
BAM_MAX_SIZE = 1785
#: J1939-21 T1: a BAM receiver gives up after 750 ms without the next packet.
BAM_PACKET_TIMEOUT = 0.75
#: Frames are stale after this many nominal periods without a valid copy (can.md).
MISSED_CYCLES_FOR_TIMEOUT = 3


# --------------------------------------------------------------------------------------------------
# Identifiers

@dataclass(frozen=True, slots=True)
class J1939Id:
    """A decoded 29-bit identifier. ``destination`` is set for PDU1 (PF < 240) only."""

    priority: int
    pgn: int
    source: int
    destination: int | None


def pack_id(priority: int, pgn: int, source: int, destination: int | None = None) -> int:
    """29-bit J1939 identifier. PDU1 PGNs (PF < 240) need a ``destination``; PDU2 must not get one."""
    p = cantools.j1939.pgn_unpack(pgn)
    pdu1 = p.pdu_format < 240
    if pdu1:
        if destination is None:
            raise ValueError(f'PGN {pgn:#06x} is PDU1 (addressed): give a destination address')
        if p.pdu_specific != 0:
            raise ValueError(f'PGN {pgn:#06x} is PDU1: its low byte must be 0')
        ps = destination
    else:
        if destination is not None:
            raise ValueError(f'PGN {pgn:#06x} is PDU2 (broadcast): no destination address')
        ps = p.pdu_specific
    return cantools.j1939.frame_id_pack(priority, p.reserved, p.data_page, p.pdu_format, ps, source)


def unpack_id(arbitration_id: int) -> J1939Id:
    """Split a 29-bit identifier (raises ``ValueError`` beyond 29 bits)."""
    try:
        f = cantools.j1939.frame_id_unpack(arbitration_id)
    except cantools.j1939.Error as exc:
        raise ValueError(f'not a 29-bit J1939 identifier: {arbitration_id:#x}') from exc
    pdu1 = f.pdu_format < 240
    pgn = cantools.j1939.pgn_pack(f.reserved, f.data_page, f.pdu_format,
                                  0 if pdu1 else f.pdu_specific)
    return J1939Id(f.priority, pgn, f.source_address, f.pdu_specific if pdu1 else None)


def group_key(arbitration_id: int) -> int:
    """The identifier without priority and source address: PGN (and destination, PDU1) bits.

    A J1939 receiver matches a parameter group by this and the sender by configuration.
    """
    return arbitration_id & 0x03FFFF00


def xbr_checksum(data: bytes, counter: int, arbitration_id: int) -> int:
    """J1939 XBR-style checksum: bytes 1–7, the counter nibble and the 4 id bytes, folded to 4 bits."""
    s = sum(data[:7]) + (counter & 0x0F) + sum(arbitration_id.to_bytes(4, 'little'))
    return ((s >> 4) + s) & 0x0F

