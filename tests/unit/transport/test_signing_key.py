"""The signing key file (docs/signing.md §1): 64 hex digits or a passphrase line, read by one reader
(sim_bridge.signing.read_key_file) for the client and sim-bridge, each naming the file its own way."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from offboard.transport.signing import SigningError, load_key
from sim_bridge.signing import read_key_file


@pytest.mark.parametrize(
    ("text", "key"),
    [
        (
            "00112233445566778899aabbccddeeff" * 2 + "\n",
            bytes.fromhex("00112233445566778899aabbccddeeff" * 2),
        ),
        ("\n  my vehicle's passphrase  \n", hashlib.sha256(b"my vehicle's passphrase").digest()),
        ("0011" * 15 + "\n", hashlib.sha256(b"0011" * 15).digest()),  # 60 hex digits: a passphrase
        ("g" * 64, hashlib.sha256(b"g" * 64).digest()),  # 64 characters, not all hex: a passphrase
    ],
)
def test_both_sides_read_the_same_key(tmp_path: Path, text: str, key: bytes) -> None:
    path = tmp_path / "k"
    path.write_text(text)
    assert load_key(path) == key == read_key_file(path)


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"", "empty"),
        (b" \n\n", "empty"),
        (b"a\nb", "2 lines"),
        (b"0" * 64, "all-zero"),
        (b"\xff\xfe", "not text"),
    ],
)
def test_bad_key_files_name_the_file_and_the_fault(tmp_path: Path, content: bytes, why: str) -> None:
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(SigningError, match=why) as exc:
        load_key(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ValueError, match=why):
        read_key_file(path)


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "huge", "directory"])
def test_a_key_path_that_is_no_small_regular_file_is_one_line_not_a_hang(tmp_path: Path, kind: str) -> None:
    """A FIFO with no writer used to hang the open, /dev/zero to end in a MemoryError traceback."""
    import os

    path = tmp_path / "k"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev_zero":
        path = Path("/dev/zero")
    elif kind == "huge":
        path.write_bytes(b"x" * 100_000)
    else:
        path.mkdir()
    with pytest.raises(SigningError) as exc:
        load_key(path)
    msg = str(exc.value)
    assert msg.startswith(f"--signing-key {path}: ") and "\n" not in msg, msg
    assert ("not a regular file" in msg) if kind in ("fifo", "dev_zero") else True, msg
    assert ("over 4096 bytes" in msg) if kind == "huge" else True, msg
