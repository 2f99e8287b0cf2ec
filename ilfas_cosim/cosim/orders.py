"""Sailing's orders to its ship (paper Formula 2): one change of telegraph, one of helm.

Each decision is two choices of three, as ``MultiDiscrete([3, 3])``: speed up, keep or down
by the vessel's speed step, and heading to port, kept or to starboard by its heading step.
The simulator carries them out (:meth:`.HarbourSim.order`); the scripted pilots and the case
ships' follower give them in the same terms, so any of them can sail any ship.
"""

SPEED_UP, KEEP, SPEED_DOWN = 0, 1, 2  # speed; heading: 0 to port, KEEP, 2 to starboard
PORT, STARBOARD = 0, 2
