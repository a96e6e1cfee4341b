"""The recorder and reader through real MCAP files and mcap's own reader."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from offboard.errors import LogError
from offboard.recording import TOPICS, Recorder, default_log_path
from offboard.recording.reader import FINISHED, TRUNCATED, read_log
from offboard.recording.salvage import recovered_path, salvage
from tests.helpers.paths import ROOT
from tests.helpers.synthetic import SyntheticFlight

T0 = 1_700_000_000_000_000_000


def _flight_log(tmp_path: Path, name: str = "f.mcap", **kw: object) -> tuple[Path, int]:
    plan = tmp_path / "plan.toml"
    plan.write_text('name = "circle"\n[trajectory]\nkind = "circle"\n')
    rec = Recorder(
        tmp_path / name,
        {
            "run": {"plan": "circle", "variant": "ppc", "connection": "inproc"},
            "config": {"trajectory.kind": "circle"},
        },
        plan,
    )
    steps = SyntheticFlight(rate_hz=50, duration_s=2.0, **kw).run(rec, t0_ns=T0)  # type: ignore[arg-type]
    rec.finish({"outcome": "landed", "steps": steps})
    return tmp_path / name, steps


def test_round_trip_through_mcaps_reader_every_topic_schema_metadata_attachment(tmp_path: Path) -> None:
    path, steps = _flight_log(tmp_path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert set(TOPICS) <= set(topics)
        for topic, ch in topics.items():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            assert schema.name == TOPICS[topic].schema_name
            assert json.loads(schema.data)["type"] == "object"
        counts = {
            topics_id.topic: summary.statistics.channel_message_counts.get(cid, 0)
            for cid, topics_id in summary.channels.items()
        }
        for topic in (
            "/vehicle/local_position",
            "/control/critic",
            "/setpoint",
            "/loop/timing",
            "/pose",
            "/tf",
            "/mavlink/out",
        ):
            assert counts[topic] == steps, topic
        assert counts["/mavlink/in"] >= 2 * steps
        assert counts["/events"] == 2 and counts["/flight/phase"] == 2
        msgs = {}
        for _s, ch, m in reader.iter_messages():
            msgs.setdefault(ch.topic, []).append((m.log_time, json.loads(m.data)))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = list(reader.iter_attachments())
    assert meta["run"]["variant"] == "ppc" and meta["config"]["trajectory.kind"] == "circle"
    assert meta["summary"]["outcome"] == "landed" and meta["summary"]["steps"] == str(steps)
    assert meta["summary"]["dropped"] == "0"
    assert [a.name for a in atts] == ["plan.toml"] and b'kind = "circle"' in atts[0].data
    # every own message carries t_s and exactly its schema's required fields
    for topic, items in msgs.items():
        schema = TOPICS[topic].schema
        for _t, m in items:
            assert "t_s" in m
            if schema["title"].startswith("foxglove."):  # upstream's schema, with our t_s beside it
                assert set(schema["required"]) <= set(m), topic
            elif "required" in schema:
                assert set(m) == set(schema["required"]), topic
    lp = msgs["/vehicle/local_position"]
    assert lp[0][0] == T0 and lp[1][0] == T0 + 20_000_000
    assert lp[1][1]["t_s"] == pytest.approx(0.02)
    # NaN is written as null (valid JSON), the rest of the critic message intact
    assert msgs["/control/critic"][0][1]["lambda_min_N"] is None
    assert msgs["/control/critic"][1][1]["lambda_min_N"] == 0.3
    # Foxglove messages
    log0 = msgs["/events"][0][1]
    assert (
        log0["level"] == 2
        and log0["message"] == "armed"
        and log0["timestamp"] == {"sec": T0 // 10**9, "nsec": 0}
    )
    pose = msgs["/pose"][1][1]
    assert pose["frame_id"] == "ned"
    assert pose["pose"]["orientation"]["w"] == pytest.approx(math.cos(0.05))
    root, tf = msgs["/tf"][1][1]["transforms"]  # the z-up root above ned, then the body
    assert root["parent_frame_id"] == "enu" and root["child_frame_id"] == "ned"
    assert tf["parent_frame_id"] == "ned" and tf["translation"] == pose["pose"]["position"]
    # raw MAVLink round-trips byte-exactly
    import base64

    frame = base64.b64decode(msgs["/mavlink/in"][0][1]["data_b64"])
    assert frame[0] == 0xFD and frame[7:10] == (32).to_bytes(3, "little")


def test_our_reader_agrees_with_mcap_on_a_finished_file(tmp_path: Path) -> None:
    path, steps = _flight_log(tmp_path)
    log = read_log(path)
    assert log.status == FINISHED and log.error is None
    assert log.count("/control/error") == steps
    assert np.all(np.diff(log.topics["/control/error"].log_time_ns) > 0)
    assert log.metadata["run"]["plan"] == "circle"
    assert log.attachments[0].name == "plan.toml"
    only = read_log(path, topics=["/control/error"])
    assert only.topics["/control/error"].messages is not None
    assert only.topics["/mavlink/in"].messages is None and only.count("/mavlink/in") == log.count(
        "/mavlink/in"
    )


def test_our_reader_matches_mcaps_own_reader_message_for_message(tmp_path: Path) -> None:
    path, _ = _flight_log(tmp_path, seq_drop_every=7)
    with open(path, "rb") as f:
        theirs: dict[str, list[tuple[int, dict]]] = {}
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=True):
            theirs.setdefault(ch.topic, []).append((m.log_time, json.loads(m.data)))
    log = read_log(path)
    assert log.indexed  # through the summary and message indexes, not the streaming fallback
    ours = {
        topic: list(zip(d.log_time_ns.tolist(), d.messages or [], strict=True))
        for topic, d in log.topics.items()
        if d.count
    }
    assert ours == theirs
    assert {t: len(v) for t, v in ours.items()} == {t: len(v) for t, v in theirs.items()}
    # the streaming (truncated-file) path gives the same messages for the same bytes
    cut = tmp_path / "nofooter.mcap"
    cut.write_bytes(path.read_bytes()[:-200])
    streamed = read_log(cut)
    assert streamed.status == TRUNCATED and not streamed.indexed
    assert streamed.messages("/control/critic") == log.messages("/control/critic")


def test_a_finished_file_without_message_indexes_reads_the_same(tmp_path: Path) -> None:
    path = tmp_path / "chunkindex.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=2048, compression=CompressionType.ZSTD, index_types=IndexType.CHUNK)
        writer.start(profile="", library="test")
        sid = writer.register_schema("s", "jsonschema", b'{"type": "object"}')
        a = writer.register_channel("/a", "json", sid)
        b = writer.register_channel("/b", "json", sid)
        for k in range(500):
            writer.add_message(a if k % 3 else b, T0 + 1000 * (k // 2), json.dumps({"k": k}).encode(), T0)
        writer.finish()
    log = read_log(path)
    assert log.finished and log.indexed
    with open(path, "rb") as f:
        theirs = [json.loads(m.data)["k"] for _s, ch, m in make_reader(f).iter_messages() if ch.topic == "/a"]
    assert [m["k"] for m in log.messages("/a")] == theirs and len(theirs) == 333
    assert log.count("/b") == 167 and log.topics["/b"].log_time_ns.tolist() == sorted(
        T0 + 1000 * (k // 2) for k in range(0, 500, 3)
    )
    only_b = read_log(path, topics=["/b"])
    assert only_b.topics["/a"].messages is None and only_b.count("/a") == 333


def test_numpy_values_are_copied_when_written(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "np.mcap", {}, None)
    p = np.array([1.0, 2.0, 3.0])
    rec.write(
        "/vehicle/local_position",
        T0,
        {"t_s": 0.0, "time_boot_ms": np.int64(5), "position_ned_m": p, "velocity_ned_mps": np.zeros(3)},
    )
    p[:] = 99.0  # the caller reuses its array right away
    rec.finish({})
    m = read_log(tmp_path / "np.mcap").messages("/vehicle/local_position")[0]
    assert m["position_ned_m"] == [1.0, 2.0, 3.0] and m["time_boot_ms"] == 5


def test_unencodable_messages_are_counted_as_drops_not_raised(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "bad.mcap", {}, None)
    for k in range(3):
        rec.write("/flight/phase", T0 + k, {"t_s": 0.0, "phase": object()})
    rec.write("/flight/phase", T0 + 5, {"t_s": 0.0, "phase": "ok"})
    rec.finish({})
    assert rec.dropped == 3
    assert [m["phase"] for m in read_log(tmp_path / "bad.mcap").messages("/flight/phase")] == ["ok"]


def test_drops_are_counted_when_the_queue_is_full(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "drop.mcap", {}, None, queue_size=10)
    n = 20_000
    for k in range(n):
        rec.write("/loop/timing", T0 + k, {"t_s": k * 1e-3, "dt_s": 0.004, "compute_s": 0.001, "missed": 0})
    rec.finish({})
    log = read_log(tmp_path / "drop.mcap")
    assert rec.dropped > 0
    assert log.count("/loop/timing") + rec.dropped == n
    assert log.metadata["summary"]["dropped"] == str(rec.dropped)
    warnings = [e["message"] for e in log.messages("/events") if e["level"] == 3]
    assert warnings and "dropped" in warnings[0]
    assert sum(int(w.split("dropped ")[1].split()[0]) for w in warnings) == rec.dropped


def test_finish_is_idempotent_and_thread_safe_and_later_writes_are_not_logged(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "fin.mcap", {}, None)
    rec.event(T0, "info", "x")
    results: list[Path] = []
    threads = [
        threading.Thread(target=lambda: results.append(rec.finish({"by": "thread"}))) for _ in range(4)
    ]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert results == [tmp_path / "fin.mcap"] * 4
    assert rec.finish({"by": "again"}) == tmp_path / "fin.mcap"
    rec.event(T0 + 1, "info", "after")
    rec.write("/loop/timing", T0 + 2, {"t_s": 0.0})
    # after the log's end: counted apart, not as queue-full drops (no "dropped" warning at the end)
    assert rec.after_close == 2 and rec.dropped == 0
    log = read_log(tmp_path / "fin.mcap")
    assert log.finished and log.metadata["summary"]["by"] == "thread"
    events = log.topics["/events"].messages or []
    assert [e["message"] for e in events] == ["x"]


def test_unfinished_recorder_is_finished_at_interpreter_exit(tmp_path: Path) -> None:
    path = tmp_path / "exit.mcap"
    code = (
        "from offboard.recording import Recorder\n"
        f"r = Recorder({str(path)!r}, {{'run': {{'plan': 'p'}}}}, None)\n"
        "r.event(1, 'info', 'bye')\n"
        "raise SystemExit(3)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, timeout=60)
    assert proc.returncode == 3
    log = read_log(path)
    assert log.finished and log.metadata["summary"]["exit"] == "atexit"
    assert log.messages("/events")[0]["message"] == "bye"


def test_every_truncation_point_reads_a_prefix_and_salvages_it(tmp_path: Path) -> None:
    path, _ = _flight_log(tmp_path)
    data = path.read_bytes()
    full = read_log(path)
    want = [m["t_s"] for m in full.messages("/control/error")]
    previous = -1
    for cut in np.linspace(200, len(data) - 1, 23).astype(int):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        log = read_log(part)
        assert log.status == TRUNCATED and log.error
        got = [m["t_s"] for m in log.messages("/control/error")]
        assert got == want[: len(got)]  # a prefix, in order, nothing invented
        assert len(got) >= previous
        previous = len(got)
        out = salvage(part)
        assert out.output == recovered_path(part) and out.output.name == f"cut{cut}.recovered.mcap"
        assert part.read_bytes() == data[:cut]  # original untouched
        rec = read_log(out.output)
        assert rec.finished
        assert [m["t_s"] for m in rec.messages("/control/error")] == got
        assert rec.metadata["recovery"]["source_finished"] == "false"
        if got:  # run/config metadata and the plan come before the first chunk
            assert rec.metadata["run"]["plan"] == "circle"
            assert [a.name for a in rec.attachments] == ["plan.toml"]
        assert rec.message_count == log.message_count
    assert previous == len(want)  # the last cut, just before the end, loses no message


def test_a_chunk_cut_in_the_middle_still_gives_up_its_complete_zstd_blocks(tmp_path: Path) -> None:
    path = tmp_path / "big.mcap"
    rec = Recorder(path, {"run": {"plan": "big"}}, None, flush_interval_s=1e6)  # chunks close on size only
    for k in range(6000):
        rec.write(
            "/control/error",
            T0 + k,
            {"t_s": k * 1e-3, "position_m": [k * 1e-6, 2.0, 3.0], "velocity_mps": [0.1, 0.2, 0.3]},
        )
    rec.finish({})
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    first = min(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert first.uncompressed_size > 200_000  # several 128 KiB zstd blocks
    cut = tmp_path / "midchunk.mcap"
    cut.write_bytes(path.read_bytes()[: first.chunk_start_offset + int(first.chunk_length * 0.9)])
    log = read_log(cut)
    got = [m["t_s"] for m in log.messages("/control/error")]
    assert log.status == TRUNCATED and len(got) > 1000  # none of this chunk's messages were in another
    assert got == [k * 1e-3 for k in range(len(got))]
    out = salvage(cut)
    assert out.partial_chunk_messages == len(got) and read_log(out.output).count("/control/error") == len(got)


def test_salvage_of_a_finished_file_copies_everything(tmp_path: Path) -> None:
    path, _ = _flight_log(tmp_path)
    out = salvage(path)
    a, b = read_log(path), read_log(out.output)
    assert out.was_finished and b.finished
    assert {k: v.count for k, v in a.topics.items()} == {k: v.count for k, v in b.topics.items()}
    assert a.messages("/control/critic") == b.messages("/control/critic")
    assert set(b.metadata) == {"run", "config", "summary", "recovery"}
    assert b.schemas == a.schemas


def test_bad_files_give_one_line_errors_naming_the_path(tmp_path: Path) -> None:
    cases = {"missing.mcap": None, "empty.mcap": b"", "text.mcap": b"hello world, not a log\n"}
    for name, content in cases.items():
        p = tmp_path / name
        if content is not None:
            p.write_bytes(content)
        with pytest.raises(LogError) as info:
            read_log(p)
        assert str(p) in str(info.value) and "\n" not in str(info.value)


def test_an_existing_log_is_never_overwritten_and_an_unwritable_one_is_one_line(tmp_path: Path) -> None:
    first = tmp_path / "flight.mcap"
    Recorder(first, {"run": {"plan": "a"}}, None).finish({})
    before = first.read_bytes()
    with pytest.raises(LogError, match="already exists"):
        Recorder(first, {"run": {"plan": "b"}}, None)
    assert first.read_bytes() == before
    with pytest.raises(LogError) as info:
        Recorder(Path("/dev/full"), {}, None) if Path("/dev/full").exists() else Recorder(tmp_path, {}, None)
    assert "\n" not in str(info.value)


def test_default_log_path(tmp_path: Path) -> None:
    now = datetime(2026, 5, 4, 3, 2, 1, tzinfo=UTC)
    p = default_log_path("flights/circle.toml", tmp_path / "flights" / "logs", now=now)
    assert p == tmp_path / "flights" / "logs" / "20260504T030201Z_circle.mcap"
    assert p.parent.is_dir()
    p.write_bytes(b"")
    assert (
        default_log_path("circle", tmp_path / "flights" / "logs", now=now).name
        == "20260504T030201Z_circle_1.mcap"
    )
    assert default_log_path("my plan/../x y", tmp_path, now=now).name == "20260504T030201Z_x_y.mcap"


def test_flushes_while_running_so_a_reader_sees_recent_data(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "live.mcap", {}, None)
    for k in range(100):
        rec.write("/loop/timing", T0 + k, {"t_s": k * 1e-3, "dt_s": 0.004, "compute_s": 0.001, "missed": 0})
    deadline = time.monotonic() + 5.0
    count = 0
    while time.monotonic() < deadline:
        count = read_log(tmp_path / "live.mcap").count("/loop/timing")
        if count == 100:
            break
        time.sleep(0.1)
    rec.finish({})
    assert count == 100  # on disk (unfinished file) within the flush interval, long before finish()


def _timing(k: int) -> dict[str, object]:
    return {"t_s": k * 4e-3, "dt_s": 0.004, "compute_s": 0.0002, "missed": False}


def _chunks(path: Path) -> int:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return len(summary.chunk_indexes)


def test_paced_writer_writes_only_in_the_loops_idle_windows(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from offboard.recording import recorder as recmod

    monkeypatch.setattr(recmod, "PACE_LAPSE_S", 0.5)  # a busy CI machine's 2 ms sleep is never a lapse
    rec = Recorder(tmp_path / "paced.mcap", {}, None)
    rec.pace(time.monotonic() + 0.001)
    time.sleep(0.05)  # the writer is now waiting for windows
    # A loop that is never idle: every window is already over when it is announced. Nothing is written.
    end = time.monotonic() + 0.3
    k = 0
    while time.monotonic() < end:
        rec.write("/loop/timing", T0 + k, _timing(k))
        rec.pace(time.monotonic() - 1e-3)
        k += 1
        time.sleep(0.002)
    assert rec.queued == k and rec.written == 0
    # Windows with room: the backlog goes out within them, and chunks close in them (by message count).
    end = time.monotonic() + 1.0
    while time.monotonic() < end and (rec.queued or rec.written < recmod.PACED_CHUNK_MESSAGES):
        rec.write("/loop/timing", T0 + k, _timing(k))
        k += 1
        rec.pace(time.monotonic() + 0.003)
        time.sleep(0.004)
    assert rec.queued <= 1 and rec.written >= k - 1
    # Pacing stops: the writer writes freely again after PACE_LAPSE_S.
    for _ in range(10):
        rec.write("/loop/timing", T0 + k, _timing(k))
        k += 1
    time.sleep(recmod.PACE_LAPSE_S + 0.1)
    assert rec.queued == 0 and rec.written == k
    rec.finish({})
    assert read_log(tmp_path / "paced.mcap").count("/loop/timing") == k
    assert rec.dropped == 0


def test_paced_writer_never_drops_for_pacing_a_backlog_goes_out_past_the_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from offboard.recording import recorder as recmod

    monkeypatch.setattr(recmod, "PACE_LAPSE_S", 0.5)
    rec = Recorder(tmp_path / "backlog.mcap", {}, None)
    n = recmod.PACED_BACKLOG + 2000
    rec.pace(time.monotonic() - 1e-3)
    for k in range(n):
        rec.write("/loop/timing", T0 + k, _timing(k))
    end = time.monotonic() + 5.0
    while time.monotonic() < end and rec.queued > recmod.PACED_BACKLOG:
        rec.pace(time.monotonic() - 1e-3)  # still never idle
        time.sleep(0.002)
    assert rec.queued <= recmod.PACED_BACKLOG  # written past closed windows down to the backlog limit
    rec.finish({})
    assert rec.dropped == 0 and read_log(tmp_path / "backlog.mcap").count("/loop/timing") == n


def test_paced_chunks_close_by_message_count(tmp_path: Path) -> None:
    from offboard.recording import recorder as recmod

    rec = Recorder(tmp_path / "chunks.mcap", {}, None, flush_interval_s=1e6)  # never by time
    n = 5 * recmod.PACED_CHUNK_MESSAGES
    for k in range(n):
        rec.write("/loop/timing", T0 + k, _timing(k))
        if k % 20 == 19:
            rec.pace(time.monotonic() + 0.01)
            time.sleep(0.003)
    rec.finish({})
    assert _chunks(tmp_path / "chunks.mcap") >= 4  # ~one per PACED_CHUNK_MESSAGES, plus finish's
