"""Missions, geofences, rally points and MAVLink FTP: what sim_bridge answers instead of implementing them
(docs/ground-stations.md).

sim_bridge flies no missions and stores no fence (docs/px4.md, appendix). A ground station that tries
anyway must learn so at once, not after its own timeouts (MAVSDK 2.5 s for a mission and 32 s for FTP,
measured). An upload (MISSION_COUNT, or a stray MISSION_ITEM[_INT]) is refused with MISSION_ACK
MAV_MISSION_UNSUPPORTED for its mission type. MISSION_CLEAR_ALL is accepted (there is nothing to clear).
Every FILE_TRANSFER_PROTOCOL request gets an FTP NAK with MAV_FTP_ERR_UNKNOWNCOMMAND (the
AUTOPILOT_VERSION capabilities already clear the FTP bit; this answers clients that try regardless). A
download (MISSION_REQUEST_LIST) gets MISSION_COUNT 0 from the receiver's own handler. The builders here
only encode; the receiver checks the addressing and sends.
"""

from __future__ import annotations

from typing import Any

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_UNSUPPORTED = 3
FTP_OPCODE_ACK = 128
FTP_OPCODE_NAK = 129
FTP_ERR_UNKNOWNCOMMAND = 7
FTP_PAYLOAD_LEN = 251  # FILE_TRANSFER_PROTOCOL.payload
_FTP_HEADER_LEN = (
    12  # seq u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, pad u8, offset u32
)


def mission_type_of(msg: Any) -> int:
    """The message's mission_type (0 = mission, 1 = fence, 2 = rally); 0 for MAVLink 1 senders."""
    return int(getattr(msg, "mission_type", 0) or 0)


def upload_refusal(tx: Any, msg: Any) -> Any:
    """MISSION_ACK MAV_MISSION_UNSUPPORTED to the sender, for the type it tried to upload."""
    return tx.mission_ack_encode(
        msg.get_srcSystem(), msg.get_srcComponent(), MAV_MISSION_UNSUPPORTED, mission_type_of(msg)
    )


def clear_ack(tx: Any, msg: Any) -> Any:
    """MISSION_CLEAR_ALL: nothing is stored, so the clear succeeds."""
    return tx.mission_ack_encode(
        msg.get_srcSystem(), msg.get_srcComponent(), MAV_MISSION_ACCEPTED, mission_type_of(msg)
    )


def ftp_nak(tx: Any, msg: Any) -> Any | None:
    """The FTP NAK for one FILE_TRANSFER_PROTOCOL request: the request's sequence number + 1, its session
    and opcode echoed, one data byte (the error); None for a payload too short to be a request."""
    payload = bytes(msg.payload)
    if len(payload) < _FTP_HEADER_LEN:
        return None
    seq = (int.from_bytes(payload[0:2], "little") + 1) & 0xFFFF
    session, req_opcode = payload[2], payload[3]
    if req_opcode in (FTP_OPCODE_ACK, FTP_OPCODE_NAK):
        return None  # an ACK or a NAK is an answer, never a request: do not answer it (no NAK loops)
    header = seq.to_bytes(2, "little") + bytes((session, FTP_OPCODE_NAK, 1, req_opcode, 0, 0)) + bytes(4)
    out = header + bytes((FTP_ERR_UNKNOWNCOMMAND,))
    return tx.file_transfer_protocol_encode(
        0, msg.get_srcSystem(), msg.get_srcComponent(), list(out.ljust(FTP_PAYLOAD_LEN, b"\0"))
    )
