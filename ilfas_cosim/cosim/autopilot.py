"""The PID autopilot: the named stand-in for a learned Control layer.

The control law lives in the ``fmus/autopilot_pid`` FMU, one instance per ship, so a whole
decision period runs inside the C algorithm. This module tunes it for a vessel: the
derivative time is the ship's own time constant L/U, and the speed loop feeds forward the
exact self-propulsion revolutions of the hull model (thrust and resistance both scale with
U², so n(U) = c·U) plus a proportional correction of the same size, eight times as strong
when slowing down, and at least dead slow astern (a quarter of the service revolutions)
until the ship has all but stopped: a stop takes 5-8 ship lengths, like a real crash stop,
and ends at rest instead of creeping on.
The default heading gains (2.0 rad/rad, derivative time 1.5 L/U) turn every preset 30
degrees with under 1 degree of overshoot in about 3.5 L/U.
"""

from __future__ import annotations

from ..fmi.presets import Vessel

AUTOPILOT_INPUTS = ("target_speed", "target_heading", "heading", "u", "r")
AUTOPILOT_OUTPUTS = ("rudder_cmd", "propeller_cmd")


def autopilot_parameters(vessel: Vessel, heading_gain: float = 2.0, damping: float = 1.5,
                         speed_gain: float = 1.0, brake_gain: float = 8.0) -> dict[str, float]:
    """FMU parameters of ``autopilot_pid`` for ``vessel``."""
    p = vessel.parameters
    revs_per_speed = vessel.service_revs / vessel.service_speed
    return {"heading_gain": heading_gain,
            "derivative_time": damping * vessel.length / vessel.service_speed,
            "revs_per_speed": revs_per_speed, "speed_gain": speed_gain * revs_per_speed,
            "brake_gain": brake_gain * revs_per_speed,
            "dead_slow": 0.25 * vessel.service_revs, "stop_speed": 0.02,
            "rudder_max": p["rudder_max"], "propeller_min": p["propeller_min"],
            "propeller_max": p["propeller_max"]}
