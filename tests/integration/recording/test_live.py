"""The live view (docs/live.md): foxglove-sdk's WebSocket server, watched by a real WebSocket client
(tests/helpers/foxglove_ws.py), during a real flight (`offboard demo --live` over loopback UDP)."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from offboard.errors import OffboardError
from offboard.flight.session import live_view
from offboard.recording import TOPICS, Recorder
from offboard.recording.encoding import encode_json
from offboard.recording.live import LiveServer, parse_live_address
from offboard.recording.reader import read_log
from tests.helpers.foxglove_ws import LiveClient
from tests.helpers.interrupt import interrupt_while_tracking
from tests.helpers.paths import FLIGHTS, ROOT
from tests.helpers.synthetic import SyntheticFlight

T0 = 1_700_000_000_000_000_000


def test_every_log_topic_is_advertised_with_the_logs_schema_and_messages_arrive_as_published() -> None:
    with LiveServer(0) as server:
        client = LiveClient(server.url).open()
        try:
            assert client.subprotocol is not None
            client.wait_advertised(list(TOPICS))
            for topic, spec in TOPICS.items():
                ch = client.channels[topic]
                assert ch["encoding"] == "json"
                assert ch["schemaEncoding"] == "jsonschema"
                assert ch["schemaName"] == spec.schema_name
                assert json.loads(ch["schema"]) == spec.schema
            client.subscribe(["/pose", "/control/error"])
            sent = {
                "/pose": encode_json({"t_s": 1.0, "frame_id": "ned", "pose": {"position": {"x": 1.5}}}),
                "/control/error": encode_json({"t_s": 1.0, "position_m": [0.1, -0.2, None]}),
            }
            # Publish until the subscription has taken effect on the server (it is asynchronous).
            stop = threading.Event()

            def publish() -> None:
                i = 0
                while not stop.wait(0.01):
                    for topic, data in sent.items():
                        server.publish(topic, T0 + i, data)
                    i += 1

            t = threading.Thread(target=publish, daemon=True)
            t.start()
            try:
                got = client.receive({"/pose": 3, "/control/error": 3}, timeout_s=10.0)
            finally:
                stop.set()
                t.join()
            for topic, msgs in got.items():
                assert all(m.payload == sent[topic] for m in msgs)
                assert all(m.log_time_ns >= T0 for m in msgs)
            # a topic the list does not know is advertised when first published, as in the log
            server.publish("/extra/thing", T0, b'{"t_s":0}')
            client.wait_advertised(["/extra/thing"])
            assert client.channels["/extra/thing"]["schemaName"] == "offboard.Any"
        finally:
            client.close()
        assert server.published > 0


def test_the_recorder_taps_every_message_it_logs_and_a_failing_tap_never_costs_the_log(
    tmp_path: Path,
) -> None:
    tapped: list[tuple[str, int, bytes]] = []
    rec = Recorder(tmp_path / "tapped.mcap", {"run": {"plan": "t"}}, None)
    rec.tap = lambda topic, ns, data: tapped.append((topic, ns, data))
    SyntheticFlight(rate_hz=50, duration_s=1.0).run(rec, t0_ns=T0)
    rec.finish({})
    from mcap.reader import make_reader

    with open(tmp_path / "tapped.mcap", "rb") as f:
        logged = [
            (c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    assert tapped == logged and len(logged) > 500  # the same messages, bytes and times, in writing order

    def broken(topic: str, ns: int, data: bytes) -> None:
        raise RuntimeError("client gone")

    rec = Recorder(tmp_path / "broken.mcap", {"run": {"plan": "t"}}, None)
    rec.tap = broken
    steps = SyntheticFlight(rate_hz=50, duration_s=1.0).run(rec, t0_ns=T0)
    rec.finish({})
    assert rec.tap is None and rec.error is None and rec.dropped == 0
    fl = read_log(tmp_path / "broken.mcap")
    assert fl.finished and fl.count("/control/error") == steps


def test_a_port_in_use_is_a_one_line_error_and_stop_is_idempotent() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(OffboardError, match=rf"^--live: cannot serve on 127\.0\.0\.1:{port}: .*in use"):
            LiveServer(port)
    server = LiveServer(0)
    server.stop()
    server.stop()
    server.publish("/pose", T0, b"{}")  # after stop: ignored, no error


def test_the_session_stops_the_server_when_the_flight_raises() -> None:
    with pytest.raises(KeyboardInterrupt), live_view("127.0.0.1:0", False, "demo") as server:
        assert server is not None
        port = server.port
        with LiveClient(server.url) as client:
            client.wait_advertised(["/pose"])
            raise KeyboardInterrupt
    # the port is free again (foxglove-sdk's stop closes the listener asynchronously: seen up to 0.2 s later)
    for _ in range(50):
        try:
            LiveServer(port).stop()
            break
        except OffboardError:
            time.sleep(0.1)
    else:
        pytest.fail(f"port {port} still taken 5 s after the server stopped")


@pytest.mark.parametrize(
    ("text", "expected"),
    [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)), ("[::1]:0", ("::1", 0))],
)
def test_live_addresses(text: str, expected: tuple[str, int]) -> None:
    assert parse_live_address(text) == expected


@pytest.mark.parametrize("text", ["abc", "host:", "70000", "-1"])
def test_a_bad_live_address_names_itself(text: str) -> None:
    with pytest.raises(OffboardError, match=rf"^--live {re.escape(text)}: not a port"):
        parse_live_address(text)


# --- the CLI ---------------------------------------------------------------------------------------------


def _offboard(*args: str, prelude: str = "", timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    code = f"{prelude}\nfrom offboard.cli import main\nraise SystemExit(main({list(args)!r}))"
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        cwd=ROOT,
    )


def test_cli_live_errors_are_one_line_and_come_before_flying(tmp_path: Path) -> None:
    hover = str(FLIGHTS / "hover.toml")
    log = str(tmp_path / "x.mcap")
    # foxglove-sdk not installed (its import fails, as it does without the extra)
    r = _offboard("demo", hover, "--live", "--log", log, prelude="import sys; sys.modules['foxglove'] = None")
    assert r.returncode == 2, r.stderr
    assert r.stderr == "offboard demo: error: --live needs the optional extra: pip install 'offboard[live]'\n"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = _offboard("demo", hover, "--live", str(port), "--log", log)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and f"127.0.0.1:{port}" in r.stderr and "in use" in r.stderr
    r = _offboard("fly", hover, "--live", "--no-log")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "drop --no-log" in r.stderr, r.stderr
    r = _offboard("demo", hover, "--live", "port", "--log", log)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--live port: not a port" in r.stderr
    assert "Traceback" not in r.stderr
    assert not Path(log).exists()  # nothing flew, no log was started


def test_a_client_watches_pose_and_error_live_during_a_demo_flight(tmp_path: Path) -> None:
    log = tmp_path / "live.mcap"
    plan = tmp_path / "hover.toml"  # hover for 3 s; --speed 2 as the other loopback flights (a loaded
    # machine's stall must stay under the plan's stale-telemetry limit, 0.5 s of vehicle time)
    plan.write_text((FLIGHTS / "hover.toml").read_text().replace("duration_s = 10.0", "duration_s = 3.0"))
    argv = [sys.executable, "-m", "offboard", "demo", str(plan), "--speed", "2"]
    argv += ["--disturbance", "none", "--live", "0", "--log", str(log), "--json"]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        cwd=ROOT,
    )
    client: LiveClient | None = None
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        found = re.search(r"live view on (ws://\S+)", line)
        assert found, line
        client = LiveClient(found.group(1)).open()
        client.wait_advertised(["/pose", "/control/error"])
        client.subscribe(["/pose", "/control/error"])
        got = client.receive({"/pose": 20, "/control/error": 20}, timeout_s=60.0)
        assert proc.poll() is None, "the messages came during the flight"
        client.close()
        client = None
        out, err = proc.communicate(timeout=120)
    finally:
        if client is not None:
            client.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["outcome"] == "completed"
    pose = got["/pose"][-1].json()
    assert pose["frame_id"] == "ned" and set(pose["pose"]["position"]) == {"x", "y", "z"}
    error = got["/control/error"][-1].json()
    assert len(error["position_m"]) == 3 and len(error["velocity_mps"]) == 3 and error["t_s"] > 0
    # the log is the same flight: every message seen live is in it, byte for byte, at the same log time
    from mcap.reader import make_reader

    logged: dict[str, set[tuple[int, bytes]]] = {"/pose": set(), "/control/error": set()}
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(logged)):
            logged[channel.topic].add((message.log_time, message.data))
    for topic, msgs in got.items():
        assert {(m.log_time_ns, m.payload) for m in msgs} <= logged[topic]
    assert read_log(log).finished


# --- docs/foxglove-layout.json ---------------------------------------------------------------------------


def _field_of(schema: dict[str, object], path: str) -> bool:
    """Whether ``field.sub[0]`` names a property of ``schema`` (arrays indexed, objects descended)."""
    node: object = schema
    for part in re.findall(r"[A-Za-z_][A-Za-z0-9_]*|\[\d+\]", path):
        if not isinstance(node, dict):
            return False
        if part.startswith("["):
            if node.get("type") != "array":
                return False
            node = node.get("items", {})
            continue
        props = node.get("properties")
        if not isinstance(props, dict) or part not in props:
            return False
        node = props[part]
    return True


def test_the_foxglove_layout_names_only_log_topics_and_fields() -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    configs = layout["configById"]
    # every panel placed in the mosaic has a config, and every config is placed
    placed: list[str] = []

    def walk(node: object) -> None:
        if isinstance(node, str):
            placed.append(node)
        else:
            assert isinstance(node, dict)
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert sorted(placed) == sorted(configs)
    kinds = {panel.split("!")[0] for panel in configs}
    assert {"3D", "Plot", "Log", "StateTransitions"} <= kinds
    paths = [p["value"] for c in configs.values() for p in c.get("paths", [])]
    assert len(paths) >= 20
    for path in paths:
        topic, _, field_path = path.partition(".")
        assert topic in TOPICS, path
        assert _field_of(TOPICS[topic].schema, field_path), path
    assert configs["Log!events"]["topicToRender"] == "/events"
    assert set(configs["3D!offboard"]["topics"]) <= set(TOPICS)
    assert "/control/envelope.lower[0]" in paths and "/control/error.position_m[0]" in paths


def test_ctrl_c_with_live_lands_finishes_the_log_and_exits(tmp_path: Path) -> None:
    log = tmp_path / "interrupted.mcap"
    argv = [sys.executable, "-m", "offboard", "demo", str(FLIGHTS / "hover.toml"), "--speed", "2"]
    argv += ["--disturbance", "none", "--live", "0", "--log", str(log), "--json"]
    code, out, err = interrupt_while_tracking(argv, log)
    assert code == 1, err
    assert json.loads(out.strip().splitlines()[-1])["reason"] == "interrupted: landed and disarmed"
    assert "Traceback" not in err and "live view on ws://127.0.0.1:" in err
    assert read_log(log).finished
