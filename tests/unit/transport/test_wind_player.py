"""The wind player (offboard/px4wind.py) over real UDP against a stand-in for PX4's GCS link that answers
every PARAM_SET with PARAM_VALUE, as PX4 does: values change only when the schedule does, each set is
echoed, and stopping leaves the wind at 0."""

from __future__ import annotations

import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from offboard.px4wind import WindPlayer, param_value_frames


class _FakePx4:
    """Binds a UDP port; records every PARAM_SET and echoes it as PARAM_VALUE from sysid 2."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self.mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
        self.sets: list[tuple[str, float]] = []
        self.params = {"SIH_WIND_N": 0.0, "SIH_WIND_E": 0.0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() != "PARAM_SET" or m.target_system != 2:
                    continue
                name = m.param_id.rstrip("\x00")
                self.sets.append((name, m.param_value))
                self.params[name] = m.param_value
                hb = self.mav.heartbeat_encode(2, 12, 0, 0, 4).pack(self.mav)  # telemetry to skip
                pv = self.mav.param_value_encode(name.encode(), m.param_value, 9, 1000, 5).pack(self.mav)
                self.sock.sendto(hb + pv, peer)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


class _Steps:
    """SIH_WIND_N 2 for the first 0.3 s of the schedule, then 3; E always -1."""

    def wind_from(self, t_s: float) -> tuple[float, float]:
        return (2.0 if t_s < 0.3 else 3.0, -1.0)


def test_player_sets_changes_only_is_echoed_and_stops_in_calm_air() -> None:
    px4 = _FakePx4()
    player = WindPlayer(_Steps(), sysid=2, gcs_port=px4.port, mass_kg=1.0, kdv_n_per_mps=1.0)
    try:
        player.start()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and px4.params["SIH_WIND_N"] != 3.0:
            time.sleep(0.02)
        time.sleep(0.3)  # a few more ticks of an unchanged value
        player.stop()
    finally:
        player.stop()
        px4.close()
    assert player.error is None
    # each value once (no repeats while unchanged), then the calm at the end
    assert px4.sets == [
        ("SIH_WIND_N", 2.0),
        ("SIH_WIND_E", -1.0),
        ("SIH_WIND_N", 3.0),
        ("SIH_WIND_N", 0.0),
        ("SIH_WIND_E", 0.0),
    ], px4.sets
    assert px4.params == {"SIH_WIND_N": 0.0, "SIH_WIND_E": 0.0}
    assert player.sets == 5 and player.echoes == 5
    assert player.echoed == [0.0, 0.0]


def test_param_value_frames_are_found_among_other_messages() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    hb = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    pv = mav.param_value_encode(b"SIH_WIND_N", 1.5, 9, 1000, 5).pack(mav)
    frames = param_value_frames(b"\x00junk" + hb + pv + hb)
    assert frames == [pv]
