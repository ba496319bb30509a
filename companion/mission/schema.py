"""The mission file schema: the one definition, used by companion and sitl.

Positions in a file are written in the file's ``frame`` (``ned`` or ``enu``);
:func:`companion.mission.load_mission` converts them to NED. Every quantity is
SI; field names carry the unit.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AirframeSpec(_Strict):
    """Physical parameters of one airframe (see ``companion/airframes``)."""

    name: str
    mass_kg: PositiveFloat
    inertia_kg_m2: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]
    damping_per_s: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]
    arm_length_m: PositiveFloat
    layout: Literal["plus", "x"] = "plus"
    thrust_coefficients_n_s2: Annotated[list[PositiveFloat], Field(min_length=4, max_length=4)]
    moment_coefficient_nm_s2: PositiveFloat
    rotor_speed_max_rad_s: PositiveFloat
    motor_time_constant_s: PositiveFloat = 0.005


class AirframeRef(_Strict):
    """An airframe from the catalogue by name, with optional field overrides."""

    name: str = "hummingbird"
    overrides: dict[str, object] = Field(default_factory=dict)


class YawObjective(_Strict):
    """Objective for the free yaw torque (Remark 1): heading hold with rate damping."""

    heading_deg: FiniteFloat = 0.0  # compass heading, clockwise from north
    kp_per_s2: NonNegFloat = 4.0
    kd_per_s: NonNegFloat = 4.0


class ControllerSpec(_Strict):
    """Gains of the saturated controller, eqs (14)-(24)."""

    kp: PositiveFloat = 2.0  # k_p of eq (18), m/s^2
    kd: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)] = [2.5, 2.5, 2.5]
    # Body-frame displacement of the controlled point along body z (FRD).
    # Negative puts it above the centre of mass, the upright-stable sign.
    delta_m: FiniteFloat = -0.1
    # Damping of the CoM's swing under p_o (control/saturated.py, swing_term);
    # 0 is the paper's closed loop, eq (24), exactly.
    swing_damping_per_s: NonNegFloat = 10.0
    yaw: YawObjective = YawObjective()
    # Known delay from a state sample to its command acting (beyond half a
    # control period, which is always compensated); see control/prediction.py.
    latency_s: NonNegFloat = 0.0

    @field_validator("delta_m")
    @classmethod
    def _delta_nonzero(cls, v: float) -> float:
        if v == 0:
            raise ValueError("must be non-zero: B of eq (13) is singular at delta = 0")
        return v


class NsbSpec(_Strict):
    """Null-space-based supervisor, eqs (30)-(45)."""

    mode: Literal["saturated", "regular"] = "saturated"  # eq (35) or eq (34)
    d_m: PositiveFloat = 10.0  # radius of the protective sphere
    lambda1: PositiveFloat = 1.0  # avoidance gain, 1/s
    lambda2: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)] = [0.2, 0.2, 0.2]
    s_max1_m_s: PositiveFloat = 2.0
    s_max2_m_s: PositiveFloat = 2.0
    # Time constant of the filter that turns the NSB velocity into a smooth
    # (p_r, p_r_dot, p_r_ddot) for the controller.
    # Extension (0 = the paper): keep-right speed inside the null space, which
    # breaks the deadlock of symmetric crossings (control/nsb.py, _circulation).
    circulation_m_s: NonNegFloat = 0.0
    # Velocity-aware sphere: d_eff = d + k_v max(0, closing speed); 0 = the paper.
    velocity_sphere_k_s: NonNegFloat = 0.0
    reference_filter_tau_s: PositiveFloat = 0.1
    reference_accel_max_m_s2: PositiveFloat = 5.0


class CircleTrajectory(_Strict):
    """Eqs (27)-(29): p = centre + R [cos(w t + phase), sin(w t + phase), 0]."""

    type: Literal["circle"]
    center: Vec3
    radius_m: PositiveFloat
    angular_rate_rad_s: FiniteFloat
    phase_rad: FiniteFloat = 0.0


class VehicleSpec(_Strict):
    id: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_\-]+$")]
    start: Vec3  # centre of mass at rest, level (file frame)
    start_heading_deg: FiniteFloat = 0.0
    goal: Vec3 | None = None  # target of the controlled point p_o (file frame)
    velocity_sphere_k_s: NonNegFloat | None = None  # overrides nsb.velocity_sphere_k_s
    trajectory: CircleTrajectory | None = None

    @field_validator("start", "goal")
    @classmethod
    def _finite(cls, v):
        if v is not None and not all(math.isfinite(x) for x in v):
            raise ValueError("must be finite numbers")
        return v

    @model_validator(mode="after")
    def _goal_xor_trajectory(self):
        if (self.goal is None) == (self.trajectory is None):
            raise ValueError("give exactly one of 'goal' or 'trajectory'")
        return self


class ObstacleSpec(_Strict):
    id: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_\-]+$")]
    position: Vec3


class SimulationSpec(_Strict):
    duration_s: PositiveFloat
    physics_rate_hz: PositiveFloat = 500.0
    control_rate_hz: PositiveFloat = 100.0
    log_rate_hz: PositiveFloat = 50.0
    motor_lag: bool = False
    seed: Annotated[int, Field(ge=0)] = 0  # for noise and packet loss: runs repeat

    @model_validator(mode="after")
    def _rates_divide(self):
        for name, fast, slow in [
            ("physics_rate_hz / control_rate_hz", self.physics_rate_hz, self.control_rate_hz),
            ("control_rate_hz / log_rate_hz", self.control_rate_hz, self.log_rate_hz),
        ]:
            ratio = fast / slow
            if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
                raise ValueError(f"{name} must be a whole number >= 1, got {ratio:g}")
        return self


class SitlSpec(_Strict):
    """The SITL autopilot endpoints, PX4-like: vehicle i sends from
    local_port_base + i to offboard_port_base + i, where its companion listens."""

    bind_address: str = "127.0.0.1"
    offboard_port_base: Annotated[int, Field(ge=1024, le=65000)] = 14540
    local_port_base: Annotated[int, Field(ge=1024, le=65000)] = 14580
    home_lat_deg: Annotated[float, Field(ge=-90, le=90)] = 47.397742  # PX4 SITL's default home
    home_lon_deg: Annotated[float, Field(ge=-180, le=180)] = 8.545594
    home_alt_m: FiniteFloat = 488.0
    offboard_loss_timeout_s: PositiveFloat = 0.5  # COM_OF_LOSS_T
    lockstep_timeout_s: PositiveFloat = 2.0  # wall-clock wait for a companion's answer
    # MAVLink 2 signing on every vehicle link: a file with 64 hex digits or a
    # passphrase (relative to the mission file). The SITL then ignores and
    # counts unsigned or wrongly signed frames; the companion signs its own.
    signing_key_file: str | None = None


class ZenohSpec(_Strict):
    """Peer sharing. The default is embedded: peer mode, no multicast, the
    runner arranges loopback endpoints (vehicle i listens on port_base + i
    and connects to port_base). Set listen/connect (Zenoh endpoint strings,
    e.g. tcp/192.168.1.10:7447) or mode: client with a zenohd router in
    connect to span machines; config_file is a Zenoh JSON5 config (user /
    password or TLS) that these fields are applied on top of."""

    mode: Literal["peer", "client"] = "peer"
    port_base: Annotated[int, Field(ge=1024, le=65000)] = 7450
    listen: list[str] = []
    connect: list[str] = []
    config_file: str | None = None
    stale_after_s: PositiveFloat = 0.5
    peer_timeout_s: PositiveFloat = 3.0  # no state for this long: the peer is lost
    lockstep_timeout_s: PositiveFloat = 2.0  # wall-clock wait for peers' states of a step
    # Peer states go out at this rate of autopilot time (between samples, peers are
    # extrapolated along their velocity); None: every control step.
    share_rate_hz: PositiveFloat | None = None


class _Fault(_Strict):
    start_s: NonNegFloat = 0.0  # mission time
    end_s: PositiveFloat | None = None  # None: to the end
    vehicles: list[str] = []  # empty: every vehicle

    @model_validator(mode="after")
    def _window(self):
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        return self


class WindFault(_Fault):
    """A steady force on the vehicle (N, in the file's frame)."""
    type: Literal["wind"]
    force_n: Vec3


class GustFault(_Fault):
    """A (1 - cos) gust peaking at force_n halfway through [start_s, end_s]."""
    type: Literal["gust"]
    force_n: Vec3
    end_s: PositiveFloat


class RotorFault(_Fault):
    """One rotor gives only ``fraction`` of its thrust (and moment)."""
    type: Literal["rotor_degradation"]
    rotor: Annotated[int, Field(ge=1, le=4)]
    fraction: Annotated[float, Field(ge=0, le=1)]


class NoiseFault(_Fault):
    """Gaussian noise on the telemetry the controller sees."""
    type: Literal["telemetry_noise"]
    position_std_m: NonNegFloat = 0.0
    velocity_std_m_s: NonNegFloat = 0.0
    attitude_std_rad: NonNegFloat = 0.0


class BlackoutFault(_Fault):
    """Every MAVLink frame between the vehicle and its companion is lost (MAVLink transport)."""
    type: Literal["link_blackout"]
    end_s: PositiveFloat


class LossFault(_Fault):
    """Each MAVLink frame, either way, is lost with this probability (MAVLink transport)."""
    type: Literal["packet_loss"]
    probability: Annotated[float, Field(ge=0, le=1)]


class LatencyFault(_Fault):
    """Each MAVLink frame, either way, is delayed by mean_s +- jitter_s (uniform), in
    autopilot time, released at the first control tick after it is due (MAVLink transport)."""
    type: Literal["latency"]
    mean_s: NonNegFloat
    jitter_s: NonNegFloat = 0.0


class CrashFault(_Fault):
    """The companion process is killed (SIGKILL) at start_s (MAVLink transport)."""
    type: Literal["companion_crash"]


class PartitionFault(_Fault):
    """The vehicle's companion neither sends nor receives peer states over Zenoh
    (applied by the companion; its liveliness token stays declared)."""
    type: Literal["zenoh_partition"]


# Faults on the link or a companion process: they need the MAVLink transport, and in
# lockstep a companion stops waiting for peers' states of the same step (one may never come).
PROCESS_FAULT_TYPES = ("link_blackout", "packet_loss", "latency", "companion_crash", "zenoh_partition")

FaultSpec = Annotated[WindFault | GustFault | RotorFault | NoiseFault | BlackoutFault | LossFault
                      | LatencyFault | CrashFault | PartitionFault,
                      Field(discriminator="type")]


class CompanionSpec(_Strict):
    # After the autopilot leaves offboard (a failsafe, a pilot): "never" steps
    # back for good (exit 1); "auto" streams again and asks for offboard once
    # the link has been healthy for rejoin_after_s.
    reengage: Literal["never", "auto"] = "never"
    rejoin_after_s: PositiveFloat = 1.0


class SuccessSpec(_Strict):
    """The mission's own pass/fail criteria; absent ones are not checked."""

    goal_tolerance_m: PositiveFloat | None = 0.2
    min_pair_distance_m: PositiveFloat | None = None
    # Pairs held instead to "never closer than at the start" (minus the tolerance).
    pairs_not_closer_than_start: list[Annotated[list[str], Field(min_length=2, max_length=2)]] = []
    start_distance_tolerance_m: NonNegFloat = 0.05
    obstacle_min_distance_m: PositiveFloat | None = None
    # For demonstrations that a method does come close (regular NSB, Fig. 7).
    obstacle_min_distance_below_m: PositiveFloat | None = None
    tracking_error_max_m: PositiveFloat | None = None
    tracking_after_s: NonNegFloat = 0.0
    max_tilt_deg: PositiveFloat | None = 60.0
    final_body_rate_max_rad_s: PositiveFloat | None = None
    thrust_within_rotor_limits: bool = True


class MissionSpec(_Strict):
    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    frame: Literal["ned", "enu"]
    swarm: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]+$")] = "default"
    airframe: AirframeRef = AirframeRef()
    controller: ControllerSpec = ControllerSpec()
    nsb: NsbSpec | None = None  # without it each vehicle tracks its goal directly
    vehicles: Annotated[list[VehicleSpec], Field(min_length=1)]
    obstacles: list[ObstacleSpec] = []
    simulation: SimulationSpec
    sitl: SitlSpec = SitlSpec()
    zenoh: ZenohSpec = ZenohSpec()
    companion: CompanionSpec = CompanionSpec()
    faults: list[FaultSpec] = []
    end_action: Literal["hold", "land"] = "hold"  # what the companion asks for at the end
    success: SuccessSpec = SuccessSpec()
