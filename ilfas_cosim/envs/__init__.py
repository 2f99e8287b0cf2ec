"""The Sailing layer's environments and the ids ``import ilfas_cosim`` registers.

- ``ilfas/HarbourSailing-v0``: :class:`HarbourSailingEnv` (Gymnasium), the own ship among a
  case's traffic; ``parallel_env``: every ship an agent (PettingZoo).
- ``ilfas/HarbourSailingRoute-v0``: the same under the Mission layer's route and the reward
  shaping (:mod:`.wrappers`): what ``ilfas-cosim train`` solves.
- ``gym.make_vec`` of either: N episodes in one process (:mod:`.vector`).
"""

from .sailing import HarbourParallelEnv, HarbourSailingEnv, parallel_env

__all__ = ["HarbourSailingEnv", "HarbourParallelEnv", "parallel_env"]


def __getattr__(name: str) -> type:  # the class as first spelt, with a DeprecationWarning
    from . import sailing

    if name != "HarborSailingEnv":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(sailing, name)
