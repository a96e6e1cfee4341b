"""MAVLink endpoint: a :class:`Simulation` behind UDP links that behave like PX4 SITL's.

Links (PX4 ``px4-rc.mavlink``): the API/offboard link binds 14580 and sends to 127.0.0.1:14540 in
"onboard" mode; the GCS link binds 18570 and sends to 127.0.0.1:14550 in "normal" mode with SITL's 50 Hz
overrides. Both start streaming at once (HEARTBEAT included) and latch the first peer that sends to them.
MAVLink 2, sysid 1, compid 1. Encoding, decoding and CRCs are pymavlink's (``development`` dialect, as
PX4 builds).

Threads: one reader thread per link (the only code that reads its socket) and one simulation thread
that advances simulated time at ``speed`` x wall clock and sends the streams. The simulation object is
shared under one lock.

Stream rates are in simulated time, as in PX4 SITL (whose clock is the simulator's): at ``--speed 5``
a 50 Hz stream arrives 250 times per wall-clock second. The HEARTBEAT is additionally sent at least once per
wall-clock second so clients' wall-clock heartbeat timeouts hold at any speed.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from typing import Any, cast

from pymavlink.dialects.v20 import development as mavlink

from sim_bridge.links import STREAMABLE, FaultySocket, Link, LinkConfig, ServerConfig
from sim_bridge.params import SPEED_SCALED_PARAMS
from sim_bridge.receiver import Receiver
from sim_bridge.signing import VehicleSigning
from sim_bridge.simulation import Simulation
from sim_bridge.streams import StreamBuilder

__all__ = ["STREAMABLE", "LinkConfig", "ServerConfig", "SimServer"]  # re-exported: the server's API

log = logging.getLogger("sim_bridge.server")


class SimServer:
    """Serve a Simulation over MAVLink/UDP. ``start()`` binds and starts the threads; ``stop()`` ends them."""

    def __init__(
        self,
        sim: Simulation,
        config: ServerConfig | None = None,
        wall_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.sim = sim
        self.config = config or ServerConfig()
        if not (math.isfinite(self.config.speed) and self.config.speed > 0.0):
            raise ValueError(f"speed must be a finite number > 0, got {self.config.speed!r}")
        self.lock = threading.RLock()
        self._clock = wall_clock
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.links: dict[str, Link] = {}
        self.gcs_seen = False  # a GCS HEARTBEAT arrived
        self.streams = StreamBuilder(
            sim, int(time.time() * 1e6) - int(sim.time_s * 1e6), int(time.time() * 1e6) & 0xFFFFFFFFFFFFFFFF
        )
        self.achieved_speed = 0.0
        # MAVLink 2 signing (docs/signing.md): the key from the config or SETUP_SIGNING, MAV_SIGN_CFG live
        self.signing = VehicleSigning(self.config.signing_key, lambda: int(sim.params["MAV_SIGN_CFG"]))
        self._reject_told = False
        self.receiver = Receiver(self)
        # PX4_SIM_SPEED_FACTOR semantics: clients keep wall-clock rates, so the failsafe timeouts scale
        # with the speed (unless the Simulation was configured for this speed already)
        factor = self.config.speed / sim.config.speed_factor
        if factor != 1.0:
            for name in SPEED_SCALED_PARAMS:
                sim.params._values[name] = sim.params[name] * factor
            sim.params.version += 1

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        cfg = self.config
        for lc in cfg.links():
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((lc.bind_host, lc.bind_port))
            except OSError as exc:
                sock.close()
                self._close_sockets()
                raise OSError(
                    f"sim-bridge: cannot bind {lc.name} link to {lc.bind_host}:{lc.bind_port}: "
                    f"{exc.strerror or exc}"
                ) from None
            if cfg.faults.link_active:  # docs/faults.md: the link faults sit on the socket
                sock = cast(
                    socket.socket, FaultySocket(sock, cfg.faults, cfg.fault_seed, lc.name, self._fault_clock)
                )
            sock.settimeout(0.1)
            tx = mavlink.MAVLink(None, srcSystem=cfg.sysid, srcComponent=cfg.compid)
            link = Link(lc, sock, tx, (lc.remote_host, lc.remote_port))
            self.signing.add_sender(tx, link.tx_lock, len(self.links))  # link id: 0 api, 1 gcs, 2 truth
            for msgid, hz in lc.rates_hz.items():
                link.intervals_s[msgid] = 1.0 / hz
                link.next_due_s[msgid] = 0.0
            self.links[lc.name] = link
        for link_id, link in enumerate(self.links.values()):
            t = threading.Thread(
                target=self._reader,
                args=(link, link_id),
                name=f"sim-bridge-rx-{link.cfg.name}",
                daemon=True,
            )
            self._threads.append(t)
        self._threads.append(threading.Thread(target=self._sim_loop, name="sim-bridge-sim", daemon=True))
        for t in self._threads:
            t.start()

    def _fault_clock(self) -> tuple[float, float | None]:
        return self.sim.time_s, self.sim.fault_clock_s

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout_s)
        self._threads.clear()
        self._close_sockets()

    def _close_sockets(self) -> None:
        for link in self.links.values():
            with contextlib.suppress(OSError):
                link.sock.close()

    def __enter__(self) -> SimServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def ports(self) -> dict[str, int]:
        return {name: link.port for name, link in self.links.items()}

    @property
    def api_port(self) -> int:
        return self.links["api"].port

    @property
    def gcs_port(self) -> int | None:
        link = self.links.get("gcs")
        return link.port if link else None

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "speed": self.config.speed,
            "sysid": self.config.sysid,
            "compid": self.config.compid,
            "signing": "required" if self.signing.enforcing else ("on" if self.signing.key else "off"),
        }
        for name, link in self.links.items():
            out[f"{name}_port"] = link.port
            out[f"{name}_listen"] = f"{link.cfg.bind_host}:{link.port}"
            out[f"{name}_remote"] = f"{link.remote[0]}:{link.remote[1]}"
        return out

    # ------------------------------------------------------------------ sending
    def send(self, link: Link, msg: Any) -> None:
        link.send(msg)

    def _sim_loop(self) -> None:
        speed = self.config.speed
        tick = self.config.tick_s
        wall0 = self._clock()
        sim0 = self.sim.time_s
        max_behind_s = 0.2 * speed
        rate_t0, rate_sim0 = wall0, sim0
        last_warn = -1e9
        while not self._stop.is_set():
            now = self._clock()
            try:
                with self.lock:
                    target = sim0 + (now - wall0) * speed
                    behind = target - self.sim.time_s
                    if behind > max_behind_s:  # cannot keep up: let simulated time slip
                        sim0 -= behind - max_behind_s
                        target = self.sim.time_s + max_behind_s
                        if now - last_warn >= 10.0:
                            last_warn = now
                            log.warning(
                                "simulation cannot keep up with speed x%g; simulated time slips", speed
                            )
                    self._advance(target, now)
                    self.flush_statustexts()
            except Exception:  # never let the vehicle die silently
                log.exception("simulation step failed")
            if now - rate_t0 >= 2.0:
                self.achieved_speed = (self.sim.time_s - rate_sim0) / (now - rate_t0)
                rate_t0, rate_sim0 = now, self.sim.time_s
            elapsed = self._clock() - now
            self._stop.wait(max(0.0, tick - elapsed))

    def _advance(self, target_s: float, now_wall: float) -> None:
        """Step the simulation to target_s, stopping at every stream's due time so that each stream
        keeps its simulated-time rate exactly, whatever the wall-clock tick."""
        sim = self.sim
        dt = sim.dt_s
        for _ in range(100000):
            t = sim.time_s
            nxt = target_s
            for link in self.links.values():
                for due in link.next_due_s.values():
                    if due < nxt:
                        nxt = due
            if nxt > t + 0.5 * dt:
                sim.step(max(nxt - t, dt))
            for link in self.links.values():
                self._send_streams(link, now_wall)
            if sim.time_s >= target_s - 0.5 * dt:
                return

    def _send_streams(self, link: Link, now_wall: float) -> None:
        t = self.sim.time_s
        tol = 0.5 * self.sim.dt_s  # due within half a physics step: now (time moves in whole steps)
        for msgid, interval in link.intervals_s.items():
            due = link.next_due_s.get(msgid, 0.0)
            if msgid == 0 and now_wall - link.last_hb_wall >= 1.0:
                due = -1.0  # wall-clock floor for the heartbeat
            if t + tol < due:
                continue
            link.next_due_s[msgid] = due + interval if due + interval > t else t + interval
            if msgid == 0:
                link.last_hb_wall = now_wall
            self.send_message(link, msgid)

    def send_message(self, link: Link, msgid: int, param2: float = 0.0, requested: bool = False) -> bool:
        """Build and send one message by id; False if it is not available."""
        msg = self.streams.build(link, msgid, param2, requested)
        if msg is None:
            return False
        if isinstance(msg, list):
            for m in msg:
                self.send(link, m)
        else:
            self.send(link, msg)
        return True

    def flush_statustexts(self) -> None:
        texts = self.sim.drain_statustexts()
        if not texts:
            return
        for severity, text in texts:
            data = text.encode("utf-8", "replace")
            chunks = [data[i : i + 50] for i in range(0, len(data), 50)] or [b""]
            self._text_id = (getattr(self, "_text_id", 0) % 65535) + 1
            text_id = self._text_id if len(chunks) > 1 else 0
            for link in self.links.values():
                if not link.cfg.statustexts:
                    continue
                for k, chunk in enumerate(chunks):
                    self.send(link, link.tx.statustext_encode(severity, chunk, text_id, k))

    # ------------------------------------------------------------------ receiving
    def _tell_rejection(self) -> None:
        """Once per run: a STATUSTEXT warning that signing turned a message away (the count is in the
        summary sim-bridge prints when it stops)."""
        if self._reject_told:
            return
        self._reject_told = True
        with self.lock:  # severity 4: MAV_SEVERITY_WARNING
            self.sim.autopilot.texts.append((4, f"MAVLink signing: rejected {self.signing.first_reject}"))

    def _reader(self, link: Link, link_id: int = 0) -> None:
        while not self._stop.is_set():
            try:
                data, addr = link.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if not link.latched:
                link.remote = (addr[0], addr[1])
                link.latched = True
                log.info("%s link: partner IP: %s:%d", link.cfg.name, addr[0], addr[1])
            # a UDP datagram carries whole frames: parse each on its own, so a truncated or garbage
            # datagram can never swallow the start of the next one
            parser = self.signing.parser(link_id)  # robust parsing, signatures checked (docs/signing.md)
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception as exc:  # pymavlink raises on some malformed frames
                link.bad_count += 1
                log.debug("%s link: undecodable datagram: %s", link.cfg.name, exc)
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    if self.signing.rejection(msg, parser, link.cfg.name):
                        self._tell_rejection()
                    else:
                        link.bad_count += 1
                    continue
                link.rx_count += 1
                try:
                    self.receiver.handle(link, msg)
                except Exception:
                    log.exception("%s link: handling %s failed", link.cfg.name, msg.get_type())
