"""Damaged flight logs (bit flips, garbled chunks, truncation, a bare magic) written by the project's own
Recorder: review says "damaged" with the reason in its text and JSON and still shows what is readable;
recover and export carry on; unreadable input is a one-line error, exit 2, no traceback; the review
prints no numpy warnings. The property-based tests do the same to random damage of a real small log."""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import os
import random
import struct
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from offboard.cli import main
from offboard.errors import OffboardError
from offboard.recording import Recorder
from offboard.recording.reader import MCAP_MAGIC, read_log
from offboard.review.summary import load, render_text, review, to_json
from tests.helpers.paths import ROOT
from tests.helpers.synthetic import SyntheticFlight

T0 = 1_750_000_000_000_000_000
CHUNK = 8192  # small chunks: a 2 s log has many, so damage to one leaves the others readable


def small_log(path: Path) -> Path:
    rec = Recorder(path, {"run": {"plan": "damaged"}}, None, chunk_size=CHUNK)
    SyntheticFlight(rate_hz=50, duration_s=2.0).run(rec, t0_ns=T0)
    rec.finish({"outcome": "landed"})
    return path


@functools.cache
def original() -> bytes:
    """The small log's bytes (a function, not a fixture: hypothesis would print a fixture's value)."""
    with tempfile.TemporaryDirectory() as tmp:
        return small_log(Path(tmp) / "small.mcap").read_bytes()


@pytest.fixture
def log_bytes() -> bytes:
    return original()


def layout(data: bytes) -> list[tuple[str, int, int]]:
    """(record type, start, end) of every top-level record, read by mcap."""
    f = io.BytesIO(data)
    f.seek(len(MCAP_MAGIC))
    out = []
    reader = StreamReader(f, skip_magic=True, emit_chunks=True)
    start = f.tell()
    for record in reader.records:
        out.append((type(record).__name__, start, f.tell()))
        start = f.tell()
        if isinstance(record, Footer):
            break
    return out


def flip(data: bytes, pos: int, bit: int = 0) -> bytes:
    b = bytearray(data)
    b[pos] ^= 1 << bit
    return bytes(b)


