"""MAVLink 2 message signing on sim_bridge's links, with PX4 1.17's rules (docs/signing.md).

The cryptography, the timestamps and the replay table are pymavlink's (``MAVLink.signing``,
``check_signature``, ``allow_unsigned_callback``); this module only configures them the way PX4 1.17's
``mavlink_sign_control`` does and counts what was turned away:

- ``MAV_SIGN_CFG`` 0: signing optional (everything accepted; outgoing frames signed once a key is set);
  1: required except on USB (sim_bridge has no USB link, so 1 acts as 2); 2: always required.
- With a key and ``MAV_SIGN_CFG`` >= 1, an incoming frame is accepted only when its signature is right,
  its timestamp is newer than the last one of its stream (link id, system, component) and a new stream's
  timestamp is at most a minute behind ours; unsigned frames only for PX4 1.17's list: RADIO_STATUS,
  ADSB_VEHICLE, COLLISION (HEARTBEAT is *not* on it in 1.17).
- Without a key and ``MAV_SIGN_CFG`` >= 1, PX4 1.17 accepts unsigned frames on USB only (to provision a key
  there): over sim_bridge's UDP links nothing but the list gets through.
- SETUP_SIGNING is handled when it passed those checks: with no key and ``MAV_SIGN_CFG`` 0 from anyone
  (trust on first use), once signing is required only signed with the current key. An all-zero key with
  timestamp 0 clears the key.

One replay table is shared by every link (PX4 keeps one for all MAVLink instances), so a frame captured
on one link cannot be replayed on another. One deviation from pymavlink: its ``check_signature`` records a
frame's timestamp before it checks the signature, so one forged frame with a far-future timestamp would
lock its stream out for good; :class:`GuardedParser` puts the old timestamp back when the check fails
(the MAVLink C library, which PX4 uses, only records timestamps of frames that verified).
"""

from __future__ import annotations

import hashlib
import logging
import os
import stat
import string
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import development as mavlink

log = logging.getLogger("sim_bridge.signing")

KEY_LEN = 32
SETUP_SIGNING = 256
# PX4 1.17 mavlink_sign_control.cpp: accepted unsigned even when signing is required
UNSIGNED_ACCEPT = frozenset({109, 246, 247})  # RADIO_STATUS, ADSB_VEHICLE, COLLISION
# MAVLink signing timestamps: units of 10 us since 2015-01-01 00:00 UTC
EPOCH_2015_S = 1420070400
MAX_KEY_FILE_BYTES = 4096  # a key line is 64 hex digits or a passphrase: far less
REJECT_KINDS = ("unsigned", "bad_signature", "replayed", "stale")


def signing_timestamp(unix_s: float) -> int:
    """A MAVLink signing timestamp (10 us units since 2015-01-01) for a Unix time."""
    return int(max(unix_s - EPOCH_2015_S, 0.0) * 100_000)


