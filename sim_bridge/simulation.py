"""Headless simulation: the plant, the disturbances, the estimator stand-in and the autopilot, stepped
together in simulated time. No sockets, no threads, no wall clock (Contract 3,
docs/architecture.md).

The MAVLink server (``server.py``) wraps exactly this object and so does the controller's in-process link.

Loop structure per physics step (``physics_hz``, default 1 kHz), zero-order hold between loops:

* every ``1/sensor_rate_hz`` (250 Hz): a new estimate (true position/velocity ``estimator_delay_s`` ago
  + white noise);
* every ``1/position_hz`` (125 Hz): commander, land detector and position controller on the latest
  estimate;
* every ``1/attitude_hz`` (250 Hz): attitude controller;
* every ``1/rate_hz`` (250 Hz): rate controller + mixer -> motor commands;

within one tick in PX4's order: rate loop (on the new gyro sample), attitude loop, position loop, each
using what the next loop up published at its last run, so a new setpoint reaches the motors two ticks
after the position loop made it (PX4 SIH's uORB pipeline: mc_pos_control -> mc_att_control on the next
vehicle_attitude -> mc_rate_control on the next gyro sample; docs/benchmarks.md);

(the rates of PX4 1.16 SIH's vehicle_local_position/vehicle_attitude_setpoint, vehicle_attitude and
vehicle_rates_setpoint/actuator_motors, measured with ``uorb top``);
* the plant integrates one step with the current motor commands and disturbance.

The plant, estimator, attitude and rate loops and the mixer run compiled (``kernels.advance``, numba) from
one position-loop tick to the next; commander, land detector, position controller, setpoints, commands and
the disturbance models stay Python. The kernels are compiled, or loaded from numba's cache, when
``sim_bridge.kernels`` is imported, so no step ever waits for a compile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_bridge import autopilot as ap
from sim_bridge import kernels as K
from sim_bridge.autopilot import Autopilot, Estimate
from sim_bridge.estimator import PX4_SIH_ESTIMATE_ERROR, EstimateError, EstimateErrorConfig
from sim_bridge.faults import FaultSpec
from sim_bridge.frames import Quat, qmul
from sim_bridge.params import (
    SPEED_SCALED_PARAMS,
    Airframe,
    HomeConfig,
    Px4Params,
    airframe_by_name,
)
from sim_bridge.plant import Plant, PlantState
from sim_bridge.wind import Disturbance, SihWind, make_disturbance, parse_disturbance

# commands the server answers itself; headless they are simply accepted
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_PROTOCOL_VERSION = 519
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
INT32_MAX = 2147483647


@dataclass(frozen=True)
class SimConfig:
    airframe: str | Airframe = "quad_x_2kg"
    disturbance: str | tuple[str, ...] = "none"  # "none", "wind", "gusts", "paper", combined with "+"
    wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # constant wind (with "wind")
    gust_sigma_mps: float = 1.0  # horizontal gust standard deviation (with "gusts"; vertical half)
    paper_scale: float = 1.0  # multiplier on the paper's d_v(t) (with "paper")
    position_noise_m: float = 0.01  # estimator output noise (1 sigma, white per sample)
    velocity_noise_mps: float = 0.02
    estimator_delay_s: float = 0.01  # estimator output lag
    # boot offset and slow wander of the estimate, as PX4 SIH's EKF2 shows them (estimator.py)
    estimate_error: EstimateErrorConfig = PX4_SIH_ESTIMATE_ERROR
    sensor_rate_hz: float = 250.0  # estimator output rate (LOCAL_POSITION_NED can stream up to this)
    position_hz: float = 125.0  # commander + position control rate (mc_pos_control)
    seed: int = 0
    physics_hz: float = 1000.0
    attitude_hz: float = 250.0
    rate_hz: float = 250.0
    params: dict[str, float] = field(default_factory=dict)  # PX4 parameter overrides
    home: HomeConfig = field(default_factory=HomeConfig)
    speed_factor: float = 1.0  # scales COM_OF_LOSS_T like PX4_SIM_SPEED_FACTOR
    faults: FaultSpec = field(default_factory=FaultSpec)  # vehicle faults run here (docs/faults.md)

    def __post_init__(self) -> None:
        for name in ("physics_hz", "attitude_hz", "rate_hz", "sensor_rate_hz", "position_hz", "speed_factor"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"SimConfig.{name} must be a finite number > 0, got {value!r}")
        if self.physics_hz < 500.0:
            raise ValueError(f"SimConfig.physics_hz must be >= 500 (got {self.physics_hz:g})")
        for name in ("position_noise_m", "velocity_noise_mps", "estimator_delay_s", "gust_sigma_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"SimConfig.{name} must be finite and >= 0, got {value!r}")
        if len(self.wind_ned_mps) != 3 or not all(math.isfinite(c) for c in self.wind_ned_mps):
            raise ValueError(f"SimConfig.wind_ned_mps must be 3 finite numbers, got {self.wind_ned_mps!r}")
        parse_disturbance(self.disturbance)
        if isinstance(self.airframe, str):
            airframe_by_name(self.airframe)

    @staticmethod
    def ideal(**changes: object) -> SimConfig:
        """No noise, no delay: for tests that compare against exact values."""
        base: dict[str, object] = {
            "position_noise_m": 0.0,
            "velocity_noise_mps": 0.0,
            "estimator_delay_s": 0.0,
            "estimate_error": EstimateErrorConfig(),
        }
        base.update(changes)
        return SimConfig(**base)  # type: ignore[arg-type]


@dataclass(frozen=True)
class CommandResult:
    result: int  # MAV_RESULT
    texts: list[str]  # STATUSTEXTs the command produced (also queued for drain_statustexts)


@dataclass(frozen=True)
class LocalPosition:
    time_boot_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


class Simulation:
    def __init__(self, config: SimConfig | None = None) -> None:
        cfg = config or SimConfig()
        self.config = cfg
        self.airframe = cfg.airframe if isinstance(cfg.airframe, Airframe) else airframe_by_name(cfg.airframe)
        self.params = Px4Params(cfg.params)
        if "MPC_THR_HOVER" not in cfg.params:
            # PX4's hover-thrust estimator converges to the airframe's hover thrust within seconds of
            # flight; start there (0.5 for the default airframe, PX4's default too)
            self.params.set("MPC_THR_HOVER", round(self.airframe.hover_thrust, 4))
        for name in SPEED_SCALED_PARAMS:
            if cfg.speed_factor != 1.0:
                spec_max = 1e9
                self.params._values[name] = min(self.params[name] * cfg.speed_factor, spec_max)
        self.home = cfg.home
        self.plant = Plant(self.airframe, cfg.home.start_ned_m, cfg.home.start_yaw_rad)
        self.disturbance: Disturbance = make_disturbance(
            parse_disturbance(cfg.disturbance),
            wind_ned_mps=cfg.wind_ned_mps,
            seed=cfg.seed,
            gust_sigma_mps=cfg.gust_sigma_mps,
            paper_scale=cfg.paper_scale,
        )
        if self.airframe.sih_wind and type(self.disturbance) is not Disturbance:
            af = self.airframe  # PX4 SIH's wind law (its drag is linear and isotropic: the x axis's k)
            self.disturbance = SihWind(self.disturbance, af.mass_kg, af.drag_linear_n_per_mps[0])
        self._has_disturbance = type(self.disturbance) is not Disturbance
        self.autopilot = Autopilot(self.params, self.airframe, cfg.home)
        self._rng = np.random.default_rng(cfg.seed * 7919 + 1)  # estimator noise, drawn in blocks
        # loop divisors
        self.physics_hz = float(cfg.physics_hz)
        self.dt_s = 1.0 / self.physics_hz
        self._n_est = max(1, round(self.physics_hz / cfg.sensor_rate_hz))
        self._n_pos = max(1, round(self.physics_hz / cfg.position_hz))
        self._n_att = max(1, round(self.physics_hz / cfg.attitude_hz))
        self._n_rate = max(1, round(self.physics_hz / cfg.rate_hz))
        self._dt_pos = self._n_pos * self.dt_s
        self._dt_rate = self._n_rate * self.dt_s
        self._delay_steps = round(cfg.estimator_delay_s * self.physics_hz)
        self._pos_noise = cfg.position_noise_m
        self._vel_noise = cfg.velocity_noise_mps
        # control events happen only at multiples of this many physics steps; the plant integrates the
        # steps in between in one call with inputs held (zero-order hold, as the real loops do)
        self._batch = (
            math.gcd(
                self._n_est,
                self._n_pos,
                self._n_att,
                self._n_rate,
                self._delay_steps % self._n_est if self._delay_steps else 0,
            )
            or 1
        )
        self._cycle = math.lcm(self._n_est, self._n_pos, self._n_att, self._n_rate, self._batch)
        d = self._delay_steps
        self._schedule = np.array(
            [
                (
                    bool(d) and (j + d) % self._n_est == 0,
                    j % self._n_est == 0,
                    j % self._n_pos == 0,
                    j % self._n_att == 0,
                    j % self._n_rate == 0,
                )
                for j in range(0, self._cycle, self._batch)
            ],
            dtype=np.uint8,
        )
        self._step_index = 0
        self._t_target_s = 0.0
        self.time_s = 0.0
        # the compiled loops' arrays (kernels.advance): plant x/pp and controller c are shared with the
        # Plant and Autopilot objects; si/sf hold the loop bookkeeping, pend the estimator delay line
        # (truth snapshots), noise the estimator noise (drawn from _rng in blocks), est the latest
        # estimate (t, x, y, z, vx, vy, vz), dist one (wind, acc) row per plant chunk up to the next
        # position tick
        si = self._si = np.zeros(K.SI_SIZE, dtype=np.int64)
        si[K.SI_BATCH], si[K.SI_CYCLE], si[K.SI_DELAY] = self._batch, self._cycle, d
        cap = si[K.SI_CAP] = d // self._n_est + 4
        si[K.SI_HAS_DIST] = 1 if self._has_disturbance else 0
        self._sf = np.array([self.dt_s, self._dt_rate, cfg.position_noise_m, cfg.velocity_noise_mps])
        self._has_noise = cfg.position_noise_m > 0.0 or cfg.velocity_noise_mps > 0.0
        self._noise_need = 6 * (self._n_pos // self._n_est + 3)  # most one call can use
        self._noise = np.zeros(0)
        self._pend = np.zeros((cap, 6))
        self._est_arr = np.zeros(7)
        self._dist = np.zeros((self._n_pos // self._batch + 3, 6))
        # element access from Python at half numpy's cost
        self._sim = si.data
        self._distm = self._dist.data.cast("B").cast("d")
        p = self.plant
        self._err = EstimateError(cfg.estimate_error, cfg.seed) if cfg.estimate_error.active else None
        # the attitude estimate's error (None: the autopilot knows its attitude exactly)
        self._q_err: Quat | None = None
        self._att_err = self._err is not None and any(cfg.estimate_error.air_attitude_sigma_rad)
        self._ground_z = self.airframe.ground_z_ned_m
        self._est = self._estimate(0.0, p.px, p.py, p.pz, 0.0, 0.0, 0.0)
        self.autopilot.est = self._est
        self._statustexts: list[tuple[int, str]] = []
        self.wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.disturbance_ned_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
        # vehicle faults (docs/faults.md): scheduled on the fault clock, which starts at the first arming
        self._faults = cfg.faults
        self._events = cfg.faults.vehicle_events()
        self._first_arm_s: float | None = None
        self._boot_s = 0.0  # simulated time of the last (re)boot: time_boot_ms counts from it
        self._frozen: LocalPosition | None = None
        self.fault_log: list[tuple[float, str]] = []  # (simulated time, what happened)
        # the first control pass at t = 0
        self._advance(0, 2)

    # ------------------------------------------------------------------ stepping
    @property
    def time_boot_ms(self) -> int:
        return int((self.time_s - self._boot_s) * 1000.0 + 1e-6)

    @property
    def fault_clock_s(self) -> float | None:
        """Simulated seconds since the vehicle first armed (None before): the clock of docs/faults.md."""
        return None if self._first_arm_s is None else self.time_s - self._first_arm_s

    def step(self, dt_s: float) -> int:
        """Advance by dt_s (whole physics steps; the fraction carries over). Returns steps taken."""
        if not math.isfinite(dt_s) or dt_s <= 0.0:
            return 0
        if self._events and self._first_arm_s is not None:
            return self._step_to_faults(self._t_target_s + dt_s)
        return self._step(dt_s)

    def _step_to_faults(self, target_s: float) -> int:
        """Step to target_s, stopping at each scheduled vehicle fault on the way to run it."""
        n = 0
        while self._events and self._first_arm_s is not None:
            t_ev = self._first_arm_s + self._events[0][0]
            if t_ev > target_s:
                break
            if t_ev > self._t_target_s:
                n += self._step(t_ev - self._t_target_s)
            _, kind, arg = self._events.pop(0)
            self._run_fault(kind, arg)
        if target_s > self._t_target_s:
            n += self._step(target_s - self._t_target_s)
        return n

    def _run_fault(self, kind: str, arg: object) -> None:
        """One scheduled vehicle fault, as PX4 would meet it (docs/faults.md, docs/px4.md §6)."""
        apl = self.autopilot
        apl.t_s = self.time_s
        self._collect_texts()
        if kind == "reboot":  # a power cycle: a new autopilot, disarmed in its boot mode, the clock from 0
            self._boot_s = self.time_s
            self.autopilot = Autopilot(self.params, self.airframe, self.home)
            self.autopilot.est = self._est
            self.autopilot.t_s = self.time_s
            self._statustexts.append((ap.SEV_INFO, "[sim_bridge] fault: autopilot rebooted"))
        elif kind == "mode":  # a pilot's switch (RC): user takeover, always accepted
            apl._set_user_mode(str(arg))
        elif kind == "motor":
            self.plant.fail_motor(int(arg))  # type: ignore[call-overload]
        elif kind == "battery":
            apl.battery_critical()
        self._collect_texts()
        self.fault_log.append((self.time_s, f"{kind}{'' if arg is None else ' ' + str(arg)}"))

    def _step(self, dt_s: float) -> int:
        self._t_target_s += dt_s
        n = int((self._t_target_s - self._step_index * self.dt_s) * self.physics_hz + 1e-9)
        if n > 0:
            self._advance(n, 0)
        return n

    def _advance(self, left: int, phase: int) -> None:
        """Run `left` physics steps: the compiled kernel does the plant, estimator, rate and attitude
        loops between position ticks; at each position tick it returns here, after that tick's rate and
        attitude loops (PX4's order), for the commander and the position controller (Python), then goes
        on (phase 1)."""
        plant = self.plant
        apl = self.autopilot
        si, sim = self._si, self._sim
        dt = self.dt_s
        x, pp, c, sf, sched, pend, est, dist = (
            plant.x,
            plant.pp,
            apl._c,
            self._sf,
            self._schedule,
            self._pend,
            self._est_arr,
            self._dist,
        )
        while True:
            i = self._step_index
            if self._has_disturbance and left > 0:
                self._sample_disturbance(i, left)
            if self._has_noise and sim[K.SI_NOISE] + self._noise_need > self._noise.shape[0]:
                # the next block goes after what is left of this one: the noise sequence is unchanged
                k = sim[K.SI_NOISE]
                self._noise = np.concatenate((self._noise[k:], self._rng.standard_normal(6 * 4096)))
                sim[K.SI_NOISE] = 0
            apl.sync_inner()
            left = K.advance(x, pp, c, si, sf, sched, pend, self._noise, est, dist, left, phase)
            i = self._step_index = sim[K.SI_I]
            self.time_s = i * dt
            if sim[K.SI_EST_NEW]:
                sim[K.SI_EST_NEW] = 0
                self._est = self._estimate(*est.tolist())
            if not sim[K.SI_STOPPED]:
                return
            # a position tick: commander, land detector and position controller on the latest estimate
            apl.position_step(
                self.time_s,
                self._dt_pos,
                self._est,
                (plant.qw, plant.qx, plant.qy, plant.qz),
                plant.on_ground,
                self._q_err,
            )
            if apl.texts:
                self._statustexts.extend(apl.drain_texts())
            phase = 1

    def _estimate(self, t: float, x: float, y: float, z: float, vx: float, vy: float, vz: float) -> Estimate:
        """The estimate the autopilot and the streams see: the compiled estimator's (delayed truth + white
        noise) plus the boot offset and wander of estimator.py; the range finder reads the true height."""
        agl = self._ground_z - self.plant.pz
        err = self._err
        if err is None:
            return Estimate(t, x, y, z, vx, vy, vz, True, agl)
        err.step(t, agl > 0.05)
        if self._att_err:
            self._q_err = err.attitude_q
        (bx, by, bz), (bvx, bvy, bvz) = err.position_m, err.velocity_mps
        return Estimate(t, x + bx, y + by, z + bz, vx + bvx, vy + bvy, vz + bvz, True, agl)

    def _sample_disturbance(self, i: int, left: int) -> None:
        """Fill one dist row per plant chunk from step i to the next position tick (or i + left); each
        chunk's disturbance is sampled at its middle and held over it."""
        end = min(i + left, (i // self._n_pos + 1) * self._n_pos)
        batch = self._batch
        dt = self.dt_s
        d = self._distm  # the rows, flat
        sample = self.disturbance.sample
        j = 0
        wind = acc = (0.0, 0.0, 0.0)
        while i < end:
            k = batch - i % batch
            if k > end - i:
                k = end - i
            wind, acc = sample((i + 0.5 * k) * dt)
            d[j], d[j + 1], d[j + 2] = wind
            d[j + 3], d[j + 4], d[j + 5] = acc
            i += k
            j += 6
        self.wind_ned_mps, self.disturbance_ned_mps2 = wind, acc

    def _collect_texts(self) -> None:
        if self.autopilot.texts:
            self._statustexts.extend(self.autopilot.drain_texts())

    # ------------------------------------------------------------------ inputs
    def command_long(
        self,
        command: int,
        params7: tuple[float, ...] | list[float],
        src_sysid: int = 255,
        src_compid: int = 190,
        *,
        is_command_int: bool = False,
    ) -> CommandResult:
        """COMMAND_LONG / COMMAND_INT after routing (the caller checked target system/component)."""
        p = tuple(float(v) for v in params7) + (math.nan,) * max(0, 7 - len(params7))
        apl = self.autopilot
        apl.t_s = self.time_s
        self._collect_texts()
        if not is_command_int and abs(p[4] - INT32_MAX) < 1.0 and abs(p[5] - INT32_MAX) < 1.0:
            return CommandResult(ap.DENIED, [])
        if command in (
            CMD_SET_MESSAGE_INTERVAL,
            CMD_REQUEST_MESSAGE,
            CMD_REQUEST_PROTOCOL_VERSION,
            CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        ):
            return CommandResult(ap.ACCEPTED, [])
        result = apl.command(int(command), p[:7])
        if self._first_arm_s is None and apl.armed:
            self._first_arm_s = self.time_s  # the fault clock starts (docs/faults.md)
        texts = apl.drain_texts()
        self._statustexts.extend(texts)
        return CommandResult(result, [t for _, t in texts])

    def set_mode(self, base_mode: int, custom_mode: int) -> CommandResult:
        """SET_MODE (msg 11): converted to DO_SET_MODE(base, main, sub) as PX4 does."""
        main, sub = ap.mode_of_custom(int(custom_mode))
        return self.command_long(
            ap.CMD_DO_SET_MODE, (float(base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0)
        )

    def set_position_target_local_ned(
        self,
        frame: int,
        type_mask: int,
        pos3: tuple[float, float, float],
        vel3: tuple[float, float, float],
        acc3: tuple[float, float, float],
        yaw: float,
        yaw_rate: float,
    ) -> None:
        apl = self.autopilot
        apl.t_s = self.time_s
        apl.set_position_target(
            int(frame),
            int(type_mask),
            (float(pos3[0]), float(pos3[1]), float(pos3[2])),
            (float(vel3[0]), float(vel3[1]), float(vel3[2])),
            (float(acc3[0]), float(acc3[1]), float(acc3[2])),
            float(yaw),
            float(yaw_rate),
        )
        self._collect_texts()

    def set_attitude_target(
        self,
        type_mask: int,
        q_wxyz: tuple[float, float, float, float],
        body_rates_frd: tuple[float, float, float],
        thrust: float,
    ) -> None:
        """SET_ATTITUDE_TARGET (msg 82) semantics."""
        apl = self.autopilot
        apl.t_s = self.time_s
        apl.set_attitude_target(
            int(type_mask),
            tuple(float(c) for c in q_wxyz),  # type: ignore[arg-type]
            tuple(float(c) for c in body_rates_frd),  # type: ignore[arg-type]
            float(thrust),
        )

    def drain_statustexts(self) -> list[tuple[int, str]]:
        self._collect_texts()
        out, self._statustexts = self._statustexts, []
        return out

    # ------------------------------------------------------------------ outputs
    def local_position(self) -> LocalPosition:
        e = self._est
        tb = max(0, int((e.t_s - self._boot_s) * 1000.0 + 1e-6))
        if self._faults.freezes and self._faults.in_freeze(self.fault_clock_s):
            # freeze (docs/faults.md): the estimate goes on being sent with new timestamps, but its
            # position and velocity stay what they were when the freeze began
            f = self._frozen
            if f is None:
                f = self._frozen = LocalPosition(tb, e.x, e.y, e.z, e.vx, e.vy, e.vz)
            return LocalPosition(tb, f.x, f.y, f.z, f.vx, f.vy, f.vz)
        self._frozen = None
        return LocalPosition(tb, e.x, e.y, e.z, e.vx, e.vy, e.vz)

    def attitude(self) -> tuple[int, tuple[float, float, float, float], tuple[float, float, float]]:
        p = self.plant
        q = (p.qw, p.qx, p.qy, p.qz)
        if self._q_err is not None:
            q = qmul(self._q_err, q)  # the estimate, as PX4 streams it
        return self.time_boot_ms, q, (p.wx, p.wy, p.wz)

    def heartbeat(self) -> tuple[int, int, int]:
        a = self.autopilot
        return a.base_mode(), a.custom_mode(), a.system_status()

    @property
    def landed_state(self) -> int:
        return self.autopilot.landed_state()

    @property
    def armed(self) -> bool:
        return self.autopilot.armed

    @property
    def mode(self) -> str:
        """The running mode (nav_state), PX4 name, e.g. "OFFBOARD"."""
        return self.autopilot.nav_state

    @property
    def truth(self) -> PlantState:
        return self.plant.state()

    def global_position(self) -> tuple[float, float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m, relative_alt_m) of the estimate (flat earth around home)."""
        lp = self.local_position()
        return self.global_of(lp.x, lp.y, lp.z)

    def global_of(self, x: float, y: float, z: float) -> tuple[float, float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m, relative_alt_m) of a local NED point (flat earth around home)."""
        h = self.home
        r_earth = 6371000.0
        lat = h.lat_deg + math.degrees((x - h.start_ned_m[0]) / r_earth)
        r_lon = r_earth * math.cos(math.radians(h.lat_deg))
        lon = h.lon_deg + math.degrees((y - h.start_ned_m[1]) / r_lon)
        rel = -(z - h.start_ned_m[2])
        return lat, lon, h.alt_amsl_m + rel, rel

    def position_target(self) -> ap.Setpoint:
        return self.autopilot.sp
