"""MAVLink 2 message signing on the client side (docs/signing.md): the key file, pymavlink's signing set up
on a connection, and what the vehicle's frames say when no heartbeat gets through.

The signatures, timestamps and replay table are pymavlink's (``mavfile.setup_signing``,
``MAVLink.check_signature``, ``allow_unsigned_callback``). Two things are added around its check:

- pymavlink records a frame's timestamp before it checks the signature, so one forged frame with a
  far-future timestamp would make every later frame of that stream a "replay"; a failed check here puts
  the stream's old timestamp back (the MAVLink C library records only frames that verified).
- the check runs under the link's send lock: it raises the signing timestamp the sender increments, and an
  increment lost to that race would send two frames with one timestamp (the vehicle drops the second).

A key file holds one line: 64 hex digits (the 32 key bytes) or a passphrase, whose SHA-256 is the key
(the MAVLink signing guide's, and MAVProxy's ``signing setup``). It is the same format sim-bridge reads.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from offboard.errors import OffboardError

# unsigned messages a vehicle's frames may carry and we still read (PX4 1.17's own unsigned-accept list)
UNSIGNED_ACCEPT = frozenset({109, 246, 247})  # RADIO_STATUS, ADSB_VEHICLE, COLLISION
MSG_HEARTBEAT = 0
REFUSE_AFTER = 2  # the vehicle's HEARTBEATs turned away before the connect gives up with the reason


class SigningError(OffboardError):
    """A signing key file could not be used, or the vehicle's signing does not match ours."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte key from a key file (see the module docstring); SigningError naming the file. One
    reader for both ends: sim-bridge --signing-key reads the same files (docs/signing.md)."""
    from sim_bridge.signing import read_key_file

    try:
        return read_key_file(path, f"--signing-key {path}")
    except ValueError as exc:
        raise SigningError(str(exc)) from None


class ClientSigning:
    """Signing on one pymavlink connection (``key`` None: we sign nothing, and only watch whether the
    vehicle does). ``refusal()`` says why the vehicle cannot be flown with this key, once that is clear."""

    def __init__(self, conn: Any, key: bytes | None, send_lock: threading.Lock) -> None:
        self.key = key
        self.vehicle_signs = False  # a HEARTBEAT from the vehicle carried a signature
        self.turned_away = {"unsigned": 0, "bad_signature": 0}  # the vehicle's HEARTBEATs we rejected
        if key is None:
            return
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=_accept_unsigned)
        mav = conn.mav
        check = mav.check_signature

        def guarded(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
            streams = mav.signing.stream_timestamps
            stream = (msgbuf[-13], src_system, src_component)
            with send_lock:
                before = streams.get(stream)
                ok = bool(check(msgbuf, src_system, src_component))
                if not ok:
                    if before is None:
                        streams.pop(stream, None)
                    else:
                        streams[stream] = before
            return ok

        mav.check_signature = guarded

    def heartbeat(self, msg: Any) -> None:
        """A HEARTBEAT got through: note whether the vehicle signs (unchecked without a key)."""
        if msg.get_header().incompat_flags & 0x01:
            self.vehicle_signs = True

    def rejected(self, bad: Any) -> None:
        """A BAD_DATA frame: count it when signing turned away one of the vehicle's HEARTBEATs."""
        if getattr(bad, "reason", "") != "Invalid signature":
            return
        data = bytes(bad.data)
        if len(data) < 10 or data[0] != 0xFD or data[6] != 1:  # the autopilot is component 1
            return
        if int.from_bytes(data[7:10], "little") != MSG_HEARTBEAT:
            return
        self.turned_away["bad_signature" if data[2] & 0x01 else "unsigned"] += 1

    def refusal(self, heard: bool) -> str | None:
        """Why this link cannot fly the vehicle, if it is already clear (``heard``: a heartbeat got
        through): the vehicle signs and we have no key, its signatures are not ours, or it signs nothing
        while we were given a key."""
        if self.key is None:
            if heard and self.vehicle_signs:
                return "the vehicle signs its messages and no --signing-key was given"
            return None
        if heard:
            return None
        if self.turned_away["bad_signature"] >= REFUSE_AFTER:
            return "the vehicle signs its messages and the wrong --signing-key was given"
        if self.turned_away["unsigned"] >= REFUSE_AFTER:
            return (
                "the vehicle does not sign its messages (PX4 before 1.17, or no key on it) and "
                "--signing-key was given"
            )
        return None


def _accept_unsigned(mav: Any, msgid: int) -> bool:
    return msgid in UNSIGNED_ACCEPT
