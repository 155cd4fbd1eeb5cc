"""Worst-case CAN bus load of a DBC, bit stuffing counted.

A classic CAN data frame with an 11-bit identifier and ``n`` data bytes has
``47 + 8n`` bits on the wire including the 3-bit interframe space (SOF 1, ID 11, RTR 1,
IDE 1, r0 1, DLC 4, data 8n, CRC 15, CRC delimiter 1, ACK 2, EOF 7, IFS 3). Bit stuffing
inserts one bit after five equal bits; it applies to the 34 + 8n bits from SOF to the end of
the CRC, and in the worst case (the stuff bit itself starting the next run of five) adds
``floor((34 + 8n - 1) / 4)`` bits. Hence the worst-case stuffed length

    bits(n) = 47 + 8n + floor((34 + 8n - 1) / 4)

(Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability analysis:
Refuted, revisited and revised", Real-Time Systems 35, 2007, with the 3-bit IFS
included): 135 bits for 8 bytes, 95 bits for 4 bytes, 55 bits for 0 bytes.

The load of a periodic message is ``bits(n) / cycle``; the bus load is the sum over all
messages divided by the bit rate. Sporadic messages (no ``GenMsgCycleTime``) have no defined
worst case and are rejected rather than silently left out.

Messages sent only while a tester is attached (``GenMsgSendType`` "IfActive": the
diagnostic request and response IDs) carry as ``GenMsgCycleTime`` the least gap between
two of their frames (the STmin the ECU grants and its own pacing): their worst case is one
frame per gap. They count only in the load "with a tester attached" (``tester=True``).

A message with the DBC attribute ``CdcSilReplaces`` (a message name) is a variant sent
*instead of* that message when its option is on, never beside it (the SecOC command,
``ECU_DamperCmdSecured``): each option is a configuration of its own, the default without any
variant, and the worst case is the largest of them (:func:`bus_loads`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from dbc.errors import DbcError

if TYPE_CHECKING:
    import cantools.database

__all__ = ["worst_case_frame_bits", "MessageLoad", "BusLoad", "bus_load", "bus_loads", "replaced_by",
           "format_table", "is_tester_message", "REPLACES_ATTRIBUTE"]

#: GenMsgSendType of the messages sent only while a tester is attached
SEND_TYPE_IF_ACTIVE = "IfActive"
#: DBC message attribute naming the message a variant is sent instead of
REPLACES_ATTRIBUTE = "CdcSilReplaces"


def worst_case_frame_bits(dlc: int) -> int:
    """Worst-case stuffed length in bits of a classic 11-bit data frame with ``dlc`` bytes.

    ``47 + 8*dlc + floor((34 + 8*dlc - 1) / 4)``, interframe space (3 bits) included.

    Raises
    ------
    DbcError
        ``dlc`` outside 0..8 (classic CAN).
    """
    if not 0 <= dlc <= 8:
        raise DbcError(f"classic CAN data length must be 0..8 bytes, got {dlc}")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


class MessageLoad(NamedTuple):
    """Worst-case load of one periodic message."""

    name: str
    frame_id: int
    dlc: int
    cycle_ms: float
    frame_bits: int
    bits_per_s: float
    percent: float


class BusLoad(NamedTuple):
    """Worst-case load of a whole matrix at one bit rate."""

    bitrate_bps: int
    messages: tuple[MessageLoad, ...]
    bits_per_s: float
    percent: float


def is_tester_message(msg: "cantools.database.can.Message") -> bool:
    """True for a message sent only while a tester is attached (``GenMsgSendType`` IfActive)."""
    attrs = getattr(msg.dbc, "attributes", None) or {}
    send_type = attrs.get("GenMsgSendType")
    if send_type is None:
        return False
    choices = getattr(send_type.definition, "choices", None) or []
    value = send_type.value
    name = choices[value] if isinstance(value, int) and 0 <= value < len(choices) else value
    return name == SEND_TYPE_IF_ACTIVE


def replaced_by(db: "cantools.database.can.Database") -> dict[str, str]:
    """Variant message name -> the message it replaces (``CdcSilReplaces``)."""
    out = {}
    for msg in db.messages:
        attr = (msg.dbc.attributes.get(REPLACES_ATTRIBUTE) if msg.dbc is not None else None)
        if attr is not None and attr.value:
            out[msg.name] = str(attr.value)
    return out


def bus_loads(db: "cantools.database.can.Database", bitrate_bps: int, *,
              tester: bool = False) -> dict[str, BusLoad]:
    """Worst-case load of each configuration: ``"default"`` (no variant) and one per variant
    message (the variant instead of the message it replaces); with ``tester`` the messages of
    an attached tester count in each."""
    out = {"default": bus_load(db, bitrate_bps, tester=tester)}
    for variant in replaced_by(db):
        out[variant] = bus_load(db, bitrate_bps, variant=variant, tester=tester)
    return out


def bus_load(db: "cantools.database.can.Database", bitrate_bps: int, variant: str | None = None, *,
             tester: bool = False) -> BusLoad:
    """Worst-case load of the messages of ``db`` sent in one configuration at ``bitrate_bps``.

    Parameters
    ----------
    db : cantools Database
        Every message must be periodic (``GenMsgCycleTime`` > 0) with an 11-bit ID.
    bitrate_bps : int
        Nominal bit rate, bit/s (> 0).
    variant : str, optional
        A variant message (``CdcSilReplaces``) to count instead of the one it replaces;
        default: no variant (the variants are left out).
    tester : bool
        Count the messages of an attached tester too (see the module doc).

    Raises
    ------
    DbcError
        A message without a cycle time, with an extended ID or more than 8 bytes, or a
        non-positive bit rate.
    """
    if bitrate_bps <= 0:
        raise DbcError(f"bitrate must be > 0 bit/s, got {bitrate_bps}")
    variants = replaced_by(db)
    if variant is not None and variant not in variants:
        raise DbcError(f"{variant}: not a variant message (no {REPLACES_ATTRIBUTE} attribute)")
    skip = {v for v in variants if v != variant} | ({variants[variant]} if variant is not None else set())
    rows = []
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        if msg.name in skip or (not tester and is_tester_message(msg)):
            continue
        if msg.is_extended_frame:
            raise DbcError(f"{msg.name}: extended (29-bit) IDs are not covered by this load model")
        if not msg.cycle_time or msg.cycle_time <= 0:
            raise DbcError(f"{msg.name}: no GenMsgCycleTime, so its worst-case load is undefined")
        bits = worst_case_frame_bits(msg.length)
        bps = bits * 1000.0 / msg.cycle_time
        rows.append(MessageLoad(msg.name, msg.frame_id, msg.length, float(msg.cycle_time), bits, bps,
                                100.0 * bps / bitrate_bps))
    total = sum(r.bits_per_s for r in rows)
    return BusLoad(int(bitrate_bps), tuple(rows), total, 100.0 * total / bitrate_bps)


def format_table(load: BusLoad) -> str:
    """A plain-text table: one row per message and the total."""
    lines = [f"{'ID':>5}  {'message':<20} {'DLC':>3} {'cycle ms':>8} {'bits':>5} {'bit/s':>9} {'load %':>7}"]
    for r in load.messages:
        lines.append(f"{r.frame_id:#5x}  {r.name:<20} {r.dlc:>3} {r.cycle_ms:>8g} {r.frame_bits:>5} "
                     f"{r.bits_per_s:>9.0f} {r.percent:>7.2f}")
    lines.append(f"{'':>5}  {'total':<20} {'':>3} {'':>8} {'':>5} {load.bits_per_s:>9.0f} {load.percent:>7.2f}")
    lines.append(f"worst case with bit stuffing at {load.bitrate_bps} bit/s: {load.percent:.2f} %")
    return "\n".join(lines)
