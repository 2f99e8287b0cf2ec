"""ilfas-cosim: a co-simulation platform on which autonomous ships learn harbour manoeuvres.

Glossary (one noun per concept, after OSP libcosim):
model       an FMU file (hull or environment plug-in);
instance    one instantiated copy of a model (one per ship, one for the environment);
variable    a named FMI value of a model (``rudder_cmd``, ``north``...);
step        one communication step of the co-simulation (``[simulation] step``);
episode     one run from reset to termination or truncation;
case        a human-written script of neighbouring ships; agent: a ship driven by a policy.
"""

__version__ = "0.1.0"

# the Gymnasium ids, as env packages register theirs on import; the entry points are strings,
# so nothing of the simulator loads until an env is made
_IDS = {"ilfas/HarbourSailing-v0": ("ilfas_cosim.envs.sailing:make_env",
                                    "ilfas_cosim.envs.vector:make_plain_vector"),
        "ilfas/HarbourSailingRoute-v0": ("ilfas_cosim.envs.sailing:make_route_env",
                                         "ilfas_cosim.envs.vector:make_vector"),
        # the first spelling, kept working with a DeprecationWarning (envs/aliases.py)
        "ilfas/HarborSailing-v0": ("ilfas_cosim.envs.aliases:harbor_sailing",
                                   "ilfas_cosim.envs.aliases:harbor_sailing_vector"),
        "ilfas/HarborSailingRoute-v0": ("ilfas_cosim.envs.aliases:harbor_sailing_route",
                                        "ilfas_cosim.envs.aliases:harbor_sailing_route_vector")}


def _register() -> None:
    import gymnasium as gym

    for env_id, (entry, vector) in _IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, vector_entry_point=vector)


_register()
