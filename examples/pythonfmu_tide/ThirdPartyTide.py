"""A third-party environment plug-in written with pythonfmu, with its own variable names.

It knows nothing of ilfas-cosim: it calls the current ``Current.vN`` / ``Current.vE`` and has
a steady east-going stream of ``Speed`` m/s, ramped in over ``Ramp`` seconds. The config
beside this file maps its names onto the project's (``[environment.map]``).

Build:  pythonfmu build -f ThirdPartyTide.py      (writes ThirdPartyTide.fmu here)
Run:    ilfas-cosim ... --config examples/pythonfmu_tide/config.toml
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class ThirdPartyTide(Fmi2Slave):
    author = "a third party"
    description = "Steady tidal stream towards a set direction, ramped in"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.speed = 0.5
        self.towards = 90.0
        self.ramp = 10.0
        self.vn = 0.0
        self.ve = 0.0
        for name, attr, start in (("Speed", "speed", 0.5), ("TowardsDeg", "towards", 90.0),
                                  ("Ramp", "ramp", 10.0)):
            self.register_variable(Real(name, start=start, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable,
                                        getter=lambda a=attr: getattr(self, a),
                                        setter=lambda v, a=attr: setattr(self, a, v)))
        # pythonfmu outputs need initial="exact" and a start value to validate
        self.register_variable(Real("Current.vN", start=0.0, causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, getter=lambda: self.vn))
        self.register_variable(Real("Current.vE", start=0.0, causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, getter=lambda: self.ve))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        ramp = min(1.0, t / self.ramp) if self.ramp > 0 else 1.0
        a = math.radians(self.towards)
        self.vn = ramp * self.speed * math.cos(a)
        self.ve = ramp * self.speed * math.sin(a)
        return True
