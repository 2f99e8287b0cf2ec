"""Did the own ship keep the collision regulations? One finished episode's tracks, judged.

A collision count says a policy failed; it does not say whether the encounters that ended
without one were sailed as the rules ask: a ship can reach its berth having crossed ahead of
every ship it was meant to give way to. This module finds the own ship's encounters in an
episode's tracks (every ship sampled at each decision), names each as
:func:`ilfas_cosim.cosim.encounters.encounter` does, and judges it by the rule that applies.
Pure numpy and cheap to import: ``eval`` runs it after every episode.

An encounter with a target **begins** at the first sample where both sail, they are at most
``detection_range`` apart and the straight-line prediction from positions and velocities
over ground puts the centres' CPA under ``risk_cpa`` with 0 <= TCPA <= ``risk_tcpa``: a risk
of collision (rule 7). It is classified at that sample. Its **closest approach** is the
minimum centre-to-centre range from then to the end of the episode; the rule is judged over
the **window** from the start to that closest approach. The **alteration** of course is own's
heading against its heading at the start, accumulated sample to sample (+ starboard, so a
round turn to starboard never reads as a turn to port); the change of speed is over ground,
as a fraction of the speed at the start. The **domain** is the hull-to-hull distance own
must keep: ``domain_channel`` own lengths when own's midship is in a channel lane at the
closest approach, ``domain_open_water`` own lengths otherwise.

| rule | encounter | own complies when, over the window |
| --- | --- | --- |
| 13 | overtaking | it stays outside the domain |
| 14 | head-on | it turns to starboard, never to port, and passes port to port (or wide) (*) |
| 15/16 | crossing from starboard | outside the domain, not ahead; early, substantial (*); no port |
| 17 | crossing from port | it stands on until the give-way ship fails; then not to port |
| 17 | overtaken | it stands on until the give-way ship fails |
| 2 | other stopped, own stopped | it stays outside the domain (good seamanship) |

- (*) *action needed*: the turn of rule 14 and the early, substantial action of rule 16 are
  asked only when the meeting as predicted at the start passes inside the domain (predicted
  hull CPA, as below). A pass already predicted clear, as two ships in their lanes of a
  channel meet, complies by staying clear and never turning to port.
- *turns to starboard*: an alteration of at least ``course_alteration``; *to port*: more than
  ``port_tolerance`` to port while the ships are at risk (predicted hull CPA, as below,
  inside the domain), from the first such sample; *wide*: outside the domain; *port to port*: the
  target on own's port side (relative bearing < 0) at the closest approach.
- *not ahead* (15): own's midship never crosses the target's course line (through its centre
  along its course over ground) farther ahead than the target's bow, interpolated between
  samples, up to one sample past the closest approach.
- *early*, *substantial* (16): the first sample where the alteration reaches
  ``course_alteration`` or the speed has changed by ``speed_alteration`` comes no later than
  ``early`` x the TCPA at the start, after the start; without one, "no substantial action".
- *stands on* (17): course within ``keep_course`` and speed within ``keep_speed`` up to and
  including the first sample where the give-way ship has clearly failed: 0 <= TCPA <
  ``stand_on_acts`` and predicted hull CPA (centre CPA less both half lengths, floored at 0)
  inside the domain. From port, after that sample, no turn to port (17(c)).

A collision with the target fails its rule with the reason ``collision`` (and makes an
encounter even where no risk was predicted beforehand).

The package: ``records`` (tracks in, encounters and judgements out), ``hulls`` (distances
between hull outlines, CPA/TCPA), ``judge`` (the rules applied, and the aggregate).
"""

from .hulls import cpa_tcpa, hull_distance
from .judge import aggregate, judge
from .records import RULE_ORDER, RULES, Encounter, Judgement, Tracks

__all__ = ["RULES", "RULE_ORDER", "Encounter", "Judgement", "Tracks", "aggregate",
           "cpa_tcpa", "hull_distance", "judge"]