def cli(*argv: str) -> tuple[int, str, str]:
    """``offboard ARGV`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def review_json(path: Path) -> dict[str, Any]:
    code, out, err = cli("review", str(path), "--json")
    assert code == 0 and err == "", err
    return json.loads(out)


def assert_damaged(path: Path) -> dict[str, Any]:
    r = review_json(path)
    assert r["status"] == "damaged" and r["integrity"].startswith("damaged: "), r["integrity"]
    code, out, _ = cli("review", str(path))
    assert code == 0 and "DAMAGED" in out.splitlines()[0] and r["truncation"] in out.splitlines()[0]
    return r


# --- defect 7 --------------------------------------------------------------------------------------------


def test_a_whole_log_is_finished_with_integrity_finished(tmp_path: Path, log_bytes: bytes) -> None:
    path = tmp_path / "whole.mcap"
    path.write_bytes(log_bytes)
    r = review_json(path)
    assert r["status"] == "finished" and r["integrity"] == "finished" and r["truncation"] is None
    assert r["topics"]["/control/error"]["count"] == 100 and r["mavlink_loss"]["lost"] == 0
    assert [t for t, *_ in layout(log_bytes)].count("Chunk") > 5
    assert read_log(path).indexed  # the fast path still takes a whole file


def test_bare_magic_is_a_one_line_no_data_error(tmp_path: Path) -> None:
    path = tmp_path / "magic.mcap"
    path.write_bytes(MCAP_MAGIC)
    proc = subprocess.run(
        [sys.executable, "-m", "offboard", "review", str(path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr, proc.stderr
    assert (
        proc.stderr.strip() == f"offboard review: error: {path}: no data (the file holds only the MCAP magic)"
    )
    for argv in (["recover", str(path)], ["export", str(path), "--csv", str(tmp_path)]):
        code, out, err = cli(*argv)
        assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "no data" in err, err
    assert not (tmp_path / "magic.recovered.mcap").exists()


@pytest.mark.parametrize("where", ["summary_start", "summary_offset_start", "summary_crc", "closing magic"])
def test_a_bit_flip_in_the_footer_is_damage(tmp_path: Path, log_bytes: bytes, where: str) -> None:
    footer = len(log_bytes) - len(MCAP_MAGIC) - 29  # opcode, length, 8 + 8 + 4 bytes of fields
    pos = {
        "summary_start": footer + 9 + 1,
        "summary_offset_start": footer + 17,
        "summary_crc": footer + 25,
        "closing magic": len(log_bytes) - 3,
    }[where]
    path = tmp_path / "footer.mcap"
    path.write_bytes(flip(log_bytes, pos))
    r = assert_damaged(path)
    assert r["topics"]["/control/error"]["count"] == 100  # every message is still there


def _records(data: bytes, kind: type) -> list[tuple[int, int]]:
    return [(a, b) for t, a, b in layout(data) if t == kind.__name__]


def test_a_bit_flip_in_a_chunk_is_damage_and_the_other_chunks_still_review(
    tmp_path: Path, log_bytes: bytes
) -> None:
    a, b = _records(log_bytes, Chunk)[3]
    path = tmp_path / "chunk.mcap"
    path.write_bytes(flip(log_bytes, (a + b) // 2, 3))
    r = assert_damaged(path)
    assert "chunk" in r["integrity"]
    assert 50 <= r["topics"]["/control/error"]["count"] <= 100  # at most one chunk's worth lost
    assert r["mavlink_loss"]["lost"] <= 127  # the lost chunk is one sequence gap, not garbage
    code, out, _ = cli("recover", str(path))
    assert code == 0 and "was damaged: " in out
    assert review_json(tmp_path / "chunk.recovered.mcap")["status"] == "finished"


@pytest.mark.parametrize("kind", [MessageIndex, DataEnd])
def test_a_bit_flip_outside_chunks_is_damage(tmp_path: Path, log_bytes: bytes, kind: type) -> None:
    _, b = _records(log_bytes, kind)[-1]
    path = tmp_path / "outside.mcap"
    path.write_bytes(flip(log_bytes, b - 2, 1))  # in the record's last field (a time or the CRC itself)
    assert_damaged(path)


def test_a_log_without_a_data_section_crc_still_shows_chunk_damage(tmp_path: Path) -> None:
    """Logs written before the recorder kept a data section CRC (or by other writers): chunk CRCs are
    checked for every chunk, decoded or not, and a message index pointing outside its chunk is damage."""
    schemas, channels, messages = parsed()
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=CHUNK, compression=CompressionType.ZSTD, enable_data_crcs=False)
        w.start()
        schema_ids = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in schemas}
        ids = {
            c.id: w.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id]) for c in channels
        }
        for m in messages:
            w.add_message(ids[m.channel_id], m.log_time, m.data, m.publish_time)
        w.finish()
    data = path.read_bytes()
    assert review_json(path)["integrity"] == "finished" and read_log(path).indexed
    a, b = _records(data, Chunk)[2]
    path.write_bytes(flip(data, (a + b) // 2, 5))
    assert "chunk" in assert_damaged(path)["integrity"]
    a, b = _records(data, MessageIndex)[5]
    path.write_bytes(flip(data, b - 1, 6))  # the top byte of the last entry's offset: far outside the chunk
    assert "message index" in assert_damaged(path)["integrity"]


def test_export_of_a_damaged_log_warns_in_one_line_and_exports(tmp_path: Path, log_bytes: bytes) -> None:
    path = tmp_path / "dmg.mcap"
    path.write_bytes(flip(log_bytes, len(log_bytes) - 12))
    code, _, err = cli("export", str(path), "--csv", str(tmp_path / "csv"))
    assert code == 0 and (tmp_path / "csv" / "control_error.csv").exists()
    assert len(err.strip().splitlines()) == 1 and "damaged" in err and str(path) in err


def test_compare_names_the_damage(tmp_path: Path, log_bytes: bytes) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    a.write_bytes(log_bytes)
    b.write_bytes(flip(log_bytes, len(log_bytes) - 12))
    code, out, _ = cli("compare", str(a), str(b))
    lines = out.splitlines()
    assert code == 0 and lines[0].endswith("(finished)") and "(damaged: summary CRC mismatch" in lines[1]


def test_garbage_mavlink_numbers_review_bounded_and_without_numpy_warnings(tmp_path: Path) -> None:
    """Sequence numbers as a damaged log can hold them: missing (null), out of range, one wild value."""
    path = tmp_path / "seq.mcap"
    rec = Recorder(path, {}, None)
    seqs: list[Any] = [k % 256 for k in range(300)]
    seqs[50] = None
    seqs[51] = 1e300
    seqs[120] = (seqs[119] + 130) % 256  # one damaged number in the middle
    seqs[299] = 7  # and a wild last one
    for k, q in enumerate(seqs):
        rec.write(
            "/mavlink/in",
            T0 + k * 10_000_000,
            {"t_s": k * 0.01, "msgid": 32, "sysid": 1, "compid": 1 if k != 200 else "x", "seq": q},
        )
    rec.finish({})
    proc = subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-m", "offboard", "review", str(path), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    loss = json.loads(proc.stdout)["mavlink_loss"]
    # 300 rows: 3 invalid (None, 1e300, "x"); 297 valid; seqs 50, 51 and 200 missing from the sender's
    # count are 2 + 1 gaps = 3 lost; the two damaged numbers are outliers, not 130 + 8 losses
    assert loss["invalid"] == 3 and loss["received"] == 297
    assert loss["lost"] == 3 and loss["senders"]["1/1"]["outliers"] == 2
    assert 0.0 <= loss["loss_fraction"] <= 1.0


# --- property-based: random damage of a real small log ---------------------------------------------------


def _check_review(path: Path, original: bytes) -> None:
    """review returns (status not 'finished' unless the bytes are the original's) or raises a one-line
    OffboardError naming the file; the CLI agrees, in one line, without a traceback; no numpy warnings."""
    damaged = path.read_bytes() != original
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            log = load(path)
        except OffboardError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
            code, out, err = cli("review", str(path), "--json")
            assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and str(path) in err
            return
        r = review(log)
        text = render_text(r)
        doc = json.loads(to_json(r))
    if damaged:
        assert r["status"] in ("truncated", "damaged") and r["integrity"].startswith(r["status"] + ": ")
        assert r["status"].upper() in text.splitlines()[0]
    loss = doc["mavlink_loss"]
    assert loss["received"] <= 204 and loss["lost"] <= 127 * max(1, len(loss["senders"]))
    assert loss["loss_fraction"] is None or 0.0 <= loss["loss_fraction"] <= 1.0
    for v in doc["rms_position_m"]:
        assert v is None or math.isfinite(v)


PROPERTY = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@PROPERTY
@given(cut=st.integers(min_value=0, max_value=10**9))
def test_any_truncation_reviews_or_is_a_one_line_error(tmp_path: Path, cut: int) -> None:
    log_bytes = original()
    path = tmp_path / "cut.mcap"
    path.write_bytes(log_bytes[: cut % len(log_bytes)])
    if cut % len(log_bytes) < len(MCAP_MAGIC) + 1:
        with pytest.raises(OffboardError):
            load(path)
        return
    _check_review(path, log_bytes)


@PROPERTY
@given(flips=st.lists(st.tuples(st.integers(min_value=0), st.integers(0, 7)), min_size=1, max_size=4))
def test_any_bit_flips_are_seen_as_damage(tmp_path: Path, flips: list[tuple[int, int]]) -> None:
    log_bytes = original()
    data = log_bytes
    for pos, bit in flips:
        data = flip(data, pos % len(data), bit)
    path = tmp_path / "flip.mcap"
    path.write_bytes(data)
    _check_review(path, log_bytes)


@PROPERTY
@given(which=st.integers(min_value=0), offset=st.floats(0.0, 1.0), junk=st.binary(min_size=1, max_size=64))
def test_garbled_chunk_bytes_are_seen_as_damage(
    tmp_path: Path, which: int, offset: float, junk: bytes
) -> None:
    log_bytes = original()
    chunks = _records(log_bytes, Chunk)
    a, b = chunks[which % len(chunks)]
    pos = a + int(offset * (b - a - 1))
    data = log_bytes[:pos] + junk + log_bytes[pos + len(junk) :]
    data = data[: len(log_bytes)]
    path = tmp_path / "garbled.mcap"
    path.write_bytes(data)
    _check_review(path, log_bytes)


@functools.cache
def parsed() -> tuple[list[Schema], list[Channel], list[Message]]:
    schemas, channels, messages = [], {}, []
    for record in StreamReader(io.BytesIO(original())).records:
        if isinstance(record, Schema):
            schemas.append(record)
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Message):
            messages.append(record)
    return schemas, list(channels.values()), messages


@settings(PROPERTY, max_examples=12)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30))
def test_garbage_message_content_in_a_whole_file_reviews(tmp_path: Path, seed: int, n: int) -> None:
    """A log whose bytes are whole (valid MCAP, good CRCs) but whose messages hold garbled JSON, as a
    writer bug or a damaged copy re-written by another tool can leave it: every figure stays finite or
    None, the review prints no numpy warning."""
    rng = random.Random(seed)
    schemas, channels, messages = parsed()
    path = tmp_path / "content.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=CHUNK, compression=CompressionType.ZSTD)
        w.start()
        schema_ids = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in schemas}
        ids = {
            c.id: w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0))
            for c in channels
        }
        for m in messages:
            data = m.data
            if rng.random() < n / 100:
                b = bytearray(data)
                for _ in range(rng.randint(1, 4)):
                    i = rng.randrange(len(b))
                    b[i : i + 1] = rng.choice([b"1e999", b"-", b"9" * 30, b"null", b'"', b"[", b"}", b"0"])
                data = bytes(b)
            w.add_message(ids[m.channel_id], m.log_time, data, m.publish_time)
        w.finish()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = review(load(path))
        doc = json.loads(to_json(r))
        render_text(r)
    assert doc["status"] == "finished"
    assert doc["mavlink_loss"]["loss_fraction"] is None or 0 <= doc["mavlink_loss"]["loss_fraction"] <= 1


def test_unreadable_inputs_exit_two_with_one_line_and_no_traceback(tmp_path: Path, log_bytes: bytes) -> None:
    fifo = tmp_path / "fifo.mcap"
    os.mkfifo(fifo)
    cases = {"fifo": fifo, "dir": tmp_path}
    cases["short"] = tmp_path / "short.mcap"
    cases["short"].write_bytes(log_bytes[:12])
    cases["len"] = tmp_path / "len.mcap"
    cases["len"].write_bytes(log_bytes[:9] + struct.pack("<Q", 1 << 62) + log_bytes[17:])  # header length
    for name, path in cases.items():
        for argv in (
            ["review", str(path)],
            ["recover", str(path)],
            ["export", str(path), "--csv", str(tmp_path / "x")],
        ):
            code, out, err = cli(*argv)
            lines = err.strip().splitlines()
            assert code == 2 and out == "" and len(lines) == 1 and str(path) in lines[0], (name, argv, err)
    proc = subprocess.run(  # and once for real: a FIFO must not hang the process, nor print a traceback
        [sys.executable, "-m", "offboard", "review", str(fifo)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "not a regular file" in proc.stderr