def key_from_text(text: str, where: str) -> bytes:
    """A signing key from a key file's text: one line of 64 hex digits (the 32 key bytes), or else one
    passphrase line, hashed with SHA-256 (the MAVLink signing guide's and MAVProxy's ``signing setup``).
    ValueError names ``where`` and what is wrong."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise ValueError(f"{where}: empty: expected 64 hex digits or a passphrase line")
    if len(lines) > 1:
        raise ValueError(f"{where}: {len(lines)} lines: expected one (64 hex digits or a passphrase)")
    line = lines[0]
    if len(line) == 2 * KEY_LEN and all(c in string.hexdigits for c in line):
        key = bytes.fromhex(line)
    else:
        key = hashlib.sha256(line.encode("utf-8")).digest()
    if key == bytes(KEY_LEN):
        raise ValueError(f"{where}: an all-zero key means 'signing off' in MAVLink: use another key")
    return key


def read_key_file(path: str | Path, where: str | None = None) -> bytes:
    """``key_from_text`` of a file; ValueError (one line, starting with ``where``, by default "signing key
    file PATH") when it cannot be read or holds no key. offboard's ``--signing-key`` reads keys with it."""
    where = where or f"signing key file {path}"
    try:
        # O_NONBLOCK: a FIFO with no writer must not hang the open; only regular files are read
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise ValueError(f"{where}: not a regular file (a key file holds one line)")
            raw = os.read(fd, MAX_KEY_FILE_BYTES + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise ValueError(f"{where}: {exc.strerror or exc}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise ValueError(f"{where}: over {MAX_KEY_FILE_BYTES} bytes: a key file holds one line")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not text (expected 64 hex digits or a passphrase line)") from None
    return key_from_text(text, where)


class GuardedParser(mavlink.MAVLink):
    """pymavlink's parser whose failed signature checks leave the replay table as it was, and say why they
    failed (``last_failure``: "bad_signature", "replayed" or "stale")."""

    last_failure = "bad_signature"

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        sig = self.signing
        stream = (msgbuf[-13], srcSystem, srcComponent)
        before = sig.stream_timestamps.get(stream)
        ok = bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        if not ok:
            stamp = int.from_bytes(msgbuf[-12:-6], "little")
            if before is not None and stamp <= before:
                self.last_failure = "replayed"
            elif before is None and stamp + 6_000_000 < sig.timestamp:  # pymavlink's one-minute rule
                self.last_failure = "stale"
            else:
                self.last_failure = "bad_signature"
            if before is None:
                sig.stream_timestamps.pop(stream, None)
            else:
                sig.stream_timestamps[stream] = before
        return ok


class VehicleSigning:
    """The vehicle's signing state, shared by its links: the key, the mode (``MAV_SIGN_CFG`` read live
    from ``mode()``), the replay table, the per-link senders, and counts of rejected frames."""

    def __init__(
        self, key: bytes | None, mode: Callable[[], int], unix_clock: Callable[[], float] = time.time
    ) -> None:
        self.key = key
        self.mode = mode
        self._clock = unix_clock
        self._lock = threading.Lock()
        self._streams: dict[tuple[int, int, int], int] = {}
        self._senders: list[tuple[Any, threading.Lock, int]] = []  # (MAVLink, its send lock, link id)
        self._receivers: dict[int, Any] = {}  # link id -> its MAVLinkSigning for incoming frames
        self.rejected = dict.fromkeys(REJECT_KINDS, 0)
        self.first_reject: str | None = None  # what the first rejected frame was (for one STATUSTEXT)

    @property
    def enforcing(self) -> bool:
        """Incoming frames must be signed (MAV_SIGN_CFG 1 or 2; with or without a key, as PX4 1.17)."""
        return int(self.mode()) >= 1

    def add_sender(self, tx: Any, tx_lock: threading.Lock, link_id: int) -> None:
        """A link's sending MAVLink object: it signs with the key (when there is one) as link ``link_id``."""
        with self._lock:
            self._senders.append((tx, tx_lock, link_id))
            self._configure_sender(tx, tx_lock, link_id)

    def _configure_sender(self, tx: Any, tx_lock: threading.Lock, link_id: int) -> None:
        with tx_lock:
            tx.signing.link_id = link_id
            tx.signing.secret_key = self.key
            tx.signing.sign_outgoing = self.key is not None
            tx.signing.timestamp = max(tx.signing.timestamp, signing_timestamp(self._clock()))

    def parser(self, link_id: int) -> GuardedParser:
        """A fresh parser for one datagram of link ``link_id``, checking signatures by the current rules."""
        p = GuardedParser(None)
        p.robust_parsing = True
        with self._lock:
            sig = self._receivers.get(link_id)
            if sig is None:
                sig = self._receivers[link_id] = mavlink.MAVLinkSigning()
                sig.stream_timestamps = self._streams
                sig.timestamp = signing_timestamp(self._clock())
                sig.allow_unsigned_callback = self._accept_unsigned
            # no key but signing required: PX4 1.17 checks against an empty key (nothing verifies)
            empty = bytes(KEY_LEN) if self.enforcing else None
            sig.secret_key = self.key if self.key is not None else empty
        p.signing = sig
        return p

    def _accept_unsigned(self, mav: Any, msgid: int) -> bool:
        """pymavlink's callback for a frame unsigned or failing its check (PX4 1.17's accept_unsigned)."""
        return not self.enforcing or msgid in UNSIGNED_ACCEPT

    def rejection(self, bad: Any, parser: GuardedParser, link_name: str) -> bool:
        """Count ``bad`` (a BAD_DATA from ``parser``) if signing turned it away; False for other garbage."""
        if getattr(bad, "reason", "") != "Invalid signature":
            return False
        data = bytes(bad.data)
        signed = len(data) > 10 and data[0] == 0xFD and data[2] & 0x01
        kind = parser.last_failure if signed else "unsigned"
        msgid = int.from_bytes(data[7:10], "little") if len(data) >= 10 else -1
        src = f"{data[5]}/{data[6]}" if len(data) >= 7 else "?"
        msg_cls = mavlink.mavlink_map.get(msgid)
        name = msg_cls.msgname if msg_cls is not None else f"message {msgid}"
        with self._lock:
            self.rejected[kind] += 1
            if self.first_reject is None:
                self.first_reject = f"{kind.replace('_', ' ')} {name} from {src}"
        log.debug("%s link: signing rejected a %s %s from %s", link_name, kind, name, src)
        return True

    def setup(self, secret_key: bytes, initial_timestamp: int) -> str:
        """SETUP_SIGNING (it reached us, so it passed the checks): a new key, or none for an all-zero key
        with timestamp 0. Returns the text PX4 logs for it."""
        cleared = initial_timestamp == 0 and secret_key == bytes(KEY_LEN)
        with self._lock:
            self.key = None if cleared else bytes(secret_key[:KEY_LEN]).ljust(KEY_LEN, b"\0")
            stamp = max(int(initial_timestamp), signing_timestamp(self._clock()))
            for tx, tx_lock, link_id in self._senders:
                self._configure_sender(tx, tx_lock, link_id)
                with tx_lock:
                    tx.signing.timestamp = max(tx.signing.timestamp, stamp)
        return "MAVLink signing key cleared via SETUP_SIGNING" if cleared else "MAVLink signing key updated"

    def summary(self) -> str:
        """One line: how many frames signing turned away, by kind."""
        with self._lock:
            counts = dict(self.rejected)
        total = sum(counts.values())
        parts = ", ".join(f"{kind.replace('_', ' ')} {n}" for kind, n in counts.items() if n)
        return f"signing rejected {total} messages" + (f" ({parts})" if parts else "")
