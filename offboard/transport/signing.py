"""MAVLink 2 message signing on the client side (docs/signing.md): the key file, pymavlink's signing set up
on a connection, and what the vehicle's frames say when no heartbeat gets through.

The signatures, timestamps and replay table are pymavlink's (``mavfile.setup_signing``,
``MAVLink.check_signature``, ``allow_unsigned_callback``). Two things are added around its check:

- pymavlink records a frame's timestamp before it checks the signature, so one forged frame with a
  far-future timestamp would make every later frame of that stream a "replay"; a failed check here puts
  the stream's old timestamp back (the MAVLink C library records only frames that verified).
- the check runs under the link's send lock: it raises the signing timestamp the sender increments, and an
  increment lost to that race would send two frames with one timestamp (the vehicle drops the second).
- one replay table per remote system across link ids: a frame that would open a new stream (a link id
  not seen before from that system) is accepted only when it is newer than the newest frame verified
  from that system on any link. The MAVLink rule alone lets a new link id's stream start anywhere within
  a minute behind, so frames recorded on the vehicle's other link (its GCS link) and replayed into ours
  would be taken as fresh telemetry.

A key file holds one line: 64 hex digits (the 32 key bytes) or a passphrase, whose SHA-256 is the key
(the MAVLink signing guide's, and MAVProxy's ``signing setup``). It is the same format sim-bridge reads.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from offboard.errors import OffboardError

# unsigned messages a vehicle's frames may carry and we still read (PX4 1.17's own unsigned-accept list)
UNSIGNED_ACCEPT = frozenset({109, 246, 247})  # RADIO_STATUS, ADSB_VEHICLE, COLLISION
MSG_HEARTBEAT = 0
REFUSE_AFTER = 2  # the vehicle's HEARTBEATs turned away before the connect gives up with the reason
EPOCH_2015_UNIX_S = 1420070400  # signing timestamps: 10 us units since 2015-01-01 00:00 UTC
FAR_AHEAD_S = 60.0  # the vehicle's signing clock this far ahead of ours: named in a command timeout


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
        self.cross_link_replays = 0  # signed frames refused: a new link id's stream older than the newest
        self.newest: dict[int, int] = {}  # remote sysid -> newest verified signing timestamp, any link
        self.ahead_s = 0.0  # how far the vehicle's newest verified timestamp is ahead of our clock
        if key is None:
            return
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=_accept_unsigned)
        mav = conn.mav
        check = mav.check_signature

        def guarded(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
            streams = mav.signing.stream_timestamps
            stream = (msgbuf[-13], src_system, src_component)
            stamp = int.from_bytes(msgbuf[-12:-6], "little")
            with send_lock:
                before = streams.get(stream)
                top = self.newest.get(src_system)
                new_link = before is None and not any(k[:2] == stream[:2] for k in streams)
                if new_link and top is not None and stamp <= top:
                    self.cross_link_replays += 1  # recorded on another link, replayed into this one
                    return False
                ok = bool(check(msgbuf, src_system, src_component))
                if not ok:
                    if before is None:
                        streams.pop(stream, None)
                    else:
                        streams[stream] = before
                elif top is None or stamp > top:
                    self.newest[src_system] = stamp
                    self.ahead_s = max(self.ahead_s, stamp * 1e-5 - (time.time() - EPOCH_2015_UNIX_S))
            return ok

        mav.check_signature = guarded

    def timeout_hint(self) -> str:
        """Why a command probably got no COMMAND_ACK on a signed link whose telemetry does arrive: the
        vehicle turns our frames away as old ("" without a key)."""
        if self.key is None:
            return ""
        if self.ahead_s > FAR_AHEAD_S:
            days = self.ahead_s / 86400.0
            return (
                f"the vehicle's signing timestamp is {days:.1f} days ahead of this computer's clock (a "
                "signed frame stamped in the future reached it): it takes our frames for old ones; "
                "restarting the vehicle clears it (docs/signing.md)"
            )
        return (
            "signed link: the vehicle probably turns our frames away as old (its signing timestamp for us "
            "is ahead of this computer's clock, e.g. after a signed frame stamped in the future reached "
            "it); restarting the vehicle clears it (docs/signing.md)"
        )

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
