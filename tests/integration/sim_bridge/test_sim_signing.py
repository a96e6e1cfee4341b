"""sim_bridge's MAVLink 2 signing (docs/signing.md) with raw pymavlink over real UDP loopback: PX4 1.17's
MAV_SIGN_CFG, the unsigned-accept list, bad signatures, replays, SETUP_SIGNING, and the key file."""

from __future__ import annotations

import hashlib
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import development as mavlink

from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.signing import key_from_text, read_key_file, signing_timestamp
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import ROOT

NAN = math.nan
KEY = hashlib.sha256(b"sim signing test").digest()
OTHER = hashlib.sha256(b"somebody else").digest()


class Peer:
    """A pymavlink sender (245/190) on its own socket; ``key`` None sends unsigned frames."""

    def __init__(self, sock: socket.socket, key: bytes | None, link_id: int = 0) -> None:
        self.sock = sock
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = signing_timestamp(time.time())

    def send(self, msg: Any) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.send(buf)
        return buf

    def command(self, command: int, *params: float) -> bytes:
        p = list(params) + [NAN] * (7 - len(params))
        return self.send(self.mav.command_long_encode(1, 1, command, 0, *p))


class Vehicle:
    """An in-thread SimServer on loopback and the socket its API link sends to."""

    def __init__(self, key: bytes | None, sign_cfg: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.server = SimServer(
            Simulation(SimConfig.ideal(params={"MAV_SIGN_CFG": sign_cfg})),
            ServerConfig(
                api_port=0, api_remote_port=self.sock.getsockname()[1], gcs_port=None, signing_key=key
            ),
        )
        self.server.start()
        self.sock.connect(("127.0.0.1", self.server.api_port))

    def frames(self, seconds: float, key: bytes | None) -> list[Any]:
        """What the vehicle sent for ``seconds``, parsed with ``key`` (None: unchecked)."""
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        parser.signing.secret_key = key
        out: list[Any] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            out.extend(parser.parse_buffer(data) or [])
        return out

    def ack(self, command: int, key: bytes | None, seconds: float = 1.5) -> Any:
        for m in self.frames(seconds, key):
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                return m
        return None

    def close(self) -> None:
        self.server.stop()
        self.sock.close()


@pytest.fixture
def make_vehicle() -> Iterator[Callable[[bytes | None, int], Vehicle]]:
    made: list[Vehicle] = []

    def make(key: bytes | None, sign_cfg: int) -> Vehicle:
        made.append(Vehicle(key, sign_cfg))
        return made[-1]

    yield make
    for v in made:
        v.close()


def _is(name: str) -> Callable[[Any], bool]:
    return lambda m: m.get_type() == name


def test_signing_vehicle_signs_and_obeys_only_signed_commands(
    make_vehicle: Callable[[bytes | None, int], Vehicle],
) -> None:
    v = make_vehicle(KEY, 2)
    out = [m for m in v.frames(0.5, KEY) if m.get_type() != "BAD_DATA"]
    assert out and all(m.get_signed() for m in out)  # every frame verified with the key
    assert [m for m in v.frames(0.3, OTHER) if m.get_type() != "BAD_DATA"] == []  # none with another
    Peer(v.sock, None).command(512, 148)  # REQUEST_MESSAGE AUTOPILOT_VERSION, unsigned
    assert v.ack(512, KEY) is None  # ignored: no ACK, no answer
    Peer(v.sock, OTHER).command(512, 148)  # signed with the wrong key
    assert v.ack(512, KEY) is None
    good = Peer(v.sock, KEY)
    good.command(512, 148)
    ack = v.ack(512, KEY)
    assert ack is not None and ack.result == 0
    rej = v.server.signing.rejected
    assert (rej["unsigned"], rej["bad_signature"]) == (1, 1)
    assert v.server.signing.summary() == "signing rejected 2 messages (unsigned 1, bad signature 1)"
    assert v.server.describe()["signing"] == "required"


def test_replayed_and_stale_frames_are_rejected(make_vehicle: Callable[[bytes | None, int], Vehicle]) -> None:
    v = make_vehicle(KEY, 2)
    good = Peer(v.sock, KEY)
    frame = good.command(512, 148)
    assert v.ack(512, KEY) is not None
    v.sock.send(frame)  # the same signed frame again: a replay
    assert v.ack(512, KEY, 0.8) is None
    old = Peer(v.sock, KEY, link_id=7)  # a new stream whose clock is two minutes behind the vehicle's
    old.mav.signing.timestamp = signing_timestamp(time.time() - 120.0)
    old.command(512, 148)
    assert v.ack(512, KEY, 0.8) is None
    rej = v.server.signing.rejected
    assert (rej["replayed"], rej["stale"]) == (1, 1)
    good.command(512, 148)  # the stream itself goes on
    assert v.ack(512, KEY) is not None


def test_a_forged_future_timestamp_does_not_lock_a_stream_out(
    make_vehicle: Callable[[bytes | None, int], Vehicle],
) -> None:
    """pymavlink records the timestamp before it checks the signature: without the guard, one forged
    frame with a far-future timestamp made every later frame of that stream a replay."""
    v = make_vehicle(KEY, 2)
    forger = Peer(v.sock, OTHER)  # same sysid/compid/link id as ours, wrong key
    forger.mav.signing.timestamp = 2**48 - 10
    forger.command(400, 0, 21196)  # a forced disarm
    time.sleep(0.2)
    good = Peer(v.sock, KEY)
    good.command(512, 148)
    ack = v.ack(512, KEY)
    assert ack is not None and ack.result == 0
    assert v.server.signing.rejected["bad_signature"] == 1


def test_unsigned_accept_list_is_px4_1_17s(make_vehicle: Callable[[bytes | None, int], Vehicle]) -> None:
    v = make_vehicle(KEY, 1)  # 1 = except USB: sim_bridge has no USB link, so as 2
    u = Peer(v.sock, None)
    u.send(u.mav.radio_status_encode(200, 190, 100, 100, 90, 0, 0))  # on PX4 1.17's list
    u.send(u.mav.heartbeat_encode(6, 8, 0, 0, 4))  # HEARTBEAT is not on 1.17's list
    time.sleep(0.3)
    assert v.server.signing.rejected["unsigned"] == 1
    assert not v.server.gcs_seen


def test_optional_signing_accepts_unsigned_and_setup_signing_sets_the_key(
    make_vehicle: Callable[[bytes | None, int], Vehicle],
) -> None:
    v = make_vehicle(None, 0)  # PX4's default: no key, MAV_SIGN_CFG 0
    assert all(not (m.get_header().incompat_flags & 1) for m in v.frames(0.3, None))
    u = Peer(v.sock, None)
    u.send(u.mav.setup_signing_encode(1, 1, list(KEY), signing_timestamp(time.time())))  # trust on first use
    time.sleep(0.3)
    assert v.server.signing.key == KEY
    out = [m for m in v.frames(0.4, KEY) if m.get_type() != "BAD_DATA"]
    assert out and all(m.get_signed() for m in out)
    u.command(512, 148)  # MAV_SIGN_CFG 0: unsigned still accepted, answered signed
    ack = v.ack(512, KEY)
    assert ack is not None and ack.get_signed()


def test_required_signing_takes_setup_signing_only_signed_with_the_key(
    make_vehicle: Callable[[bytes | None, int], Vehicle],
) -> None:
    v = make_vehicle(KEY, 2)
    u = Peer(v.sock, None)
    u.send(u.mav.setup_signing_encode(1, 1, list(OTHER), signing_timestamp(time.time())))  # a takeover
    z = Peer(v.sock, OTHER)
    z.send(z.mav.setup_signing_encode(1, 1, [0] * 32, 0))  # "signing off", signed with another key
    time.sleep(0.3)
    assert v.server.signing.key == KEY
    good = Peer(v.sock, KEY)
    good.send(good.mav.setup_signing_encode(1, 1, list(OTHER), signing_timestamp(time.time())))
    time.sleep(0.3)
    assert v.server.signing.key == OTHER  # the key holder may change it
    good.send(good.mav.setup_signing_encode(1, 1, [0] * 32, 0))  # the old key no longer counts
    time.sleep(0.3)
    assert v.server.signing.key == OTHER
    new = Peer(v.sock, OTHER, link_id=1)
    new.send(new.mav.setup_signing_encode(1, 1, [0] * 32, 0))  # all-zero key, timestamp 0: off
    time.sleep(0.3)
    assert v.server.signing.key is None


def test_required_signing_without_a_key_takes_nothing_over_udp(
    make_vehicle: Callable[[bytes | None, int], Vehicle],
) -> None:
    """PX4 1.17 (after its issue #26813): MAV_SIGN_CFG set and no key accepts unsigned input only on USB,
    where a key can be provisioned; sim_bridge's links are all UDP."""
    v = make_vehicle(None, 2)
    u = Peer(v.sock, None)
    u.command(512, 148)
    u.send(u.mav.setup_signing_encode(1, 1, list(KEY), signing_timestamp(time.time())))
    assert v.ack(512, None, 0.8) is None
    assert v.server.signing.key is None
    assert v.server.signing.rejected["unsigned"] == 2


def test_key_file_formats(tmp_path: Path) -> None:
    hexkey = tmp_path / "hex.key"
    hexkey.write_text(KEY.hex().upper() + "\n")
    assert read_key_file(hexkey) == KEY
    phrase = tmp_path / "phrase.key"
    phrase.write_text("  correct horse battery staple \n\n")
    assert read_key_file(phrase) == hashlib.sha256(b"correct horse battery staple").digest()
    for text, why in [
        ("", "empty"),
        ("a\nb\n", "2 lines"),
        ("00" * 32, "all-zero key"),
    ]:
        with pytest.raises(ValueError, match=why):
            key_from_text(text, "f")
    with pytest.raises(ValueError, match=r"signing key file .*missing\.key: No such file"):
        read_key_file(tmp_path / "missing.key")
    binary = tmp_path / "bin.key"
    binary.write_bytes(b"\xff\xfe\x00" * 11)
    with pytest.raises(ValueError, match="not text"):
        read_key_file(binary)


def _sim_bridge(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "sim_bridge", "--api-port", "0", "--no-gcs", "--api-remote-port", "9", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        cwd=ROOT,
    )


def _until_ready(proc: subprocess.Popen[str]) -> tuple[str, str]:
    assert proc.stdout is not None
    lines = []
    for _ in range(10):
        lines.append(proc.stdout.readline())
        if lines[-1].startswith("SIM_BRIDGE_READY "):
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=15)
    return "".join(lines) + out, err


def test_cli_binds_loopback_and_warns_on_other_interfaces_without_signing(tmp_path: Path) -> None:
    key = tmp_path / "k"
    key.write_text("a passphrase\n")
    quiet, warned, signed = (
        _sim_bridge(),
        _sim_bridge("--bind", "0.0.0.0"),
        _sim_bridge("--bind", "0.0.0.0", "--signing-key", str(key)),
    )
    out, err = _until_ready(quiet)
    assert '"api_listen": "127.0.0.1:' in out and "warning" not in err
    out, err = _until_ready(warned)
    assert quiet.returncode == 0 and warned.returncode == 0
    warn = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "0.0.0.0 without signing" in warn[0], err
    out, err = _until_ready(signed)
    assert '"signing": "required"' in out and "warning" not in err, err
    assert "stopped; signing rejected 0 messages" in out


def test_cli_key_file_errors_are_one_line(tmp_path: Path) -> None:
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    cases = [(tmp_path / "nope.key", "No such file"), (empty, "empty"), (tmp_path, "not a regular file")]
    for path, why in cases:
        proc = _sim_bridge("--signing-key", str(path))
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 2
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and str(path) in lines[0] and why in lines[0], err
