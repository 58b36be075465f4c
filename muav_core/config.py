"""Scenario configuration: loaded once from TOML into frozen dataclasses.

Every key is checked on load against its rule (``_RULES``: type, finite, range,
choices); a bad file raises one :class:`ConfigError` line naming the file and the key,
``scenarios/x.toml: [wind] vn_mps = nan: must be a finite number``, before anything
runs. Unknown keys are refused with the closest known one. ``paper_scenario()``
is the paper's section V set-up with the choices the paper leaves open
(docs/conventions.md, "The paper scenario").
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from muav_core import vehicle as _vehicle

SPEED_OF_LIGHT_MPS = 299_792_458.0

PROCESS_NOISE_MODELS = ("paper", "wna")
COSTS = ("trace", "info", "entropy")
PLANNERS = ("brute", "ml", "straight", "guarded")
PRIORS = ("scenario", "none")
AMBIGUOUS_PLANS = ("mixture", "discriminate", "leading")
MOTION_MODELS = ("cv", "imm")


class ConfigError(ValueError):
    """A scenario file is malformed; the message names the offending key."""


@dataclass(frozen=True)
class Base:
    """The transmitter: origin of the local NED frame."""

    lat_deg: float = 40.2469
    lon_deg: float = -111.6493
    alt_m: float = 1400.0

    @property
    def origin(self) -> tuple[float, float, float]:
        return (self.lat_deg, self.lon_deg, self.alt_m)


@dataclass(frozen=True)
class Radar:
    """Carrier, measurement noise R (range units, docs/conventions.md) and detection.

    ``p_detect``: probability that a receiver detects the target at an epoch;
    ``clutter_per_epoch``: mean number of false alarms per receiver and epoch (Poisson),
    uniform over the receiver's delay/Doppler window of ``window_range_m`` by
    ``window_range_rate_mps`` (bistatic range and range rate) around the target. The
    defaults (1, 0) are the paper's: one detection per receiver and epoch, no clutter.
    """

    carrier_hz: float = 1.0e9
    range_var_m2: float = 10.0
    range_rate_var_m2ps2: float = 10.0
    p_detect: float = 1.0
    clutter_per_epoch: float = 0.0
    window_range_m: float = 500.0
    window_range_rate_mps: float = 50.0

    @property
    def clutter_density(self) -> float:
        """False alarms per receiver, epoch and unit of window area [1/(m m/s)]."""
        return self.clutter_per_epoch / (self.window_range_m * self.window_range_rate_mps)

    @property
    def detection_is_perfect(self) -> bool:
        """Every receiver detects the target every epoch and nothing else (the paper)."""
        return self.p_detect >= 1.0 and self.clutter_per_epoch <= 0.0


@dataclass(frozen=True)
class Manoeuvre:
    """One ``[[target.manoeuvre]]`` segment of the truth target.

    From ``t_s`` for ``duration_s`` the target turns at ``turn_rate_dps`` (coordinated
    turn: positive clockwise seen from above, i.e. to the right, as headings count) and
    accelerates along its track at ``accel_mps2``; in between it flies straight at
    constant speed.
    """

    t_s: float
    duration_s: float
    turn_rate_dps: float = 0.0
    accel_mps2: float = 0.0

    @property
    def end_s(self) -> float:
        return self.t_s + self.duration_s


@dataclass(frozen=True)
class Target:
    """Initial truth of the constant-velocity target, state [n, e, vn, ve]."""

    north_m: float = 1000.0
    east_m: float = -1000.0
    vn_mps: float = 0.0
    ve_mps: float = 20.0
    manoeuvre: tuple[Manoeuvre, ...] = ()

    @property
    def state(self) -> tuple[float, float, float, float]:
        return (self.north_m, self.east_m, self.vn_mps, self.ve_mps)


@dataclass(frozen=True)
class ProcessNoise:
    """``paper``: Q = q I per step; ``wna``: white-noise acceleration of spectral density q."""

    model: str = "paper"
    q: float = 10.0
    in_truth: bool = False


@dataclass(frozen=True)
class FilterConfig:
    """Prior and gating of the tracker.

    ``prior = "scenario"``: the filter starts from the scenario's target plus noise of
    ``initial_std`` (the paper's set-up). ``"none"``: nothing is known of the target; the
    track is found from the measurements alone (:mod:`muav_core.trackmanager`), within
    ``search_area_m`` (north min, north max, east min, east max [m]) when given, else
    anywhere the bistatic ranges allow, with velocities of up to about ``speed_std_mps``.
    """

    initial_std: tuple[float, float, float, float] = (100.0, 100.0, 10.0, 10.0)
    prior: str = "scenario"
    search_area_m: tuple[float, float, float, float] | None = None
    speed_std_mps: float = 50.0
    gate_probability: float = 0.9999  # per-receiver chi-square gate, 2 dof; 1.0 disables
    # Measurement-update linearisations: 1 is the paper's EKF; more is the iterated EKF
    # (Gauss-Newton on the update). Opt-in: it keeps some tracks the EKF loses, loses others.
    iterations: int = 1
    # "cv": one constant-velocity EKF ([process_noise]); "imm": an interacting multiple
    # model of that CV filter and one of white-noise acceleration imm_q_high (manoeuvres),
    # switching with probability imm_switch_probability per epoch (muav_core.imm).
    motion: str = "cv"
    imm_q_high: float = 20.0
    imm_switch_probability: float = 0.02


@dataclass(frozen=True)
class TrackConfig:
    """Track management (``[track]``, :mod:`muav_core.trackmanager`).

    Attributes
    ----------
    initiate_pos_std_m : float
        With a prior, the track is initiated from the first epoch's measurements
        instead when the prior predicted to that epoch has a position standard
        deviation (largest axis) above this [m]: a stale prior (a restart).
    confirm_probability : float
        A track is confirmed once one hypothesis holds at least this probability
        (and has been filtered on for ``confirm_epochs`` epochs).
    confirm_epochs : int
        Epochs a hypothesis must have been updated before it can be confirmed.
    challenge_probability : float
        A confirmed track whose other hypotheses hold more than this in all is planned
        as an ambiguous one (``ambiguous_plan``), to settle them while they are small.
    keep_probability : float
        A confirmed hypothesis stays confirmed, and leads, while it holds at least this
        probability: a challenger must take all but this from it to make the track
        ambiguous again.
    prune_probability : float
        Hypotheses below this probability are deleted.
    max_hypotheses : int
        At most this many hypotheses are kept (the most probable).
    integrity_window : int
        Epochs of the windowed normalised-innovation test of the leading hypothesis.
    integrity_false_alarm : float
        Probability that a consistent track fails one window's test; a failure
        calls the track ``lost`` and it is initiated again.
    watch_epochs : int
        With two receivers every epoch has a mirror solution besides the target: every
        this many epochs the epoch's solutions are searched again, and one that no
        hypothesis holds is born as a new hypothesis at twice ``prune_probability``, so
        that a track that slid onto a mirror where the two met is seen (0 = never).
    integrity : bool
        False: no innovation test; a track is never called lost (the filter alone,
        as the Monte Carlo study flies it).
    ambiguous_plan : str
        What the planner plans on while more than one hypothesis lives:
        ``mixture`` (the criterion weighted by the hypotheses' probabilities),
        ``discriminate`` (the headings whose predicted measurements best tell the
        hypotheses apart) or ``leading`` (the most probable hypothesis alone).
    """

    initiate_pos_std_m: float = 120.0
    confirm_probability: float = 0.999
    confirm_epochs: int = 3
    keep_probability: float = 0.1
    challenge_probability: float = 0.01
    prune_probability: float = 1e-3
    max_hypotheses: int = 8
    integrity_window: int = 20
    integrity_false_alarm: float = 1e-6
    watch_epochs: int = 5
    integrity: bool = True
    ambiguous_plan: str = "discriminate"


@dataclass(frozen=True)
class Wind:
    vn_mps: float = 0.0
    ve_mps: float = 0.0


@dataclass(frozen=True)
class VehicleInit:
    """Initial state of one aircraft and how it turns (``muav_core.vehicle``).

    ``turn_model = "first-order"`` is the paper's eq. 3 (``alpha_psi``);
    ``"bank-limited"`` is ArduPlane's GUIDED heading hold: turn rate
    ``clamp(k err, +-eta min(p3, g tan(roll_limit)) / V)`` reached through a
    first-order roll-in of ``roll_tau_s`` (p3 = ``fleet.heading_accel_mps2``). Its
    defaults are fitted to ArduPlane SITL. ``autopilot`` is the flight stack the
    aircraft flies (``"arduplane"`` or ``"px4"``): which SITL ``muav sitl`` starts for it.
    """

    north_m: float
    east_m: float
    heading_deg: float = 0.0
    speed_mps: float = 10.0
    alpha_psi: float = 1.0
    alt_m: float = 100.0  # height above the base, held by the autopilot
    turn_model: str = "first-order"
    roll_limit_deg: float = 65.0  # ArduPlane ROLL_LIMIT_DEG (SITL's plane.parm)
    roll_tau_s: float = _vehicle.BANK_ROLL_TAU_S
    heading_gain_per_s: float = _vehicle.BANK_HEADING_GAIN_PER_S
    turn_efficiency: float = _vehicle.BANK_TURN_EFFICIENCY
    autopilot: str = "arduplane"


AUTOPILOTS = ("arduplane", "px4")
"""The flight stacks a ``[[vehicle]]`` may fly."""


@dataclass(frozen=True)
class PlannerConfig:
    """Planner options shared by every planner."""

    grid_step_deg: float = 1.0  # brute-force joint grid
    grid_offset_deg: float = 0.0  # heading of its first point, without a turn limit
    max_candidates: int = 50_000_000  # brute refuses a larger joint grid
    chunk_candidates: int = 16_384  # brute evaluates the grid in chunks of this size
    ml_samples: int = 4  # m in eq. (17)
    max_turn_deg: float | None = None  # maximum heading change per step
    info_horizon: int = 1  # n in the received-information cost
    trace_weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    guarded_grid_deg: float = 5.0
    guarded_rounds: int = 3
    guarded_pair_grid_deg: float = 30.0  # grid of the two-aircraft start
    guarded_pair_max_candidates: int = 20_000  # skip the pair start above this (0: never)


@dataclass(frozen=True)
class FleetConfig:
    """Emulated aircraft and link settings (used by sim_vehicles and ground_station)."""

    telemetry_hz: float = 10.0
    gcs_timeout_s: float = 5.0  # GCS-loss failsafe after this long without a GCS HEARTBEAT
    # "guided": airborne in GUIDED; "arduplane": on the ground, MANUAL; "arduplane-notakeoff":
    # the same without TAKEOFF mode (take off with a NAV_TAKEOFF mission in AUTO)
    profile: str = "guided"
    heading_accel_mps2: float = 10.0  # param3 of GUIDED_CHANGE_HEADING


@dataclass(frozen=True)
class GcsConfig:
    """How the ground station brings aircraft up and commands them (``[gcs]``).

    Attributes
    ----------
    bringup : bool
        Take an aircraft first heard *disarmed* through streams, position fix,
        pre-arm, arm, TAKEOFF and GUIDED before it joins the plan
        (``ground_station/bringup.py``); false: never arm anything.
    takeoff_alt_m : float or None
        ``TKOFF_ALT`` set before take-off [m above home]; None: each aircraft's
        ``vehicle.alt_m``.
    hold_alt : bool
        Once in GUIDED, command ``vehicle.alt_m`` with MAV_CMD_GUIDED_CHANGE_ALTITUDE.
    alt_reached_m : float
        Within this of the take-off altitude the climb counts as done [m].
    climb_rate_mps : float
        param3 (climb rate) of GUIDED_CHANGE_ALTITUDE; 0 = the autopilot's default.
    position_hz, status_hz : float
        Requested rates of GLOBAL_POSITION_INT and of SYS_STATUS.
    quiet_streams : bool
        Before asking for those two, stop every stream the autopilot sends by default on
        the station's link (REQUEST_DATA_STREAM, all groups, stop): for telemetry radios,
        whose byte rate the default streams would mostly fill.
    retry_s : float
        Host seconds between re-sends of an unanswered (or refused) bring-up request.
    heading_min_interval_s : float
        At most one heading set-point per aircraft per this many seconds of
        vehicle time; a decision inside the interval is not sent (0 = no limit).
    drift_warn_s : float
        Real time: warn while the aircraft's clocks are more than this apart [vehicle s].
    max_clock_lag_s : float
        Real time: an epoch waits for an aircraft whose own clock is at most this far behind
        the team's [vehicle s]; beyond it, its measurement of the epoch comes stale. Teams
        whose clocks start apart need more: ArduPlane SITL's clock starts when the station
        connects, PX4 SITL's when it boots.
    max_stale_fraction : float
        A run in which more than this fraction of the radar arrived after its epoch was
        planned (stale) failed: it planned on partial data. Also the live warning's level.
    sysids : tuple of int
        MAVLink system ids to plan with besides the scenario's (1..N from its
        ``[[vehicle]]`` tables). Any other system is unknown: counted, never
        greeted, commanded or planned on until it earned trust (``trust_after_s``).
    trust_after_s : float
        An unknown system that behaved as an autopilot for this long (autopilot
        HEARTBEATs at 0.2 Hz or more, plausible positions) is trusted [s of host
        time; in replay, of its own clock]; 0 = never: only the listed systems fly.
    max_speedup : float
        Real time: the fastest a peer's clock may run against the host clock
        (SITL's ``--speedup``, with room to spare); a time reported beyond it is
        rejected (``docs/reliability.md``, "Forged and implausible input").
    silent_after_s, host_silent_after_s : float
        An aircraft not heard for this long on the vehicle clock (on the host's, for a
        world that stopped) leaves the plan until it is heard again [s].
    ack_timeout_s : float
        Host seconds before an unacknowledged heading set-point is sent again.
    max_retries : int
        Retransmissions of one set-point before its aircraft is marked degraded.
    """

    bringup: bool = True
    takeoff_alt_m: float | None = None
    hold_alt: bool = True
    alt_reached_m: float = 5.0
    climb_rate_mps: float = 0.0
    position_hz: float = 10.0
    status_hz: float = 2.0
    quiet_streams: bool = False
    retry_s: float = 1.0
    heading_min_interval_s: float = 0.0
    drift_warn_s: float = 0.5
    max_clock_lag_s: float = 2.0
    max_stale_fraction: float = 0.05
    sysids: tuple[int, ...] = ()
    trust_after_s: float = 10.0
    max_speedup: float = 100.0
    silent_after_s: float = 3.0
    host_silent_after_s: float = 2.0
    ack_timeout_s: float = 0.25
    max_retries: int = 3


@dataclass(frozen=True)
class Scenario:
    """A whole run: geometry, noise, filter, planner and fleet settings."""

    name: str = "paper"
    duration_s: float = 900.0
    dt_s: float = 1.0
    seed: int = 0
    base: Base = field(default_factory=Base)
    radar: Radar = field(default_factory=Radar)
    target: Target = field(default_factory=Target)
    process_noise: ProcessNoise = field(default_factory=ProcessNoise)
    filter: FilterConfig = field(default_factory=FilterConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    wind: Wind = field(default_factory=Wind)
    vehicles: tuple[VehicleInit, ...] = ()
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    gcs: GcsConfig = field(default_factory=GcsConfig)

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicles)

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / self.dt_s))

    def replace(self, **changes: Any) -> Scenario:
        """A copy with top-level fields changed (validated)."""
        new = dataclasses.replace(self, **changes)
        _validate(new)
        return new


# ----------------------------------------------------------------------------- rules

MAX_STEPS = 1_000_000
"""At most this many planning epochs (``duration_s / dt_s``) in a run: each is planned,
and the truth and the step records of the whole run are kept in memory."""
MAX_VEHICLES = 250  # MAVLink system ids 1..250 (the ground station is 255)


@dataclass(frozen=True)
class _Num:
    """A number in ``[lo, hi]`` (an end is excluded when ``lo_open`` / ``hi_open``)."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    why: str = ""

    def holds(self, v: float) -> bool:
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below

    def describe(self) -> str:
        lo, hi = ("(" if self.lo_open else "["), (")" if self.hi_open else "]")
        text = f"must be in {lo}{_num(self.lo)}, {_num(self.hi)}{hi}"
        if math.isinf(self.hi):
            text = f"must be {'>' if self.lo_open else '>='} {_num(self.lo)}"
        text += f" {self.unit}" if self.unit else ""
        return text + (f" ({self.why})" if self.why else "")


@dataclass(frozen=True)
class _Choice:
    options: tuple[str, ...]


@dataclass(frozen=True)
class _Vec:
    """A list of numbers, each within ``each``; ``some_positive``: not all zero."""

    each: _Num
    some_positive: bool = False


@dataclass(frozen=True)
class _Text:
    max_chars: int


@dataclass(frozen=True)
class _Flag:
    pass


_Rule = _Num | _Choice | _Vec | _Text | _Flag

_FLAG = _Flag()
_HZ = _Num(0.0, 100.0, lo_open=True, unit="Hz")
_NED_M = _Num(-1e6, 1e6, unit="m", why="the local flat NED frame: within 1000 km of the base")
_FRACTION = _Num(0.0, 1.0)
_DT_WHY = "the planning epoch; under 10 ms it outpaces the aircraft's telemetry and control loops"

# One rule for every key of every table; tests check that no key lacks one.
_RULES: dict[str, dict[str, _Rule]] = {
    "": {
        "name": _Text(80),
        "duration_s": _Num(0.0, math.inf, lo_open=True, hi_open=True, unit="s"),
        "dt_s": _Num(0.01, 600.0, unit="s", why=_DT_WHY),
        "seed": _Num(0, 2**63 - 1),
    },
    "base": {
        "lat_deg": _Num(-90.0, 90.0, unit="deg"),
        "lon_deg": _Num(-180.0, 180.0, unit="deg"),
        "alt_m": _Num(-1000.0, 10_000.0, unit="m above mean sea level"),
    },
    "radar": {
        "carrier_hz": _Num(1e6, 3e11, unit="Hz", why="1 MHz to 300 GHz"),
        "range_var_m2": _Num(0.0, 1e12, lo_open=True, unit="m^2"),
        "range_rate_var_m2ps2": _Num(0.0, 1e12, lo_open=True, unit="m^2/s^2"),
        "p_detect": _Num(0.0, 1.0, lo_open=True),
        "clutter_per_epoch": _Num(0.0, 1000.0, unit="false alarms per receiver and epoch"),
        "window_range_m": _Num(0.0, 1e7, lo_open=True, unit="m"),
        "window_range_rate_mps": _Num(0.0, 1e5, lo_open=True, unit="m/s"),
    },
    "target": {
        "north_m": _NED_M,
        "east_m": _NED_M,
        "vn_mps": _Num(-1000.0, 1000.0, unit="m/s"),
        "ve_mps": _Num(-1000.0, 1000.0, unit="m/s"),
        "manoeuvre": _FLAG,  # a list of tables, each checked by the "target.manoeuvre" rules
    },
    "target.manoeuvre": {
        "t_s": _Num(0.0, 1e7, unit="s"),
        "duration_s": _Num(0.0, 1e6, lo_open=True, unit="s"),
        "turn_rate_dps": _Num(-90.0, 90.0, unit="deg/s"),
        "accel_mps2": _Num(-100.0, 100.0, unit="m/s^2"),
    },
    "process_noise": {
        "model": _Choice(PROCESS_NOISE_MODELS),
        "q": _Num(0.0, 1e6, unit="(m^2/s^3)"),
        "in_truth": _FLAG,
    },
    "filter": {
        "initial_std": _Vec(_Num(0.0, 1e6, lo_open=True, unit="(m, m, m/s, m/s)")),
        "gate_probability": _Num(0.0, 1.0, lo_open=True, why="1 disables the gate"),
        "iterations": _Num(1, 50),
        "prior": _Choice(PRIORS),
        "search_area_m": _Vec(_NED_M),
        "speed_std_mps": _Num(0.0, 1000.0, lo_open=True, unit="m/s"),
        "motion": _Choice(MOTION_MODELS),
        "imm_q_high": _Num(0.0, 1e6, lo_open=True, unit="m^2/s^3"),
        "imm_switch_probability": _Num(0.0, 0.5, lo_open=True, hi_open=True, unit="per epoch"),
    },
    "track": {
        "initiate_pos_std_m": _Num(0.0, 1e6, lo_open=True, unit="m"),
        "confirm_probability": _Num(0.5, 1.0, lo_open=True, hi_open=True),
        "confirm_epochs": _Num(1, 10_000, unit="epochs"),
        "keep_probability": _Num(0.0, 0.5, lo_open=True),
        "challenge_probability": _Num(0.0, 0.5, lo_open=True),
        "prune_probability": _Num(0.0, 0.5, hi_open=True),
        "max_hypotheses": _Num(1, 64),
        "integrity_window": _Num(1, 10_000, unit="epochs"),
        "integrity_false_alarm": _Num(0.0, 0.5, lo_open=True, hi_open=True),
        "watch_epochs": _Num(0, 10_000, unit="epochs", why="0: never"),
        "integrity": _FLAG,
        "ambiguous_plan": _Choice(AMBIGUOUS_PLANS),
    },
    "wind": {
        "vn_mps": _Num(-100.0, 100.0, unit="m/s"),
        "ve_mps": _Num(-100.0, 100.0, unit="m/s"),
    },
    "vehicle": {
        "north_m": _NED_M,
        "east_m": _NED_M,
        "heading_deg": _Num(-360.0, 360.0, unit="deg"),
        "speed_mps": _Num(0.0, 300.0, lo_open=True, unit="m/s"),
        "alpha_psi": _Num(0.0, 100.0, lo_open=True, unit="1/s"),
        "alt_m": _Num(0.0, 10_000.0, lo_open=True, unit="m above the base"),
        "turn_model": _Choice(_vehicle.TURN_MODELS),
        "roll_limit_deg": _Num(0.0, 90.0, lo_open=True, hi_open=True, unit="deg"),
        "roll_tau_s": _Num(0.0, 10.0, unit="s"),
        "heading_gain_per_s": _Num(0.0, 100.0, lo_open=True, unit="1/s"),
        "turn_efficiency": _Num(0.0, 1.0, lo_open=True),
        "autopilot": _Choice(AUTOPILOTS),
    },
    "planner": {
        "grid_step_deg": _Num(0.0, 90.0, lo_open=True, unit="deg"),
        "grid_offset_deg": _Num(-360.0, 360.0, unit="deg"),
        "max_candidates": _Num(1, 10**12),
        "chunk_candidates": _Num(1, 10**8),
        "ml_samples": _Num(3, 10_000),
        "max_turn_deg": _Num(0.0, 180.0, lo_open=True, unit="deg"),
        "info_horizon": _Num(1, 1000, unit="steps"),
        "trace_weights": _Vec(_Num(0.0, 1e6), some_positive=True),
        "guarded_grid_deg": _Num(0.0, 90.0, lo_open=True, unit="deg"),
        "guarded_rounds": _Num(0, 1000),
        "guarded_pair_grid_deg": _Num(0.0, 90.0, lo_open=True, unit="deg"),
        "guarded_pair_max_candidates": _Num(0, 10**9),
    },
    "fleet": {
        "telemetry_hz": _HZ,
        "gcs_timeout_s": _Num(0.0, 3600.0, lo_open=True, unit="s"),
        "profile": _Choice(("guided", "arduplane", "arduplane-notakeoff")),
        "heading_accel_mps2": _Num(0.0, 100.0, lo_open=True, unit="m/s^2"),
    },
    "gcs": {
        "bringup": _FLAG,
        "takeoff_alt_m": _Num(0.0, 10_000.0, lo_open=True, unit="m above home"),
        "hold_alt": _FLAG,
        "alt_reached_m": _Num(0.0, 1000.0, lo_open=True, unit="m"),
        "climb_rate_mps": _Num(0.0, 100.0, unit="m/s", why="0: the autopilot's default"),
        "position_hz": _HZ,
        "status_hz": _HZ,
        "quiet_streams": _FLAG,
        "retry_s": _Num(0.0, 60.0, lo_open=True, unit="s"),
        "heading_min_interval_s": _Num(0.0, 3600.0, unit="s", why="0: no limit"),
        "drift_warn_s": _Num(0.0, 3600.0, lo_open=True, unit="s"),
        "max_clock_lag_s": _Num(0.0, 3600.0, lo_open=True, unit="s"),
        "max_stale_fraction": _FRACTION,
        "sysids": _Vec(_Num(1, 254, why="MAVLink system ids; 255 is the ground station")),
        "trust_after_s": _Num(0.0, 3600.0, unit="s", why="0: never"),
        "max_speedup": _Num(1.0, 10_000.0),
        "silent_after_s": _Num(0.0, 3600.0, lo_open=True, unit="s"),
        "host_silent_after_s": _Num(0.0, 3600.0, lo_open=True, unit="s"),
        "ack_timeout_s": _Num(0.0, 60.0, lo_open=True, unit="s"),
        "max_retries": _Num(0, 100),
    },
}

_TABLES: dict[str, type] = {
    "base": Base,
    "radar": Radar,
    "target": Target,
    "process_noise": ProcessNoise,
    "filter": FilterConfig,
    "track": TrackConfig,
    "wind": Wind,
    "planner": PlannerConfig,
    "fleet": FleetConfig,
    "gcs": GcsConfig,
}
_MOVED = {
    ("gcs", "initiate_pos_std_m"): "moved to [track] initiate_pos_std_m (used by every run)",
    ("gcs", "reinitiate_after_epochs"): "replaced by [track] integrity_window and "
    "integrity_false_alarm (a lost track is called from its innovations)",
}
"""Keys that moved to another table: named with where they went, not as unknown."""
_TOP_SCALARS = {"name": "str", "duration_s": "float", "dt_s": "float", "seed": "int"}
_TOP_KEYS = (*_TOP_SCALARS, *_TABLES, "vehicle")


# ----------------------------------------------------------------------------- messages


def _num(x: float) -> str:
    if isinstance(x, int):
        return str(x)
    if math.isfinite(x) and x.is_integer() and abs(x) < 1e7:
        return str(int(x))
    return f"{x:g}"


def _show(value: Any) -> str:
    """A value as it would be written in TOML, cut short."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = repr(value)  # nan, inf, 1e-09, 0.1: as TOML writes them
    elif isinstance(value, str):
        text = '"' + value.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(_show(v) for v in value) + "]"
    elif isinstance(value, Mapping):
        text = "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    else:
        text = str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _loc(table: str, key: str | None = None, index: int | None = None) -> str:
    """``dt_s``, ``[wind] vn_mps``, ``[[vehicle]] #2 speed_mps`` (the second table)."""
    head = f"[[{table}]] #{index + 1}" if index is not None else f"[{table}]" if table else ""
    return " ".join(p for p in (head, key) if p)


def _bad(table: str, key: str, value: Any, msg: str, index: int | None = None) -> ConfigError:
    return ConfigError(f"{_loc(table, key, index)} = {_show(value)}: {msg}")


def _close(word: str, options: Sequence[str] | Mapping[str, str]) -> str:
    """``; did you mean 'x'?`` for the option closest to a misspelt ``word``, or ``""``.

    A mapping gives each option the text the hint shows for it.
    """
    shown = options if isinstance(options, Mapping) else {o: repr(o) for o in options}
    match = difflib.get_close_matches(word, list(shown), n=1, cutoff=0.6)
    return f"; did you mean {shown[match[0]]}?" if match else ""


# ----------------------------------------------------------------------------- loading


def _coerce(table: str, key: str, value: Any, annotation: str, index: int | None) -> Any:
    """Convert a TOML value to the dataclass field's declared type, or raise."""
    ann = annotation.replace(" ", "")
    if ann.endswith("|None"):  # no TOML spelling of None: leaving the key out gives it
        ann = ann[: -len("|None")]
    rule = _RULES[table][key]

    def bad(msg: str) -> ConfigError:
        return _bad(table, key, value, msg, index)

    if ann == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad("expected a number")
        return float(value)
    if ann == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("expected an integer")
        return value
    if ann == "bool":
        if not isinstance(value, bool):
            raise bad("expected true or false")
        return value
    if ann == "str":
        if not isinstance(value, str):
            choices = rule.options if isinstance(rule, _Choice) else ()
            raise bad("expected a string" + (f": one of {', '.join(choices)}" if choices else ""))
        return value
    if ann.startswith("tuple[float"):
        n = ann.count("float")
        if (
            not isinstance(value, list)
            or len(value) != n
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise bad(f"expected a list of {n} numbers")
        return tuple(float(v) for v in value)
    if ann == "tuple[int,...]":
        if (
            not isinstance(value, list)
            or len(value) > MAX_VEHICLES
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        ):
            raise bad(f"expected a list of at most {MAX_VEHICLES} integers")
        return tuple(value)
    raise AssertionError(f"unsupported field type {annotation}")  # pragma: no cover


def _build(cls: type, table_name: str, table: Any, index: int | None = None) -> Any:
    where = _loc(table_name, None, index)
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} = {_show(table)}: expected a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if (table_name, key) in _MOVED:
            raise ConfigError(f"{where} {key}: {_MOVED[table_name, key]}")
        if key not in fields:
            hint = _close(key, list(fields))
            if not hint and key in _TOP_SCALARS:
                hint = f"; {key} is a top-level key: put it before the first [table]"
            raise ConfigError(f"{where} {key}: unknown key{hint} (known: {', '.join(fields)})")
    kwargs = {
        key: _manoeuvres(value) if (table_name, key) == ("target", "manoeuvre")
        else _coerce(table_name, key, value, str(fields[key].type), index)
        for key, value in table.items()
    }
    missing = [
        f.name
        for f in fields.values()
        if f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
        and f.name not in kwargs
    ]
    if missing:
        raise ConfigError(f"{where} {missing[0]}: required key missing")
    return cls(**kwargs)


def _manoeuvres(value: Any) -> tuple[Manoeuvre, ...]:
    """The ``[[target.manoeuvre]]`` tables (double brackets: a list of tables)."""
    if not isinstance(value, list) or not value:
        raise ConfigError(
            f"[target] manoeuvre = {_show(value)}: expected one or more [[target.manoeuvre]] "
            "tables (double brackets)"
        )
    return tuple(_build(Manoeuvre, "target.manoeuvre", v, i) for i, v in enumerate(value))


def from_mapping(data: Mapping[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from a parsed TOML mapping.

    Raises
    ------
    ConfigError
        The first bad key, as ``[table] key = value: what is wrong``.
    """
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in _TOP_SCALARS:
            kwargs[key] = _coerce("", key, value, _TOP_SCALARS[key], None)
        elif key in _TABLES:
            kwargs[key] = _build(_TABLES[key], key, value)
        elif key == "vehicle":
            if not isinstance(value, list) or not value:
                raise ConfigError(
                    f"vehicle = {_show(value)}: expected one or more [[vehicle]] tables "
                    "(double brackets)"
                )
            kwargs["vehicles"] = tuple(
                _build(VehicleInit, "vehicle", v, i) for i, v in enumerate(value)
            )
        else:
            if isinstance(value, Mapping | list):
                tables = {t: f"[{t}]" for t in _TABLES} | {"vehicle": "[[vehicle]]"}
                raise ConfigError(f"[{key}]: unknown table{_close(key, tables)}")
            raise ConfigError(f"{key}: unknown key{_close(key, {k: repr(k) for k in _TOP_KEYS})}")
    if "vehicles" not in kwargs:
        raise ConfigError("[[vehicle]]: at least one [[vehicle]] table is required")
    scenario = Scenario(**kwargs)
    _validate(scenario)
    return scenario


def _read_text(p: Path) -> str:
    """The UTF-8 text of ``p``; every way of failing is one :class:`ConfigError` line."""
    try:
        raw = p.read_bytes()
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: no such scenario file") from exc
    except IsADirectoryError as exc:
        raise ConfigError(f"{p}: is a directory, not a scenario file") from exc
    except PermissionError as exc:
        raise ConfigError(f"{p}: cannot be read: permission denied") from exc
    except OSError as exc:
        raise ConfigError(f"{p}: cannot be read: {exc.strerror or exc}") from exc
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(
            f"{p}: not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line}); "
            "a TOML file must be UTF-8"
        ) from exc


def from_toml(path: str | Path) -> Scenario:
    """Load a scenario file; raises :class:`ConfigError` naming the file and the bad key."""
    p = Path(path)
    text = _read_text(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    try:
        return from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from exc


def paper_scenario() -> Scenario:
    """The paper's section V scenario (shipped as ``scenarios/paper.toml``)."""
    text = resources.files("muav_core").joinpath("scenarios/paper.toml").read_text("utf-8")
    return from_mapping(tomllib.loads(text))


# ----------------------------------------------------------------------------- validation


def _check(table: str, key: str, value: Any, rule: _Rule, index: int | None = None) -> None:
    """Raise :class:`ConfigError` unless ``value`` satisfies ``rule``."""
    if value is None or isinstance(rule, _Flag):  # None: an optional key left out
        return
    if isinstance(rule, _Num):
        if not math.isfinite(value):
            raise _bad(table, key, value, "must be a finite number", index)
        if not rule.holds(value):
            raise _bad(table, key, value, rule.describe(), index)
    elif isinstance(rule, _Vec):
        for i, v in enumerate(value):
            if not math.isfinite(v):
                raise _bad(table, key, value, f"item {i + 1} must be a finite number", index)
            if not rule.each.holds(v):
                raise _bad(table, key, value, f"item {i + 1} {rule.each.describe()}", index)
        if rule.some_positive and not any(v > 0 for v in value):
            raise _bad(table, key, value, "at least one item must be positive", index)
    elif isinstance(rule, _Choice):
        if value not in rule.options:
            msg = f"must be one of {', '.join(rule.options)}{_close(value, rule.options)}"
            raise _bad(table, key, value, msg, index)
    elif isinstance(rule, _Text) and not (0 < len(value) <= rule.max_chars and value.isprintable()):
        raise _bad(table, key, value, f"must be 1 to {rule.max_chars} printable characters", index)


def _check_table(table: str, obj: Any, index: int | None = None) -> None:
    for f in dataclasses.fields(obj):
        _check(table, f.name, getattr(obj, f.name), _RULES[table][f.name], index)


def _check_manoeuvres(target: Target) -> None:
    """Each segment within its rules, in time order, not overlapping, the speed kept > 0."""
    table = "target.manoeuvre"
    end_prev = -math.inf
    speed = math.hypot(target.vn_mps, target.ve_mps)
    for i, m in enumerate(target.manoeuvre):
        _check_table(table, m, i)
        if m.t_s < end_prev:
            raise _bad(table, "t_s", m.t_s, f"must be at least {_num(end_prev)} s, the end of "
                       f"the segment before: segments in time order, not overlapping", i)
        end_prev = m.end_s
        if m.turn_rate_dps != 0.0 and speed <= 0.0 and m.accel_mps2 == 0.0:
            raise _bad(table, "turn_rate_dps", m.turn_rate_dps,
                       "a target at rest cannot turn (give it a velocity or accel_mps2)", i)
        speed += m.accel_mps2 * m.duration_s
        if speed < 0.0:
            raise _bad(table, "accel_mps2", m.accel_mps2,
                       f"the speed would fall below 0 within the segment ({_num(speed)} m/s "
                       "at its end): the target flies forwards", i)


def _validate(s: Scenario) -> None:
    """Every value of ``s`` within its rule (``_RULES``), and the keys that depend on another."""
    for key in _TOP_SCALARS:
        _check("", key, getattr(s, key), _RULES[""][key])
    for table in _TABLES:
        _check_table(table, getattr(s, table))
    if not s.vehicles:
        raise ConfigError("[[vehicle]]: at least one [[vehicle]] table is required")
    if len(s.vehicles) > MAX_VEHICLES:
        raise ConfigError(
            f"[[vehicle]]: {len(s.vehicles)} tables; at most {MAX_VEHICLES} aircraft "
            "(MAVLink system ids)"
        )
    for i, v in enumerate(s.vehicles):
        _check_table("vehicle", v, i)
    _check_manoeuvres(s.target)
    area = s.filter.search_area_m
    if area is not None and not (area[0] < area[1] and area[2] < area[3]):
        raise _bad("filter", "search_area_m", area,
                   "must be [north_min, north_max, east_min, east_max] with min < max")
    if s.duration_s < s.dt_s:
        raise _bad("", "duration_s", s.duration_s, f"must be at least dt_s = {_show(s.dt_s)}")
    if s.steps > MAX_STEPS:
        raise _bad(
            "", "duration_s", s.duration_s,
            f"{s.steps} epochs of dt_s = {_show(s.dt_s)} s; at most {MAX_STEPS} per run "
            "(each is planned, and the whole run is kept in memory)",
        )  # fmt: skip
