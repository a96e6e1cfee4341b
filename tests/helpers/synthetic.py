"""A synthetic flight written through the real Recorder: every Contract 4 topic (docs/architecture.md) at
flight-like rates.

Used by the recording/review tests, the SIGKILL child (``record_child.py``) and the benchmark. The
vehicle flies a 2 m circle at 5 m altitude; the tracking error is a known sinusoid so review numbers
can be checked; raw MAVLink frames are real MAVLink v2 framing bytes (made up payloads, real seq counters).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from offboard.recording import Recorder

OFFBOARD_START_S = 1.0


@dataclass
class SyntheticFlight:
    rate_hz: float = 250.0
    duration_s: float = 4.0
    mavlink: bool = True
    error_amp_m: float = 0.1  # e_x = amp sin(w t), e_y = amp cos(w t), e_z = 0.5 amp
    error_omega: float = 2.0 * math.pi * 0.5
    seq_drop_every: int = 0  # drop every Nth inbound frame from the counter (simulated loss); 0 = none

    def step_messages(self, rec: Recorder, k: int, log_ns: int) -> None:
        """All messages of control step ``k`` at wall time ``log_ns``."""
        dt = 1.0 / self.rate_hz
        t = k * dt
        w = 2.0 * math.pi / 8.0
        p_ref = [2.0 * math.cos(w * t), 2.0 * math.sin(w * t), -5.0]
        v_ref = [-2.0 * w * math.sin(w * t), 2.0 * w * math.cos(w * t), 0.0]
        a_ref = [-2.0 * w * w * math.cos(w * t), -2.0 * w * w * math.sin(w * t), 0.0]
        a = self.error_amp_m
        e_p = [a * math.sin(self.error_omega * t), a * math.cos(self.error_omega * t), 0.5 * a]
        e_v = [0.01, -0.02, 0.03]
        p = [p_ref[i] + e_p[i] for i in range(3)]
        v = [v_ref[i] + e_v[i] for i in range(3)]
        q = [math.cos(0.05), 0.0, 0.0, math.sin(0.05)]
        accel = [a_ref[0] - 0.5 * e_p[0], a_ref[1] - 0.5 * e_p[1], -0.2 * e_p[2]]
        bound = 0.25
        inside = all(abs(x) < bound for x in e_p)
        if self.mavlink:
            for msgid, name in ((32, "LOCAL_POSITION_NED"), (31, "ATTITUDE_QUATERNION")):
                rec.mavlink("in", log_ns, _frame(msgid, self._seq_in), msgid, 1, 1, self._seq_in, name=name)
                self._seq_in = (self._seq_in + 1 + (1 if self._drop_next() else 0)) % 256
        rec.write(
            "/vehicle/local_position",
            log_ns,
            {"t_s": t, "time_boot_ms": int(t * 1000), "position_ned_m": p, "velocity_ned_mps": v},
        )
        rec.write("/vehicle/attitude", log_ns, {"t_s": t, "q_ned_frd": q})
        rec.pose(log_ns, p, q, t_s=t)
        rec.write(
            "/reference",
            log_ns,
            {"t_s": t, "position_ned_m": p_ref, "velocity_ned_mps": v_ref, "acceleration_ned_mps2": a_ref},
        )
        rec.write("/control/error", log_ns, {"t_s": t, "position_m": e_p, "velocity_mps": e_v})
        rec.write(
            "/control/envelope",
            log_ns,
            {
                "t_s": t,
                "lower": [-bound] * 3 + [-1.0] * 3,
                "upper": [bound] * 3 + [1.0] * 3,
                "margin": min(bound - abs(x) for x in e_p) / (2 * bound),
                "inside": inside,
            },
        )
        rec.write("/control/usde", log_ns, {"t_s": t, "delta_hat_mps2": [0.1, -0.1, 0.2]})
        rec.write(
            "/control/critic",
            log_ns,
            {
                "t_s": t,
                "weights": [0.5 + 0.001 * k, 0.2, 0.1],
                "lambda_min_N": float("nan") if k == 0 else 0.3,
                "u_d_mps2": accel,
                "u_star_mps2": [0.0, 0.0, 0.0],
                "saturated": False,
                "clip_count": 0,
            },
        )
        rec.write(
            "/setpoint", log_ns, {"t_s": t, "type_mask": 3135, "frame": 1, "acceleration_ned_mps2": accel}
        )
        if self.mavlink:
            rec.mavlink(
                "out",
                log_ns,
                _frame(84, k % 256),
                84,
                255,
                190,
                k % 256,
                name="SET_POSITION_TARGET_LOCAL_NED",
            )
        rec.write("/loop/timing", log_ns, {"t_s": t, "dt_s": dt, "compute_s": 0.0004, "missed": 0})
        if k % max(1, int(self.rate_hz / 2)) == 0:
            mode = "OFFBOARD" if t >= OFFBOARD_START_S else "POSCTL"
            rec.write(
                "/vehicle/status",
                log_ns,
                {
                    "t_s": t,
                    "armed": True,
                    "mode": mode,
                    "landed_state": 2,
                    "battery_v": 16.0,
                    "battery_remaining": 0.9,
                },
            )
            if self.mavlink:
                rec.mavlink("in", log_ns, _frame(0, self._seq_in), 0, 1, 1, self._seq_in, name="HEARTBEAT")
                self._seq_in = (self._seq_in + 1) % 256

    _seq_in = 0
    _n_in = 0

    def _drop_next(self) -> bool:
        self._n_in += 1
        return bool(self.seq_drop_every) and self._n_in % self.seq_drop_every == 0

    def run(
        self,
        rec: Recorder,
        t0_ns: int | None = None,
        realtime: bool = False,
        on_step: Callable[[int, int], None] | None = None,
    ) -> int:
        """Write the flight; returns the number of steps. ``realtime`` paces steps by the wall clock."""
        dt_ns = int(1e9 / self.rate_hz)
        start_ns = time.time_ns() if t0_ns is None else t0_ns
        steps = int(self.duration_s * self.rate_hz) if math.isfinite(self.duration_s) else 1 << 62
        rec.event(start_ns, "info", "armed", t_s=0.0)
        for k in range(steps):
            if realtime:
                target = start_ns + k * dt_ns
                delay = (target - time.time_ns()) * 1e-9
                if delay > 0:
                    time.sleep(delay)
                log_ns = time.time_ns()
            else:
                log_ns = start_ns + k * dt_ns
            if k == int(OFFBOARD_START_S * self.rate_hz):
                rec.event(log_ns, "info", "entered OFFBOARD", t_s=k / self.rate_hz)
                rec.write("/flight/phase", log_ns, {"t_s": k / self.rate_hz, "phase": "track"})
            if k == 0:
                rec.write("/flight/phase", log_ns, {"t_s": 0.0, "phase": "takeoff"})
            self.step_messages(rec, k, log_ns)
            if on_step is not None:
                on_step(k, log_ns)
        return steps


def _frame(msgid: int, seq: int) -> bytes:
    """A MAVLink v2 frame layout (STX, len, flags, seq, sysid, compid, msgid[3], payload, crc[2])."""
    payload = bytes(range(28))
    return (
        bytes([0xFD, len(payload), 0, 0, seq & 0xFF, 1, 1]) + msgid.to_bytes(3, "little") + payload + b"\0\0"
    )
