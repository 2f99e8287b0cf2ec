"""Author cases/imazu/: the 22 encounter situations of Imazu (1987), scaled to harbour ships.

The situations are the targets' courses relative to the own ship's, as tabulated by Sawada et
al. (2021, J. Mar. Sci. Technol.) and implemented in TUD-RL; there every target meets the own
ship at one point (CPA 0) at one time, the overtaken targets at a lower speed. (In that table
situation 8 repeats situation 5's courses; it is kept so the numbering is the standard one.)

The project's placement, on open sea (cases/open_sea.geojson): the own ship is the
`autonomous_ship` (72.4 m) at its 6 kn service speed, heading north; every target is the same
ship type, stand-on (`avoid = false`) and passing through the others
(`collide_with_targets = false`), meeting the own ship after 10 minutes, so a head-on target
starts 2 nm away. Overtaken targets sail at half the own ship's speed (TUD-RL: about 0.4).
The own ship's goal lies 1.5 km past the meeting point. Regenerate with this script.
"""

from pathlib import Path

SLOW = 0.5
TCPA = 600.0
SPEED = 3.09  # the autonomous_ship's service speed [m/s]
# situation -> the targets' relative courses [deg]; "s": an overtaken, slower target
SITUATIONS = {
    1: [180], 2: [270], 3: ["s0"], 4: [45],
    5: [180, 270], 6: [350, 315], 7: ["s0", 315], 8: [180, 270], 9: [330, 270],
    10: [270, 15], 11: [90, 330],
    12: [180, 315, 350], 13: [180, 10, 45], 14: [350, 315, 270], 15: ["s0", 315, 270],
    16: [45, 90, 270], 17: ["s0", 10, 315], 18: [225, 345, 330], 19: [15, 345, 225],
    20: ["s0", 345, 270], 21: [345, 15, 270], 22: ["s0", 315, 270],
}


def case_text(number: int, courses: list) -> str:
    start = -SPEED * TCPA
    lines = [f"# Imazu situation {number} (tools/make_imazu.py writes this file)",
             f'name = "imazu_{number:02d}"',
             f'description = "Imazu situation {number}: {len(courses)} target(s), all meeting '
             'the own ship at one point"',
             'map = "open_sea.geojson"', "", "[own]", 'preset = "autonomous_ship"',
             f"start = [{start:.1f}, 0.0, 0.0]", f"speed = {SPEED}", "goal = [1500.0, 0.0]"]
    for k, c in enumerate(courses):
        slow = isinstance(c, str)
        lines += ["", "[[targets]]", f'name = "target_{k + 1}"', 'vessel = "autonomous_ship"',
                  f"course = {float(c[1:] if slow else c):.1f}",
                  f"speed_ratio = {SLOW if slow else 1.0}", "cpa = 0.0", f"tcpa = {TCPA}",
                  "avoid = false", "collide_with_targets = false"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    root = Path(__file__).resolve().parent.parent / "cases"
    for number, courses in SITUATIONS.items():
        (root / "imazu" / f"imazu_{number:02d}.toml").write_text(case_text(number, courses))
    print(root / "imazu")
