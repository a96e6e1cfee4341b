"""Airframe and autopilot parameters, every one in SI with its unit and where its value comes from.

Two kinds of parameter live here:

* :class:`Airframe` -- the physical vehicle the plant integrates (frozen; chosen at start-up).
* :class:`Px4Params` -- the PX4 parameters the stand-in autopilot actually reads. They are exposed over
  MAVLink (PARAM_REQUEST_LIST / READ / SET) under their PX4 names and PX4 units (PX4 keeps a few in
  degrees, e.g. ``MPC_TILTMAX_AIR``); the autopilot converts to SI where it reads them. A PARAM_SET takes
  effect at the next control step.

Sources: "x500" = PX4-gazebo-models ``x500_base``/``x500`` model.sdf (mass, inertia, rotor poses, motor
constant, moment constant, motor time constants, rotor drag coefficient); "PX4" = the parameter's default in
PX4 1.16 (``*_params.c``/``module.yaml``); "paper" = Gao & Liu 2023, Example 2; "chosen" = a value picked here
for the reason given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

G_MPS2 = 9.80665  # standard gravity [m/s^2] (PX4 CONSTANTS_ONE_G)

# Rotor layout of PX4's quadrotor X (motor 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right
# CW; "CCW" seen from above). Unit direction of each rotor's position in FRD and its yaw-torque sign on the
# body (+1: the reaction torque of a CCW rotor yaws the body clockwise seen from above = positive NED yaw).
QUAD_X_LAYOUT: tuple[tuple[float, float, float], ...] = (
    (+1.0, +1.0, +1.0),  # motor 1: front-right, CCW
    (-1.0, -1.0, +1.0),  # motor 2: rear-left, CCW
    (+1.0, -1.0, -1.0),  # motor 3: front-left, CW
    (-1.0, +1.0, -1.0),  # motor 4: rear-right, CW
)


@dataclass(frozen=True)
class Airframe:
    """A quadrotor X. Defaults: a 2 kg quadrotor (paper Example 2 mass) with x500 geometry and rotors."""

    name: str = "quad_x_2kg"
    mass_kg: float = 2.0  # paper Example 2 (m = 2); also the x500 model mass
    ixx_kgm2: float = 0.02166666666666667  # x500
    iyy_kgm2: float = 0.02166666666666667  # x500
    izz_kgm2: float = 0.04000000000000001  # x500
    rotor_dx_m: float = 0.174  # |x| of each rotor from the centre of mass, x500
    rotor_dy_m: float = 0.174  # |y| of each rotor, x500
    motor_constant_n_s2: float = 8.54858e-06  # thrust = k_f * omega^2 [N/(rad/s)^2], x500
    moment_constant_m: float = 0.016  # yaw drag torque per newton of thrust [N*m/N], x500
    # Top rotor speed [rad/s]. Chosen so that hover needs exactly half of full thrust per rotor
    # (MPC_THR_HOVER = 0.5): omega_max = sqrt(m g / (4 * 0.5 * k_f)) = 1071.06 rad/s (x500 has 1000).
    rotor_speed_max_radps: float = 1071.0588834658615
    motor_tau_up_s: float = 0.0125  # first-order spin-up time constant, x500 timeConstantUp
    motor_tau_down_s: float = 0.025  # spin-down time constant, x500 timeConstantDown
    # Linear body drag [N/(m/s)], per FRD axis. x/y: x500 rotorDragCoefficient 8.06428e-5 N*s/m per rad/s
    # times 4 rotors at hover speed (~757 rad/s) = 0.244; z: chosen 0.35 (the disc area resists axial flow).
    drag_linear_n_per_mps: tuple[float, float, float] = (0.244, 0.244, 0.35)
    # Quadratic body drag 0.5*rho*Cd*A [N/(m/s)^2], rho = 1.225 kg/m^3, Cd = 1.0 (chosen, bluff body),
    # frontal area 0.05 m^2 (x, y) and top area 0.10 m^2 (z) (chosen for a 0.5 m class airframe).
    drag_quadratic_n_per_mps2: tuple[float, float, float] = (0.0306, 0.0306, 0.0613)
    # Aerodynamic rotational damping [N*m/(rad/s)], chosen small (a few % of the rate loop's authority).
    rot_damping_nm_per_radps: float = 0.002
    ground_z_ned_m: float = 0.0  # height of the ground plane in local NED (z down) [m]
    # Disturbances as PX4 SIH flies them (sim_bridge.wind.SihWind): a horizontal wind through the drag, the
    # paper's d_v as the equivalent wind, nothing vertical; so one disturbance spec flies the same on both.
    sih_wind: bool = False

    def __post_init__(self) -> None:
        for name in (
            "mass_kg",
            "ixx_kgm2",
            "iyy_kgm2",
            "izz_kgm2",
            "rotor_dx_m",
            "rotor_dy_m",
            "motor_constant_n_s2",
            "rotor_speed_max_radps",
            "motor_tau_up_s",
            "motor_tau_down_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"airframe {self.name}: {name} must be finite and > 0, got {value!r}")

    @property
    def rotor_thrust_max_n(self) -> float:
        """Thrust of one rotor at full speed [N]."""
        return self.motor_constant_n_s2 * self.rotor_speed_max_radps**2

    @property
    def hover_thrust(self) -> float:
        """Normalised collective thrust (0..1) that balances the weight."""
        return self.mass_kg * G_MPS2 / (4.0 * self.rotor_thrust_max_n)


AIRFRAMES: dict[str, Airframe] = {
    "quad_x_2kg": Airframe(),
    # The stock x500 (same 2 kg, x500's own 1000 rad/s rotors: hover thrust 0.574, not 0.5).
    "x500": Airframe(name="x500", rotor_speed_max_radps=1000.0),
    # PX4 SIH's quadrotor (sihsim_quadx, the SIH_* defaults of PX4 1.16, simulation/simulator_sih): 1 kg,
    # SIH_IXX/IYY/IZZ, arms SIH_L_ROLL = SIH_L_PITCH = 0.2 m, SIH_T_MAX 5 N per rotor (here 1000 rad/s with
    # k_f = 5e-6), SIH_Q_MAX 0.1 N*m (moment constant 0.1 / 5), SIH_T_TAU 0.05 s both ways, linear drag
    # SIH_KDV 1 N/(m/s) on every axis and no quadratic drag, rotational damping SIH_KDW 0.025 N*m/(rad/s).
    "sihsim_quadx": Airframe(
        name="sihsim_quadx",
        mass_kg=1.0,
        ixx_kgm2=0.025,
        iyy_kgm2=0.025,
        izz_kgm2=0.03,
        rotor_dx_m=0.2,
        rotor_dy_m=0.2,
        motor_constant_n_s2=5e-6,
        moment_constant_m=0.02,
        rotor_speed_max_radps=1000.0,
        motor_tau_up_s=0.05,
        motor_tau_down_s=0.05,
        drag_linear_n_per_mps=(1.0, 1.0, 1.0),
        drag_quadratic_n_per_mps2=(0.0, 0.0, 0.0),
        rot_damping_nm_per_radps=0.025,
        sih_wind=True,
    ),
}


def airframe_by_name(name: str) -> Airframe:
    try:
        return AIRFRAMES[name]
    except KeyError:
        raise ValueError(f"unknown airframe {name!r} (choose from {', '.join(sorted(AIRFRAMES))})") from None


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    unit: str
    minimum: float
    maximum: float
    is_int: bool
    description: str
    read_only: bool = False


# The PX4 parameters this stand-in reads, with PX4 1.16 defaults (source "PX4" unless said otherwise).
PARAM_SPECS: tuple[ParamSpec, ...] = (
    # commander / failsafe
    ParamSpec("COM_OF_LOSS_T", 1.0, "s", 0.0, 60.0, False, "offboard signal loss timeout"),
    ParamSpec(
        "COM_OBL_RC_ACT",
        0,
        "",
        0,
        7,
        True,
        "offboard loss action: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, "
        "6 Terminate, 7 Disarm",
    ),
    ParamSpec("COM_DISARM_LAND", 2.0, "s", -1.0, 20.0, False, "auto-disarm after landing (<=0 off)"),
    ParamSpec("COM_DISARM_PRFLT", 10.0, "s", -1.0, 20.0, False, "auto-disarm if no takeoff (<=0 off)"),
    ParamSpec("COM_SPOOLUP_TIME", 1.0, "s", 0.0, 30.0, False, "motor spool-up time after arming"),
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, "m", 0.0, 80.0, False, "default takeoff altitude above home"),
    ParamSpec("RTL_RETURN_ALT", 30.0, "m", 0.0, 150.0, False, "RTL return altitude above home"),
    ParamSpec("NAV_MC_ALT_RAD", 0.8, "m", 0.05, 5.0, False, "altitude acceptance radius (takeoff done)"),
    ParamSpec("NAV_ACC_RAD", 2.0, "m", 0.05, 200.0, False, "horizontal acceptance radius"),
    # multicopter position control
    ParamSpec("MPC_THR_HOVER", 0.5, "norm", 0.1, 0.8, False, "hover thrust"),
    ParamSpec("MPC_THR_MIN", 0.12, "norm", 0.05, 1.0, False, "minimum collective thrust in flight"),
    ParamSpec("MPC_THR_MAX", 1.0, "norm", 0.0, 1.0, False, "maximum collective thrust"),
    ParamSpec(
        "MPC_THR_XY_MARG",
        0.3,
        "norm",
        0.0,
        0.5,
        False,
        "horizontal thrust margin kept when vertical thrust saturates (PX4 default)",
    ),
    ParamSpec("MPC_TILTMAX_AIR", 45.0, "deg", 20.0, 89.0, False, "maximum tilt in air"),
    ParamSpec("MPC_TILTMAX_LND", 12.0, "deg", 10.0, 89.0, False, "maximum tilt when landing"),
    ParamSpec("MPC_ACC_DECOUPLE", 1, "", 0, 1, True, "decouple vertical acceleration from tilt"),
    ParamSpec("MPC_XY_P", 0.95, "1/s", 0.0, 2.0, False, "horizontal position P gain"),
    ParamSpec("MPC_Z_P", 1.0, "1/s", 0.0, 1.5, False, "vertical position P gain"),
    ParamSpec("MPC_XY_VEL_P_ACC", 1.8, "1/s", 1.2, 5.0, False, "horizontal velocity P gain"),
    ParamSpec("MPC_XY_VEL_I_ACC", 0.4, "1/s^2", 0.0, 60.0, False, "horizontal velocity I gain"),
    ParamSpec("MPC_XY_VEL_D_ACC", 0.2, "", 0.1, 2.0, False, "horizontal velocity D gain"),
    ParamSpec("MPC_Z_VEL_P_ACC", 4.0, "1/s", 2.0, 15.0, False, "vertical velocity P gain"),
    ParamSpec("MPC_Z_VEL_I_ACC", 2.0, "1/s^2", 0.2, 3.0, False, "vertical velocity I gain"),
    ParamSpec("MPC_Z_VEL_D_ACC", 0.0, "", 0.0, 2.0, False, "vertical velocity D gain"),
    ParamSpec("MPC_XY_VEL_MAX", 12.0, "m/s", 0.0, 20.0, False, "maximum horizontal velocity"),
    ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, "m/s", 0.5, 8.0, False, "maximum ascent velocity"),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, "m/s", 0.5, 4.0, False, "maximum descent velocity"),
    ParamSpec("MPC_XY_CRUISE", 5.0, "m/s", 3.0, 20.0, False, "auto-mode horizontal cruise speed"),
    ParamSpec("MPC_Z_V_AUTO_UP", 3.0, "m/s", 0.5, 8.0, False, "auto-mode ascent speed"),
    ParamSpec("MPC_Z_V_AUTO_DN", 1.5, "m/s", 0.5, 4.0, False, "auto-mode descent speed"),
    ParamSpec("MPC_TKO_SPEED", 1.5, "m/s", 1.0, 5.0, False, "takeoff climb rate"),
    ParamSpec("MPC_TKO_RAMP_T", 3.0, "s", 0.0, 5.0, False, "takeoff ramp time"),
    ParamSpec("MPC_LAND_SPEED", 0.7, "m/s", 0.6, 2.0, False, "landing descent speed"),
    ParamSpec("MPC_LAND_ALT1", 10.0, "m", 0.0, 122.0, False, "altitude below which landing slows"),
    ParamSpec("MPC_LAND_ALT2", 5.0, "m", 0.0, 122.0, False, "altitude of full MPC_LAND_SPEED"),
    ParamSpec("MPC_LAND_ALT3", 1.0, "m", 0.0, 122.0, False, "altitude below which landing crawls"),
    ParamSpec("MPC_LAND_CRWL", 0.3, "m/s", 0.1, 10.0, False, "landing crawl speed (below MPC_LAND_ALT3)"),
    # multicopter attitude / rate control
    ParamSpec("MC_ROLL_P", 6.5, "1/s", 0.0, 12.0, False, "roll angle P gain"),
    ParamSpec("MC_PITCH_P", 6.5, "1/s", 0.0, 12.0, False, "pitch angle P gain"),
    ParamSpec("MC_YAW_P", 2.8, "1/s", 0.0, 5.0, False, "yaw angle P gain"),
    ParamSpec("MC_YAW_WEIGHT", 0.4, "", 0.0, 1.0, False, "yaw weight in the attitude error"),
    ParamSpec("MC_ROLLRATE_MAX", 220.0, "deg/s", 0.0, 1800.0, False, "maximum roll rate"),
    ParamSpec("MC_PITCHRATE_MAX", 220.0, "deg/s", 0.0, 1800.0, False, "maximum pitch rate"),
    ParamSpec("MC_YAWRATE_MAX", 200.0, "deg/s", 0.0, 1800.0, False, "maximum yaw rate"),
    ParamSpec("MC_ROLLRATE_P", 0.15, "", 0.01, 0.5, False, "roll rate P gain"),
    ParamSpec("MC_ROLLRATE_I", 0.2, "", 0.0, 10.0, False, "roll rate I gain"),
    ParamSpec("MC_ROLLRATE_D", 0.003, "", 0.0, 0.01, False, "roll rate D gain"),
    ParamSpec("MC_PITCHRATE_P", 0.15, "", 0.01, 0.6, False, "pitch rate P gain"),
    ParamSpec("MC_PITCHRATE_I", 0.2, "", 0.0, 10.0, False, "pitch rate I gain"),
    ParamSpec("MC_PITCHRATE_D", 0.003, "", 0.0, 0.01, False, "pitch rate D gain"),
    ParamSpec("MC_YAWRATE_P", 0.2, "", 0.0, 0.6, False, "yaw rate P gain"),
    ParamSpec("MC_YAWRATE_I", 0.1, "", 0.0, 10.0, False, "yaw rate I gain"),
    ParamSpec("MC_RR_INT_LIM", 0.3, "", 0.0, 1.0, False, "roll rate integrator limit"),
    ParamSpec("MC_PR_INT_LIM", 0.3, "", 0.0, 1.0, False, "pitch rate integrator limit"),
    ParamSpec("MC_YR_INT_LIM", 0.3, "", 0.0, 1.0, False, "yaw rate integrator limit"),
    # land detector
    ParamSpec("LNDMC_TRIG_TIME", 1.0, "s", 0.1, 10.0, False, "land detector trigger time"),
    ParamSpec("LNDMC_Z_VEL_MAX", 0.25, "m/s", 0.0, 10.0, False, "land detector max vertical velocity"),
    ParamSpec("LNDMC_XY_VEL_MAX", 1.5, "m/s", 0.0, 10.0, False, "land detector max horizontal velocity"),
    # identity (read-only here: set at start-up, e.g. --sysid)
    ParamSpec("MAV_SYS_ID", 1, "", 1, 250, True, "MAVLink system id", True),
    ParamSpec("MAV_COMP_ID", 1, "", 1, 250, True, "MAVLink component id", True),
    ParamSpec("MAV_TYPE", 2, "", 0, 22, True, "vehicle type (2 quadrotor)", True),
    # PX4 1.17 (docs/signing.md); sim_bridge has no USB link, so 1 acts as 2
    ParamSpec("MAV_SIGN_CFG", 0, "", 0, 2, True, "MAVLink signing: 0 optional, 1 except USB, 2 always"),
    ParamSpec("SYS_AUTOSTART", 4001, "", 0, 9999999, True, "airframe id (4001 generic quadrotor x)", True),
)

SPEC_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in PARAM_SPECS}

# Parameters PX4's SITL rcS multiplies by PX4_SIM_SPEED_FACTOR (clients keep wall-clock rates).
SPEED_SCALED_PARAMS = ("COM_OF_LOSS_T",)  # (PX4 also scales COM_DL_LOSS_T; GCS loss is not emulated)


class Px4Params:
    """The live PX4 parameter set (mutable: PARAM_SET changes it). Values stored as float."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._values: dict[str, float] = {spec.name: float(spec.default) for spec in PARAM_SPECS}
        self.version = 0  # bumped on every change; readers cache against it
        for name, value in (overrides or {}).items():
            err = self.set(name, value, at_boot=True)
            if err:
                raise ValueError(err)

    def names(self) -> list[str]:
        return [spec.name for spec in PARAM_SPECS]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def as_dict(self) -> dict[str, float]:
        return dict(self._values)

    def get(self, name: str) -> float:
        return self._values[name]

    def index(self, name: str) -> int:
        return self.names().index(name)

    def set(self, name: str, value: float, *, at_boot: bool = False) -> str | None:
        """Set a parameter. Returns None on success or a one-line reason the value was refused."""
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            return f"unknown parameter {name!r}"
        if spec.read_only and not at_boot:
            return f"parameter {name} is read-only in sim_bridge"
        value = float(value)
        if not math.isfinite(value):
            return f"parameter {name}: value {value!r} is not finite"
        if spec.is_int:
            value = float(round(value))
        if not spec.minimum <= value <= spec.maximum:
            # PX4 accepts out-of-range values with a warning; an emulator refusing them is safer for a
            # physics stand-in. Refused values keep the old one.
            return f"parameter {name}: {value:g} outside [{spec.minimum:g}, {spec.maximum:g}] {spec.unit}"
        self._values[name] = value
        self.version += 1
        return None


@dataclass(frozen=True)
class HomeConfig:
    """Where the vehicle boots: PX4 SITL's default home (Zurich), and the local origin there."""

    lat_deg: float = 47.397742  # PX4 SITL PX4_HOME_LAT default
    lon_deg: float = 8.545594  # PX4_HOME_LON default
    alt_amsl_m: float = 488.0  # PX4_HOME_ALT default
    start_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # where the vehicle rests at boot
    start_yaw_rad: float = 0.0


def with_overrides(airframe: Airframe, **changes: float) -> Airframe:
    return replace(airframe, **changes)  # type: ignore[arg-type]
