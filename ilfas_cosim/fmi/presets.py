"""Vessel presets: parameter sets of the MMG hull FMU, chosen by name in the config.

The table lives in ``ilfas_cosim/data/vessels.toml`` with the source of every number; this
module turns principal particulars into a full MMG parameter set (see the file's header).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from importlib import resources

from ..errors import ConfigError
from ..tomlcompat import tomllib

# KVLCC2 (Yasukawa & Yoshimura 2015): the base every harbour preset is scaled from.
KVLCC2 = {
    "L": 7.0, "B": 1.27, "d": 0.46, "Cb": 0.810,
    "m_x": 0.022, "m_y": 0.223, "J_z": 0.011,
    "Y_v": -0.315, "N_v": -0.137, "N_r": -0.049,
    "R_0": 0.022, "t_P": 0.220, "w_P0": 0.40, "k_0": 0.2931, "k_1": -0.2753, "k_2": -0.1385,
}
WATER_DENSITY = 1025.0


def kijima_linear(L: float, B: float, d: float, Cb: float) -> dict[str, float]:
    """Kijima et al. (1990) estimates of Y'_v, N'_v, N'_r (non-dimensional by L d)."""
    k = 2.0 * d / L
    return {"Y_v": -(0.5 * math.pi * k + 1.4 * Cb * B / L), "N_v": -k, "N_r": -0.54 * k + k * k}


def self_propulsion_revs(p: dict[str, float], speed: float) -> float:
    """Propeller revolutions [rev/s] at which thrust balances resistance at ``speed`` m/s.

    Exact for the hull FMU in straight, steady motion without wind or waves: the rudder is
    amidships and gives no force, so (1 - t_P) T(n) = R_0' 0.5 rho L d U^2 with the FMU's
    T = rho D^2 (k0 n^2 D^2 + k1 n u_P D + k2 u_P^2), u_P = U (1 - w_P0).
    """
    rho, L, d, D = p["rho"], p["L"], p["d"], p["D_P"]
    u_p = speed * (1.0 - p["w_P0"])
    resistance = p["R_0"] * 0.5 * rho * L * d * speed * speed
    a = p["k_0"] * D**4
    b = p["k_1"] * u_p * D**3
    c = p["k_2"] * u_p * u_p * D * D - resistance / ((1.0 - p["t_P"]) * rho)
    return (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)


@dataclass(frozen=True)
class Vessel:
    """One preset: the FMU parameters plus what a policy needs to sail the ship."""

    name: str
    description: str
    source: str
    parameters: dict[str, float] = field(repr=False)
    service_speed: float  # m/s through the water
    service_revs: float  # rev/s that hold service_speed on a straight course
    speed_step: float  # m/s per Sailing speed-up/down
    heading_step: float  # rad per Sailing left/right

    @property
    def max_speed(self) -> float:
        """The fastest target speed Sailing may ask for: 1.3 times service speed."""
        return 1.3 * self.service_speed

    @property
    def length(self) -> float:
        return self.parameters["L"]

    @property
    def beam(self) -> float:
        return self.parameters["B"]

    def start_parameters(self, north: float, east: float, heading: float,
                         speed: float | None = None) -> dict[str, float]:
        """Parameters for an instance starting at a pose, at ``speed`` (default service)."""
        u = self.service_speed if speed is None else speed
        revs = self_propulsion_revs(self.parameters, u) if u > 0 else 0.0
        return {**self.parameters, "north0": north, "east0": east, "heading0": heading,
                "u0": u, "propeller0": revs}


def _derive(name: str, row: dict) -> Vessel:
    given = dict(row.get("parameters", {}))
    if row.get("exact"):
        params = {"rho": WATER_DENSITY, **given}
    else:
        try:
            L, B, d, Cb = given["L"], given["B"], given["d"], float(row["Cb"])
        except KeyError as e:
            raise ConfigError(f"vessel preset '{name}' lacks {e.args[0]}; presets need L, B, d "
                              "and Cb") from None
        for key, value in (("L", L), ("B", B), ("d", d), ("Cb", Cb)):
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise ConfigError(f"vessel preset '{name}': {key} = {value!r} must be a positive "
                                  "number")
        base = kijima_linear(KVLCC2["L"], KVLCC2["B"], KVLCC2["d"], KVLCC2["Cb"])
        own = kijima_linear(L, B, d, Cb)
        mass_ratio = (Cb * B / L) / (KVLCC2["Cb"] * KVLCC2["B"] / KVLCC2["L"])
        params = {
            "rho": WATER_DENSITY,
            "mass": WATER_DENSITY * Cb * L * B * d,
            "x_G": 0.0,
            "kzz": 0.25,
            "m_x": KVLCC2["m_x"] * mass_ratio,
            "m_y": KVLCC2["m_y"] * mass_ratio,
            "J_z": KVLCC2["J_z"] * mass_ratio,
            **{k: KVLCC2[k] * own[k] / base[k] for k in ("Y_v", "N_v", "N_r")},
            **given,
        }
    for key in ("R_0", "t_P", "w_P0", "k_0", "k_1", "k_2"):
        params.setdefault(key, KVLCC2[key])
    speed = float(row["service_speed"])
    revs = self_propulsion_revs(params, speed)
    params.setdefault("propeller_max", round(1.5 * revs, 3))
    params.setdefault("propeller_min", -round(0.8 * params["propeller_max"], 3))
    return Vessel(name=name, description=row.get("description", ""),
                  source=row.get("source", ""), parameters=params, service_speed=speed,
                  service_revs=revs, speed_step=float(row.get("speed_step", 0.5)),
                  heading_step=math.radians(float(row.get("heading_step_deg", 5.0))))


@cache
def load_presets() -> dict[str, Vessel]:
    text = resources.files("ilfas_cosim").joinpath("data/vessels.toml").read_text()
    return {name: _derive(name, row) for name, row in tomllib.loads(text).items()}


def get_preset(name: str) -> Vessel:
    presets = load_presets()
    try:
        return presets[name]
    except KeyError:
        raise ConfigError(f"unknown vessel preset '{name}'; known presets: "
                          f"{', '.join(sorted(presets))}") from None
