"""The Sailing layer's environments and the ids ``import ilfas_cosim`` registers.

- ``ilfas/HarborSailing-v0``: :class:`HarborSailingEnv` (Gymnasium), the own ship among a
  case's traffic; ``parallel_env``: every ship an agent (PettingZoo).
- ``ilfas/HarborSailingRoute-v0``: the same under the Mission layer's route and the reward
  shaping (:mod:`.wrappers`): what ``ilfas-cosim train`` solves.
- ``gym.make_vec`` of either: N episodes in one process (:mod:`.vector`).
"""

from .sailing import HarborSailingEnv, HarbourParallelEnv, parallel_env

__all__ = ["HarborSailingEnv", "HarbourParallelEnv", "parallel_env"]
