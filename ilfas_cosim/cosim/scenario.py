"""Which ships sail where: a scenario file (TOML) with one ``[[ships]]`` table per ship.

```toml
name = "demo_traffic"
[[ships]]
id = "own"                  # agent name
preset = "autonomous_ship"  # vessel preset (ilfas_cosim/data/vessels.toml)
start = [1050.0, -300.0, 180.0]   # north [m], east [m], heading [deg]
speed = 2.0                 # initial speed through the water [m/s] (default: service)
goal = "offshore_south"     # a destination/berth of the map, or [north, east]
```
The case files of the curriculum (cases/*.toml) extend this format with events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..fmi.presets import Vessel, get_preset
from ..paths import project_root
from ..tomlcompat import read_toml
from .world import Harbour


@dataclass(frozen=True)
class ShipSpec:
    id: str
    vessel: Vessel
    start: tuple[float, float, float]  # north, east, heading [rad]
    speed: float
    goal: np.ndarray  # (north, east)
    # False: passes through other neighbours (a benchmark's targets); own-ship contact counts
    collide_with_targets: bool = True

    def start_parameters(self) -> dict[str, float]:
        n, e, h = self.start
        return self.vessel.start_parameters(n, e, h, speed=self.speed)


@dataclass(frozen=True)
class Scenario:
    name: str
    ships: tuple[ShipSpec, ...]
    source: Path | None = None

    @property
    def ids(self) -> list[str]:
        return [s.id for s in self.ships]


def find_scenario(name: str | Path) -> Path:
    p = Path(name)
    if p.suffix == ".toml" and p.exists():
        return p
    candidate = project_root() / "cases" / f"{name}.toml"
    if candidate.exists():
        return candidate
    known = sorted(f.stem for f in (project_root() / "cases").glob("*.toml"))
    raise ConfigError(f"no case or scenario named '{name}'; known: {', '.join(known)}")


def load_scenario(name: str | Path, harbour: Harbour) -> Scenario:
    path = find_scenario(name)
    data = read_toml(path, "scenario file")
    ships = []
    seen = set()
    for k, row in enumerate(data.get("ships", [])):
        where = f"{path}: ships[{k}]"
        sid = row.get("id")
        if not sid or sid in seen:
            raise ConfigError(f"{where}: every ship needs a unique 'id' (got {sid!r})")
        seen.add(sid)
        vessel = get_preset(row.get("preset", "autonomous_ship"))
        start = row.get("start")
        if not (isinstance(start, list) and len(start) == 3
                and all(isinstance(x, (int, float)) for x in start)):
            raise ConfigError(f"{where} ('{sid}'): start must be [north, east, heading_deg]")
        n, e, h = (float(x) for x in start)
        if not harbour.inside_bounds(np.array([n]), np.array([e]))[0]:
            raise ConfigError(f"{where} ('{sid}'): start ({n:g}, {e:g}) is outside the map "
                              f"{harbour.source}")
        if harbour.on_obstacle(np.array([n]), np.array([e]))[0]:
            raise ConfigError(f"{where} ('{sid}'): start ({n:g}, {e:g}) is on land or a "
                              f"structure of {harbour.source}; move it into open water")
        goal = row.get("goal")
        if isinstance(goal, str):
            goal_ne = harbour.point(goal)
        elif isinstance(goal, list) and len(goal) == 2:
            goal_ne = np.array(goal, float)
        else:
            raise ConfigError(f"{where} ('{sid}'): goal must be a map point name or "
                              "[north, east]")
        speed = float(row.get("speed", vessel.service_speed))
        ships.append(ShipSpec(sid, vessel, (n, e, math.radians(h)), speed, goal_ne))
    if not ships:
        raise ConfigError(f"{path}: no [[ships]] defined")
    return Scenario(data.get("name", path.stem), tuple(ships), path)
