"""What sim_bridge does with each MAVLink message it receives (PX4 mavlink_receiver and the command
routing of docs/px4.md): a handler per message type in :attr:`Receiver.HANDLERS`; everything else is
ignored, as PX4 ignores messages it has no handler for. Adding one: a handler method and a table row."""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from typing import Any, ClassVar, Protocol

from sim_bridge import autopilot as ap
from sim_bridge import mission
from sim_bridge.links import Link, ServerConfig
from sim_bridge.param_protocol import param_name, param_set_value, param_value_msg
from sim_bridge.signing import VehicleSigning
from sim_bridge.simulation import Simulation


class SimServer(Protocol):
    """What the receiver uses of the server (server.SimServer), so receiver does not import server."""

    config: ServerConfig
    lock: threading.RLock
    gcs_seen: bool
    sim: Simulation
    signing: VehicleSigning

    def send(self, link: Link, msg: Any) -> None: ...
    def send_message(self, link: Link, msgid: int, param2: float = 0.0, requested: bool = False) -> bool: ...
    def flush_statustexts(self) -> None: ...


log = logging.getLogger("sim_bridge.server")


class Receiver:
    """Runs on a link's reader thread; takes the server's lock around the simulation."""

    def __init__(self, server: SimServer) -> None:
        self.srv = server

    def handle(self, link: Link, msg: Any) -> None:
        handler = self.HANDLERS.get(msg.get_type())
        if handler is not None:
            handler(self, link, msg)
        # everything else: ignored, as PX4 ignores messages it has no handler for

    def _for_me(self, msg: Any, *, broadcast: bool = True) -> bool:
        """target_system is this vehicle (or 0 when broadcast is accepted), target_component 1 or 0."""
        systems = (0, self.srv.config.sysid) if broadcast else (self.srv.config.sysid,)
        return msg.target_system in systems and msg.target_component in (0, self.srv.config.compid)

    def _on_heartbeat(self, link: Link, msg: Any) -> None:
        if msg.type == 6:
            self.srv.gcs_seen = True

    def _on_set_mode(self, link: Link, msg: Any) -> None:
        if msg.target_system != self.srv.config.sysid:
            return
        with self.srv.lock:
            res = self.srv.sim.set_mode(msg.base_mode, msg.custom_mode)
            self.ack(link, 176, res.result, msg.get_srcSystem(), msg.get_srcComponent())
            self.srv.flush_statustexts()

    def _on_position_target(self, link: Link, msg: Any) -> None:
        if not self._for_me(msg):
            return
        with self.srv.lock:
            self.srv.sim.set_position_target_local_ned(
                msg.coordinate_frame,
                msg.type_mask,
                (msg.x, msg.y, msg.z),
                (msg.vx, msg.vy, msg.vz),
                (msg.afx, msg.afy, msg.afz),
                msg.yaw,
                msg.yaw_rate,
            )

    def _on_attitude_target(self, link: Link, msg: Any) -> None:
        if not self._for_me(msg):
            return
        with self.srv.lock:
            self.srv.sim.set_attitude_target(
                msg.type_mask,
                tuple(msg.q),
                (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
                msg.thrust,
            )

    def _on_timesync(self, link: Link, msg: Any) -> None:
        if msg.tc1 == 0:
            with self.srv.lock:
                now_ns = max(1, int(self.srv.sim.time_s * 1e9))  # tc1 = 0 would read as a request
            # tc1 = our time, ts1 echoed (target fields exist only in newer dialects)
            self.srv.send(link, link.tx.timesync_encode(now_ns, msg.ts1))

    def _on_ping(self, link: Link, msg: Any) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self.srv.send(
                link, link.tx.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            )

    def _on_mission_request_list(self, link: Link, msg: Any) -> None:
        if msg.target_system != self.srv.config.sysid:
            return
        mission_type = getattr(msg, "mission_type", 0)
        self.srv.send(
            link, link.tx.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0, mission_type)
        )

    def _on_mission(self, link: Link, msg: Any) -> None:
        """Mission, fence and rally uploads are not implemented: refused at once (sim_bridge/mission.py)."""
        if msg.target_system != self.srv.config.sysid:
            return
        if msg.get_type() == "MISSION_CLEAR_ALL":
            out = mission.clear_ack(link.tx, msg)
        else:  # MISSION_COUNT (an upload), or an item nobody asked for
            out = mission.upload_refusal(link.tx, msg)
        self.srv.send(link, out)

    def _on_ftp(self, link: Link, msg: Any) -> None:
        """MAVLink FTP is not implemented: every request gets an FTP NAK at once (sim_bridge/mission.py)."""
        if not self._for_me(msg, broadcast=False):
            return
        out = mission.ftp_nak(link.tx, msg)
        if out is not None:
            self.srv.send(link, out)

    def _on_global_target(self, link: Link, msg: Any) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: lat/lon/alt converted to the local frame around home."""
        if not self._for_me(msg):
            return
        frame = int(msg.coordinate_frame)
        with self.srv.lock:
            sim = self.srv.sim
            if frame not in (5, 6, 11):  # GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT_INT
                sim.autopilot.texts.append(
                    (ap.SEV_ERROR, f"SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame {frame}")
                )
                return
            h = sim.home
            n, e = sim.autopilot.home_local_from_global(msg.lat_int / 1e7, msg.lon_int / 1e7)
            z = -(msg.alt - h.alt_amsl_m) + h.start_ned_m[2] if frame == 5 else -msg.alt + h.start_ned_m[2]
            sim.set_position_target_local_ned(
                1,
                msg.type_mask,
                (n, e, z),
                (msg.vx, msg.vy, msg.vz),
                (msg.afx, msg.afy, msg.afz),
                msg.yaw,
                msg.yaw_rate,
            )

    def ack(self, link: Link, command: int, result: int, sysid: int, compid: int) -> None:
        self.srv.send(link, link.tx.command_ack_encode(command, result, 0, 0, sysid, compid))

    def _on_command(self, link: Link, msg: Any) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        me = self.srv.config.sysid
        cmd = int(msg.command)
        always_ok = cmd in (519, 520)  # REQUEST_PROTOCOL_VERSION / AUTOPILOT_CAPABILITIES accept sysid 0
        target_ok = (
            msg.target_system == me or (always_ok and msg.target_system == 0)
        ) and msg.target_component in (0, self.srv.config.compid)
        if not target_ok:
            return  # PX4 <= 1.16: silently dropped, no ACK
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
            is_int = True
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            is_int = False
        if cmd == 511:  # SET_MESSAGE_INTERVAL: the simulation thread iterates the tables under the lock
            with self.srv.lock:
                result = link.set_interval(params[0], params[1], self.srv.sim.time_s)
            self.ack(link, cmd, result, sysid, compid)
            return
        if cmd == 510:  # GET_MESSAGE_INTERVAL
            mid = int(params[0]) if math.isfinite(params[0]) else -1
            with self.srv.lock:
                iv = link.intervals_s.get(mid)
            self.srv.send(link, link.tx.message_interval_encode(mid, int(iv * 1e6) if iv else -1))
            self.ack(link, cmd, ap.ACCEPTED, sysid, compid)
            return
        if cmd in (512, 520):  # REQUEST_MESSAGE / REQUEST_AUTOPILOT_CAPABILITIES
            mid = 148 if cmd == 520 else (int(params[0]) if math.isfinite(params[0]) else -1)
            with self.srv.lock:
                ok = mid >= 0 and self.srv.send_message(link, mid, params[1] if cmd == 512 else 0.0, True)
            self.ack(link, cmd, ap.ACCEPTED if ok else ap.DENIED, sysid, compid)
            return
        if cmd == 519:
            self.ack(link, cmd, ap.UNSUPPORTED, sysid, compid)  # PROTOCOL_VERSION not in pymavlink's dialect
            return
        with self.srv.lock:
            res = self.srv.sim.command_long(cmd, params, sysid, compid, is_command_int=is_int)
            self.ack(link, cmd, res.result, sysid, compid)
            self.srv.flush_statustexts()

    def _on_param(self, link: Link, msg: Any) -> None:
        if not self._for_me(msg, broadcast=False):
            return
        mtype = msg.get_type()
        params = self.srv.sim.params
        if mtype == "PARAM_REQUEST_LIST":
            with self.srv.lock:
                out = [param_value_msg(link.tx, params, n) for n in params.names()]
            for pv in out:
                self.srv.send(link, pv)
            return
        name = param_name(msg.param_id)
        if mtype == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                names = params.names()
                if msg.param_index >= len(names):
                    return
                name = names[msg.param_index]
            if name not in params:
                return  # PX4 answers nothing for an unknown parameter
            with self.srv.lock:
                pv = param_value_msg(link.tx, params, name)
            self.srv.send(link, pv)
            return
        # PARAM_SET
        if name not in params:
            return
        value = param_set_value(name, msg.param_value, msg.param_type)
        with self.srv.lock:
            err = params.set(name, value)
            if err:
                log.warning("PARAM_SET refused: %s", err)
                self.srv.sim.autopilot.texts.append((ap.SEV_WARNING, err))
            pv = param_value_msg(link.tx, params, name)
        self.srv.send(link, pv)

    def _on_setup_signing(self, link: Link, msg: Any) -> None:
        """SETUP_SIGNING: it got here, so it passed the signing checks (docs/signing.md: from anyone while
        signing is optional and no key is set, else only signed with the current key). No ACK exists."""
        if msg.target_system not in (0, self.srv.config.sysid):
            return
        text = self.srv.signing.setup(bytes(msg.secret_key), int(msg.initial_timestamp))
        log.info("%s link: %s by %d/%d", link.cfg.name, text, msg.get_srcSystem(), msg.get_srcComponent())
        with self.srv.lock:
            self.srv.sim.autopilot.texts.append((ap.SEV_INFO, text))

    HANDLERS: ClassVar[dict[str, Callable[[Receiver, Link, Any], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "SET_MODE": _on_set_mode,
        "SET_POSITION_TARGET_LOCAL_NED": _on_position_target,
        "SET_ATTITUDE_TARGET": _on_attitude_target,
        "SET_POSITION_TARGET_GLOBAL_INT": _on_global_target,
        "TIMESYNC": _on_timesync,
        "PING": _on_ping,
        "MISSION_COUNT": _on_mission,  # uploads and FTP: refused at once (sim_bridge/mission.py)
        "MISSION_ITEM_INT": _on_mission,
        "MISSION_ITEM": _on_mission,
        "MISSION_CLEAR_ALL": _on_mission,
        "FILE_TRANSFER_PROTOCOL": _on_ftp,
        "PARAM_REQUEST_LIST": _on_param,
        "PARAM_REQUEST_READ": _on_param,
        "PARAM_SET": _on_param,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
        "SETUP_SIGNING": _on_setup_signing,
    }
