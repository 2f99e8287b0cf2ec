"""The user's config file (TOML), read into typed sections with one-line errors.

Section and key names are the contract of docs/design.md; unknown keys are errors so a typo
never silently falls back to a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .paths import project_root
from .tomlcompat import read_toml

ENVIRONMENT_VARIABLES = ("current_north", "current_east", "wind_speed", "wind_from",
                         "wave_height", "wave_period", "wave_from")


@dataclass(frozen=True)
class SimulationConfig:
    step: float = 0.1
    decision_period: float = 3.0
    max_time: float = 1800.0
    # s: a heading order the other way within this time of the ship's last heading order
    # is not obeyed (the helm holds), for the ships a Sailing policy orders; 0 (default) off.
    # COLREG rule 8(b): a succession of small alterations should be avoided
    helm_hold: float = 0.0
    # Sailing's heading choice moves the course it names off the Mission layer's track, and
    # a helmsman holds that course (envs/helmsman.py), the default since session 32; false:
    # it steps the target heading itself. A policy side setting, recorded in the weights'
    # observation layout (the shipped weights need it on)
    course_orders: bool = True


@dataclass(frozen=True)
class EnvironmentConfig:
    fmu: Path = Path("plugins/calm.fmu")
    parameters: dict[str, Any] = field(default_factory=dict)
    map: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class WorldConfig:
    map: Path = Path("cases/harbour.geojson")


@dataclass(frozen=True)
class SensorsConfig:
    lidar_rays: int = 32
    lidar_range: float = 300.0
    lidar_mount_height: float = 3.0
    gnss_position_std: float = 0.0
    gnss_heading_std: float = 0.0
    ais_interval: float = 2.0
    ais_position_std: float = 5.0
    tracked_ships: int = 3
    # per tracked ship, the give-way / stand-on duty held toward it (cosim/duties.py): off
    # by default, so weights trained without it keep their layout
    duties: bool = False


@dataclass(frozen=True)
class RewardsConfig:
    arrival: float = 10.0
    collision: float = -10.0
    progress: float = 0.01
    step: float = -0.01
    wrong_lane: float = 0.0
    recreation_zone: float = 0.0
    control_action: float = 0.0  # per speed or steering change (the paper counts them)
    # per heading order the other way from the ship's last one (port after starboard): the
    # weave that route_heading, being potential-based shaping, leaves free of cost
    helm_reversal: float = 0.0
    route_heading: float = 1.0  # per radian the target heading turns towards the route
    # per decision at full collision risk: the nearest approach to some ship will be under
    # cpa_limit metres within tcpa_limit seconds (a radar's CPA/TCPA alarm), scaled by how
    # far under and how soon
    close_quarters: float = -0.1
    cpa_limit: float = 100.0
    tcpa_limit: float = 60.0
    # 0: CPA and distance between the ships' centres, as a radar measures them; 1: between
    # circles of half a ship length round each (the hulls), so long ships feel close sooner
    cpa_between_hulls: float = 0.0
    # the rules, paid as the ship sails (envs.risk.rule_duties: at risk of passing inside
    # [colreg] domain_open_water lengths within tcpa_limit): per heading order to starboard
    # (+) or port (-) while the ship should give way, and per order of any kind while it
    # should stand on
    give_way: float = 0.0
    stand_on: float = 0.0
    # per decision, x the cosine of the bearing off the bow of a ship crossing from
    # starboard at risk: the give-way ship is to pass astern of her (rule 15; a cost)
    cross_ahead: float = 0.0
    # at the episode's end, per encounter the COLREG judge finds sailed against its rule
    # (envs.wrappers.RuleBreaches; a cost, so negative)
    rule_breach: float = 0.0
    arrival_radius: float = 50.0


def reward_range_error(key: str, value: float) -> str | None:
    """What is wrong with ``value`` for the ``[rewards]`` key ``key``, or None. One check
    for the config's ``[rewards]`` and for a curriculum stage's ``rewards`` overrides."""
    if key in ("cpa_limit", "tcpa_limit") and not value > 0:
        return "must be > 0"
    if key == "cpa_between_hulls" and not 0.0 <= value <= 1.0:
        return "must be between 0 (between centres) and 1 (between the hulls)"
    return None


@dataclass(frozen=True)
class BusConfig:
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    connect: list[str] = field(default_factory=list)
    # which policy processes answer the simulator: one for every ship (the self-play layout),
    # or the autonomous ship and the case-driven neighbours apart
    policies: list[str] = field(default_factory=lambda: ["all"])


@dataclass(frozen=True)
class RecordingConfig:
    dir: Path = Path("recordings")


@dataclass(frozen=True)
class ColregConfig:
    """``[colreg]``: the thresholds the COLREG judge (:mod:`ilfas_cosim.colreg`) applies."""

    domain_open_water: float = 2.0  # own lengths, hull to hull, a pass keeps in open water
    domain_channel: float = 0.5  # ... when own's midship is in a channel lane at the CPA
    risk_cpa: float = 500.0  # m, centre to centre: a predicted CPA under this ...
    risk_tcpa: float = 900.0  # s: ... within this time is a risk of collision (rule 7)
    detection_range: float = 4000.0  # m: ships farther apart are not yet in an encounter
    course_alteration: float = 15.0  # deg: a substantial alteration of course (rules 14, 16)
    port_tolerance: float = 10.0  # deg: turning more than this to port is a turn to port
    speed_alteration: float = 0.3  # of the speed at the start: a substantial change of speed
    early: float = 0.5  # rule 16: the first substantial action within this x TCPA at start
    keep_course: float = 10.0  # deg: rule 17, the stand-on ship keeps course within this ...
    keep_speed: float = 0.3  # ... and speed within this fraction, until the give-way fails
    stand_on_acts: float = 120.0  # s: give-way has failed at a TCPA under this, hull CPA in domain


@dataclass(frozen=True)
class Config:
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    rewards: RewardsConfig = field(default_factory=RewardsConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    colreg: ColregConfig = field(default_factory=ColregConfig)  # how eval judges encounters
    source: Path | None = None

    @property
    def steps_per_decision(self) -> int:
        return round(self.simulation.decision_period / self.simulation.step)


def _resolve(value: str, base: Path) -> Path:
    p = Path(value).expanduser()
    if p.is_absolute():
        return p
    for root in (base, project_root()):
        if (root / p).exists() or (root / p).with_suffix("").is_dir():
            return (root / p).resolve()
    return (base / p).resolve()


def _section(cls: type, raw: dict, where: str, base: Path):
    known = {f.name: f for f in fields(cls)}
    values = {}
    for key, value in raw.items():
        if key not in known:
            raise ConfigError(f"{where}: unknown key '{key}'; known keys: "
                              f"{', '.join(sorted(known))}")
        default = known[key].default
        if isinstance(default, Path):
            if not isinstance(value, str):
                raise ConfigError(f"{where}.{key} must be a path string, got {value!r}")
            value = _resolve(value, base)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{key} must be true or false, got {value!r}")
        elif isinstance(default, (int, float)):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ConfigError(f"{where}.{key} must be a number, got {value!r}")
            if isinstance(default, int) and not isinstance(default, bool):
                if value != int(value):
                    raise ConfigError(f"{where}.{key} must be an integer, got {value!r}")
                value = int(value)
            if not math.isfinite(value):
                raise ConfigError(f"{where}.{key} must be finite, got {value!r}")
        values[key] = value
    obj = cls(**values)
    for key, default in ((f.name, f.default) for f in fields(cls)):
        if isinstance(default, Path) and key not in values:
            object.__setattr__(obj, key, _resolve(str(default), base))
    return obj


_SECTIONS = {"simulation": SimulationConfig, "environment": EnvironmentConfig,
             "world": WorldConfig, "sensors": SensorsConfig, "rewards": RewardsConfig,
             "bus": BusConfig, "recording": RecordingConfig, "colreg": ColregConfig}


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Read ``path`` (default: the project's ``config.toml``), then apply ``overrides``
    given as ``{section: {key: value}}``."""
    path = Path(path) if path else project_root() / "config.toml"
    if not path.exists():
        raise ConfigError(f"config file {path} does not exist; pass --config PATH")
    raw = read_toml(path, "config file")
    for section, values in (overrides or {}).items():
        raw.setdefault(section, {}).update(values)
    base = path.resolve().parent
    parts = {}
    for name, value in raw.items():
        if name not in _SECTIONS:
            raise ConfigError(f"{path}: unknown section [{name}]; known: "
                              f"{', '.join(sorted(_SECTIONS))}")
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: [{name}] must be a table")
        parts[name] = _section(_SECTIONS[name], value, f"{path}: [{name}]", base)
    for name, cls in _SECTIONS.items():  # absent sections: defaults, with paths resolved
        parts.setdefault(name, _section(cls, {}, f"{path}: [{name}]", base))
    config = Config(**parts, source=path)
    sim = config.simulation
    if not (sim.step > 0 and sim.decision_period >= sim.step):
        raise ConfigError(f"{path}: [simulation] needs step > 0 and decision_period >= step "
                          f"(got step = {sim.step}, decision_period = {sim.decision_period})")
    ratio = sim.decision_period / sim.step
    if abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(f"{path}: [simulation] decision_period = {sim.decision_period} must "
                          f"be a whole number of steps of {sim.step}")
    if sim.helm_hold < 0:
        raise ConfigError(f"{path}: [simulation] helm_hold = {sim.helm_hold} must be >= 0 "
                          "(seconds; 0 turns the hold off)")
    if sim.max_time <= 0 or sim.step < 1e-3 or ratio > 100_000:
        raise ConfigError(f"{path}: [simulation] needs max_time > 0, step >= 0.001 s and at "
                          f"most 100000 steps per decision (got max_time = {sim.max_time}, "
                          f"step = {sim.step}, decision_period = {sim.decision_period})")
    sensors = config.sensors
    for key, low, strict in (("lidar_rays", 1, False), ("tracked_ships", 0, False),
                             ("lidar_range", 0.0, True), ("ais_interval", 0.0, True),
                             ("gnss_position_std", 0.0, False),
                             ("gnss_heading_std", 0.0, False), ("ais_position_std", 0.0, False)):
        value = getattr(sensors, key)
        if value < low or (strict and value == low):
            raise ConfigError(f"{path}: [sensors] {key} = {value} must be "
                              f"{'>' if strict else '>='} {low}")
    for key in ("listen", "connect", "policies"):
        value = getattr(config.bus, key)
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise ConfigError(f"{path}: [bus] {key} must be a list of strings, e.g. "
                              f'{key} = ["tcp/127.0.0.1:7447"], got {value!r}')
        bad = [v for v in value if key != "policies" and "/" not in v]
        if bad:
            raise ConfigError(f"{path}: [bus] {key} = {bad[0]!r} is no zenoh endpoint; write "
                              "PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    if sorted(config.bus.policies) not in (["all"], ["neighbours", "own"]):
        raise ConfigError(f"{path}: [bus] policies = {config.bus.policies!r}; use [\"all\"] "
                          f"(one process for every ship) or [\"own\", \"neighbours\"]")
    for f in fields(RewardsConfig):
        value = getattr(config.rewards, f.name)
        problem = reward_range_error(f.name, value)
        if problem:
            raise ConfigError(f"{path}: [rewards] {f.name} = {value} {problem}")
    bad = [k for k in config.environment.map if k not in ENVIRONMENT_VARIABLES]
    if bad:
        raise ConfigError(f"{path}: [environment.map] maps unknown project variable(s) "
                          f"{', '.join(bad)}; map from: {', '.join(ENVIRONMENT_VARIABLES)}")
    return config
