"""``ilfas-cosim experiment paper``: the paper's section 4, run on this platform.

| section | the paper's question | what runs here |
| --- | --- | --- |
| 4.1 | baseline path finding: a route, no traffic | route-stage steps; ``route_only`` |
| 4.2 | ILFAS curriculum vs Random traffic | ``train`` per arm and seed until 100/100 exams |
| 4.3 | Simple Traffic 1: inward ships on the right path | ``eval`` on ``inward_2`` |
| 4.4 | Simple Traffic 2: outward column, a gap, no extra training | ``eval`` on ``outward_4`` |
| 4.5 | Complex Traffic: inward and outward, eight ships | ``eval`` on ``complex_8`` |

Section 4.2's finish line is 100 arrivals in 100 exams among traffic: ILFAS's stage
``dynamic_obstacles`` (inward ships), Random's ``random_4``. It reports env steps, wall
time and the learning curves (return, episode length, critic V(s)).

The ILFAS curriculum then goes on from global to local stages, as the paper's does: a
second run folder starts from 4.2's weights at ``pass_in_waterway`` (trained on ``column_3v``
and ``crossing_6``; ``stand_by_at_dock`` is skipped, its case only replayed) with its own
step cap. Both ILFAS ships are evaluated: after the global stages and after the local one;
the targets are judged on the latter, the curriculum's product. The local stage also
keeps its weights every ``local_keep`` env steps, and the unseen-traffic sections (4.4,
4.5) sail each of them too: one run's last weights can make 43% where those 250 k steps
earlier made 5%, and the table should say how much the figure swings.
``outward_4`` and ``complex_8`` are in no stage of ``ilfas``, so 4.4 and 4.5 test traffic
the ship has not trained on (the paper's "no extra training").

Section 4.2's target is a ratio, Random's steps over ILFAS's, of ten or more. So each seed's
ILFAS run trains first, and the same seed's Random run may then spend ``random_factor``
(10) times the steps ILFAS took to pass, never fewer than ``steps``: a Random run that has
not passed by then shows the tenfold as a bound, one that passes gives the exact ratio. Its
learning rate anneals over that longer cap (kinder to Random than a short schedule would
be); ``curves.png`` shows those runs, not the local ones.
Evaluations sail greedily on held-out seeds (10000 on) with the PID autopilot, and report
success, collisions, speed and steering control actions, lane compliance, recreation-zone
time and minimum distance; figures are means over the training seeds with their spread.

The package: ``design`` (sections, arms, budgets, the paper's figures and the targets),
``training`` (the runs and evaluations, and ``run_paper``), ``tables`` (figures from them).
Everything lands in ``out`` and an interrupted experiment resumes where it stopped:
``<curriculum>-seed<k>/`` and ``ilfas-seed<k>-local/`` are ordinary ``train`` run folders
(resumed, or skipped once done), ``eval/*.json`` the evaluations (kept while the weights'
SHA-256 and the episode count match), then ``paper.json`` (every figure), ``tables.md``
and ``curves.png``.
"""

from .design import load_budget
from .tables import tables_markdown
from .training import run_paper

__all__ = ["load_budget", "run_paper", "tables_markdown"]
