"""What the Sailing layer learns, apart from how it learns it: the actor-critic network and
the checkpoint files that carry its weights and the observation layout they were trained on.

The pilots that sail learned weights (:mod:`ilfas_cosim.policies`) need only this; the
training algorithms (:mod:`ilfas_cosim.rl`) build on it.
"""
