"""Scenario configuration: loaded once from TOML into frozen dataclasses.

Every table and key is validated on load; a bad file raises one
:class:`ConfigError` naming the key, before anything runs. ``paper_scenario()``
is the paper's section V set-up with the choices the paper leaves open
(docs/conventions.md, "The paper scenario").
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from muav_core import vehicle as _vehicle

SPEED_OF_LIGHT_MPS = 299_792_458.0

PROCESS_NOISE_MODELS = ("paper", "wna")
COSTS = ("trace", "info", "entropy")
PLANNERS = ("brute", "ml", "straight", "guarded")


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
    """Carrier and measurement noise R, in range units (docs/conventions.md)."""

    carrier_hz: float = 1.0e9
    range_var_m2: float = 10.0
    range_rate_var_m2ps2: float = 10.0


@dataclass(frozen=True)
class Target:
    """Initial truth of the constant-velocity target, state [n, e, vn, ve]."""

    north_m: float = 1000.0
    east_m: float = -1000.0
    vn_mps: float = 0.0
    ve_mps: float = 20.0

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
    """Prior and gating of the tracker."""

    initial_std: tuple[float, float, float, float] = (100.0, 100.0, 10.0, 10.0)
    gate_probability: float = 0.9999  # per-receiver chi-square gate, 2 dof; 1.0 disables
    # Measurement-update linearisations: 1 is the paper's EKF; more is the iterated EKF
    # (Gauss-Newton on the update). Opt-in: it keeps some tracks the EKF loses, loses others.
    iterations: int = 1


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
    defaults are fitted to ArduPlane SITL.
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
    initiate_pos_std_m : float
        At the first epoch it plans, the ground station initiates the track from that
        epoch's measurements (:mod:`muav_core.initiation`) when the prior predicted to it
        has a position standard deviation (largest axis) above this [m].
    reinitiate_after_epochs : int
        Track loss: after this many consecutive epochs in which the gate rejected every
        measurement, the track is initiated again from the next epoch (0 = never).
    drift_warn_s : float
        Real time: warn while the aircraft's clocks are more than this apart [vehicle s].
    max_stale_fraction : float
        A run in which more than this fraction of the radar arrived after its epoch was
        planned (stale) failed: it planned on partial data. Also the live warning's level.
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
    initiate_pos_std_m: float = 500.0
    reinitiate_after_epochs: int = 3
    drift_warn_s: float = 0.5
    max_stale_fraction: float = 0.05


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


# ----------------------------------------------------------------------------- loading

_TABLES: dict[str, type] = {
    "base": Base,
    "radar": Radar,
    "target": Target,
    "process_noise": ProcessNoise,
    "filter": FilterConfig,
    "wind": Wind,
    "planner": PlannerConfig,
    "fleet": FleetConfig,
    "gcs": GcsConfig,
}
_TOP_SCALARS = {"name": str, "duration_s": float, "dt_s": float, "seed": int}


def _coerce(key: str, value: Any, annotation: str) -> Any:
    """Convert a TOML value to the dataclass field's declared type, or raise."""
    ann = annotation.replace(" ", "")
    optional = ann.endswith("|None")
    if optional:
        ann = ann[: -len("|None")]
        if value is None:
            return None
    if ann == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if ann == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if ann == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if ann == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if ann.startswith("tuple[float"):
        n = ann.count("float")
        if (
            not isinstance(value, list)
            or len(value) != n
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise ConfigError(f"{key}: expected a list of {n} numbers, got {value!r}")
        return tuple(float(v) for v in value)
    raise ConfigError(f"{key}: unsupported type {annotation}")  # pragma: no cover


def _build(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for name, value in table.items():
        kwargs[name] = _coerce(f"{where}.{name}", value, str(fields[name].type))
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required key is missing
        missing = [
            f.name
            for f in fields.values()
            if f.default is dataclasses.MISSING
            and f.default_factory is dataclasses.MISSING
            and f.name not in kwargs
        ]
        raise ConfigError(
            f"{where}.{missing[0] if missing else '?'}: required key missing"
        ) from exc


def from_mapping(data: Mapping[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from a parsed TOML mapping."""
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in _TOP_SCALARS:
            kwargs[key] = _coerce(key, value, _TOP_SCALARS[key].__name__)
        elif key in _TABLES:
            kwargs[key] = _build(_TABLES[key], value, key)
        elif key == "vehicle":
            if not isinstance(value, list) or not value:
                raise ConfigError("vehicle: expected one or more [[vehicle]] tables")
            kwargs["vehicles"] = tuple(
                _build(VehicleInit, v, f"vehicle[{i}]") for i, v in enumerate(value)
            )
        else:
            raise ConfigError(f"{key}: unknown key")
    if "vehicles" not in kwargs:
        raise ConfigError("vehicle: at least one [[vehicle]] table is required")
    scenario = Scenario(**kwargs)
    _validate(scenario)
    return scenario


def from_toml(path: str | Path) -> Scenario:
    """Load a scenario file; raises :class:`ConfigError` naming the bad key."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: no such scenario file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    try:
        return from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from exc


def paper_scenario() -> Scenario:
    """The paper's section V scenario (shipped as ``scenarios/paper.toml``)."""
    text = resources.files("muav_core").joinpath("scenarios/paper.toml").read_text()
    return from_mapping(tomllib.loads(text))


def _require(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{key}: {msg}")


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def _validate(s: Scenario) -> None:
    _require(s.dt_s > 0 and math.isfinite(s.dt_s), "dt_s", "must be a positive number")
    _require(
        s.duration_s >= s.dt_s and math.isfinite(s.duration_s),
        "duration_s",
        "must be at least dt_s",
    )
    _require(s.seed >= 0, "seed", "must be non-negative")
    _require(-90 <= s.base.lat_deg <= 90, "base.lat_deg", "must be in [-90, 90]")
    _require(-180 <= s.base.lon_deg <= 180, "base.lon_deg", "must be in [-180, 180]")
    _require(s.radar.carrier_hz > 0, "radar.carrier_hz", "must be positive")
    _require(s.radar.range_var_m2 > 0, "radar.range_var_m2", "must be positive")
    _require(s.radar.range_rate_var_m2ps2 > 0, "radar.range_rate_var_m2ps2", "must be positive")
    _require(_finite(*s.target.state), "target", "all values must be finite")
    _require(
        s.process_noise.model in PROCESS_NOISE_MODELS,
        "process_noise.model",
        f"must be one of {PROCESS_NOISE_MODELS}",
    )
    _require(s.process_noise.q >= 0, "process_noise.q", "must be non-negative")
    _require(all(v > 0 for v in s.filter.initial_std), "filter.initial_std", "must all be positive")
    _require(0 < s.filter.gate_probability <= 1, "filter.gate_probability", "must be in (0, 1]")
    _require(1 <= s.filter.iterations <= 50, "filter.iterations", "must be in [1, 50]")
    for i, v in enumerate(s.vehicles):
        k = f"vehicle[{i}]"
        _require(_finite(v.north_m, v.east_m, v.heading_deg), k, "values must be finite")
        _require(v.speed_mps > 0, f"{k}.speed_mps", "must be positive")
        _require(v.alpha_psi > 0, f"{k}.alpha_psi", "must be positive")
        _require(v.turn_model in _vehicle.TURN_MODELS, f"{k}.turn_model",
                 f"must be one of {', '.join(_vehicle.TURN_MODELS)}")  # fmt: skip
        _require(0 < v.roll_limit_deg < 90, f"{k}.roll_limit_deg", "must be in (0, 90)")
        _require(0 <= v.roll_tau_s <= 10, f"{k}.roll_tau_s", "must be in [0, 10]")
        _require(0 < v.heading_gain_per_s <= 100, f"{k}.heading_gain_per_s",
                 "must be in (0, 100]")  # fmt: skip
        _require(0 < v.turn_efficiency <= 1, f"{k}.turn_efficiency", "must be in (0, 1]")
    _require(len(s.vehicles) <= 250, "vehicle", "at most 250 aircraft (MAVLink system ids)")
    p = s.planner
    _require(0 < p.grid_step_deg <= 90, "planner.grid_step_deg", "must be in (0, 90]")
    _require(math.isfinite(p.grid_offset_deg), "planner.grid_offset_deg", "must be finite")
    _require(p.max_candidates > 0, "planner.max_candidates", "must be positive")
    _require(p.chunk_candidates > 0, "planner.chunk_candidates", "must be positive")
    _require(p.ml_samples >= 3, "planner.ml_samples", "must be at least 3")
    _require(
        p.max_turn_deg is None or 0 < p.max_turn_deg <= 180,
        "planner.max_turn_deg",
        "must be in (0, 180]",
    )
    _require(p.info_horizon >= 1, "planner.info_horizon", "must be at least 1")
    _require(all(w >= 0 for w in p.trace_weights), "planner.trace_weights", "must be >= 0")
    _require(0 < p.guarded_grid_deg <= 90, "planner.guarded_grid_deg", "must be in (0, 90]")
    _require(p.guarded_rounds >= 0, "planner.guarded_rounds", "must be >= 0")
    _require(
        0 < p.guarded_pair_grid_deg <= 90,
        "planner.guarded_pair_grid_deg",
        "must be in (0, 90]",
    )
    _require(p.guarded_pair_max_candidates >= 0, "planner.guarded_pair_max_candidates",
             "must be >= 0")  # fmt: skip
    f = s.fleet
    _require(0 < f.telemetry_hz <= 100, "fleet.telemetry_hz", "must be in (0, 100]")
    _require(f.gcs_timeout_s > 0, "fleet.gcs_timeout_s", "must be positive")
    _require(f.profile in ("guided", "arduplane", "arduplane-notakeoff"), "fleet.profile",
             "guided, arduplane or arduplane-notakeoff")  # fmt: skip
    _require(f.heading_accel_mps2 > 0, "fleet.heading_accel_mps2", "must be positive")
    g = s.gcs
    _require(
        g.takeoff_alt_m is None or 0 < g.takeoff_alt_m <= 10_000,
        "gcs.takeoff_alt_m",
        "must be in (0, 10000]",
    )
    _require(0 < g.alt_reached_m <= 1_000, "gcs.alt_reached_m", "must be in (0, 1000]")
    _require(0 <= g.climb_rate_mps <= 100, "gcs.climb_rate_mps", "must be in [0, 100]")
    _require(0 < g.position_hz <= 100, "gcs.position_hz", "must be in (0, 100]")
    _require(0 < g.status_hz <= 100, "gcs.status_hz", "must be in (0, 100]")
    _require(0 < g.retry_s <= 60, "gcs.retry_s", "must be in (0, 60]")
    _require(
        0 <= g.heading_min_interval_s <= 3600,
        "gcs.heading_min_interval_s",
        "must be in [0, 3600]",
    )
    _require(g.initiate_pos_std_m > 0 and math.isfinite(g.initiate_pos_std_m),
             "gcs.initiate_pos_std_m", "must be a positive number")  # fmt: skip
    _require(0 <= g.reinitiate_after_epochs <= 10_000, "gcs.reinitiate_after_epochs",
             "must be in [0, 10000]")  # fmt: skip
    _require(0 < g.drift_warn_s <= 3600, "gcs.drift_warn_s", "must be in (0, 3600]")
    _require(0 <= g.max_stale_fraction <= 1, "gcs.max_stale_fraction", "must be in [0, 1]")
