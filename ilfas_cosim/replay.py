"""``ilfas-cosim replay FILE``: what an episode recording holds, drawn, and re-simulated.

``verify`` rebuilds the episode from the recording alone (its config, case file, map and
vessel presets are attachments; the FMUs are checked against the recorded hashes), replays
the logged Sailing actions in one process and compares every recorded ship state bit for bit.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .cache import file_hash
from .colreg import Tracks, judge
from .config import (
    BusConfig,
    ColregConfig,
    Config,
    EnvironmentConfig,
    RecordingConfig,
    RewardsConfig,
    SensorsConfig,
    SimulationConfig,
    WorldConfig,
)
from .cosim.encounters import contact_words
from .errors import CosimError
from .recording.reader import Episode

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

    from .cosim.world import Harbour

_SECTIONS = {"simulation": SimulationConfig, "environment": EnvironmentConfig,
             "world": WorldConfig, "sensors": SensorsConfig, "rewards": RewardsConfig,
             "bus": BusConfig, "recording": RecordingConfig, "colreg": ColregConfig}


def describe(ep: Episode) -> str:
    info, s = ep.info, ep.summary
    st = ep.states()
    lines = [f"{ep.path}", f"  case {info['case']}, episode {info['episode']}, seed "
             f"{info['seed']}, run {info['run_id']}",
             f"  outcome {s.get('outcome', 'unknown (the recording stopped early)')}"
             f"{contact_words(s.get('contact'))}, {ep.steps} steps, "
             f"{float(ep.per_ship['state'][ep.ships[0]]['time'][-1]):.0f} s "
             f"simulated" + ("" if ep.complete else "  [incomplete: no end record; every "
                                                     "step written before it is here]")]
    outcomes = s.get("outcomes", {})
    orders = ep.orders()
    for k, sid in enumerate(ep.ships):
        others = [j for j in range(len(ep.ships)) if j != k]
        d = (np.hypot(st[:, others, 0] - st[:, k:k + 1, 0],
                      st[:, others, 1] - st[:, k:k + 1, 1]).min() if others else math.inf)
        outcome = outcomes.get(sid, "-")  # None: still under way when the own ship ended
        lines.append(f"  {sid:22s} {outcome or 'under way':10s} min distance "
                     f"{d:7.0f} m  actions {orders[k, 0]} speed / {orders[k, 1]} steering")
    lines.append(f"  topics: {len(ep.topics)}, messages: {sum(ep.topics.values())}; "
                 f"attachments: {', '.join(ep.attachments)}")
    return "\n".join(lines)


def _config(ep: Episode, folder: Path) -> Config:
    raw = json.loads(ep.attachments["config.json"])
    parts = {}
    for name, cls in _SECTIONS.items():
        values = dict(raw.get(name, {}))
        for f in fields(cls):
            if isinstance(f.default, Path) and f.name in values:
                values[f.name] = Path(values[f.name])
        parts[name] = cls(**values)
    map_path = folder / "harbour.geojson"
    map_path.write_bytes(ep.attachments["harbour.geojson"])
    parts["world"] = WorldConfig(map=map_path)
    return Config(**parts, source=None)


def verify(ep: Episode) -> tuple[bool, str]:
    """Re-simulate ``ep``; (all states equal bit for bit, a one-line report)."""
    from importlib import resources

    from .cases.files import load_case_file
    from .cosim.world import load_harbour
    from .envs.traffic import CaseTraffic
    from .rl.control_layer import control_layer

    if not ep.complete and ep.steps == 0:
        return False, "nothing to verify: the recording holds no step"
    vessels = resources.files("ilfas_cosim").joinpath("data/vessels.toml").read_bytes()
    if vessels != ep.attachments.get("vessels.toml"):
        return False, ("cannot verify: the vessel presets changed since the recording "
                       "(ilfas_cosim/data/vessels.toml)")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        config = _config(ep, folder)
        # every file the episode ran on: the FMUs, and the learned Control if one drove it
        control = ep.info.get("control", {"kind": "pid"})
        learned = control.get("path") if control.get("kind") == "learned" else None
        needed = [(f"{role} FMU", h["file"], h["sha256"])
                  for role, h in json.loads(ep.attachments["fmu_hashes.json"]).items()]
        if learned:
            needed.append(("Control checkpoint", learned, control["sha256"]))
        for what, file, sha256 in needed:
            p = Path(file)
            if not p.is_file():
                return False, f"cannot verify: the {what} {p} is not there any more"
            if file_hash(p) != sha256:
                return False, (f"cannot verify: the {what} {p} changed since the recording "
                               "(its sha256 differs)")
        case_path = folder / f"{ep.info['case']}.toml"
        case_path.write_bytes(ep.attachments["case.toml"])
        named = _case_map_name(ep)
        if named:  # the case file's own map, as recorded, where the case file looks first
            (folder / named).parent.mkdir(parents=True, exist_ok=True)
            (folder / named).write_bytes(ep.attachments["harbour.geojson"])
        harbour = load_harbour(config.world.map)
        traffic = CaseTraffic(load_case_file(case_path, harbour), config,
                              control=control_layer(learned, config))
        try:
            sim = traffic.sim
            if sim.ids != ep.ships:
                return False, f"ships differ: recorded {ep.ships}, re-simulated {sim.ids}"
            traffic.reset(int(ep.info["seed"]))
            states, actions = ep.states(), ep.actions()
            if not np.array_equal(sim.execution.states, states[0]):
                return False, "the initial states differ"
            for k in range(1, ep.steps + 1):
                sim.step(actions[k])
                if not np.array_equal(sim.execution.states, states[k]):
                    diff = np.abs(sim.execution.states - states[k]).max()
                    return False, (f"state differs at step {k} of {ep.steps} (largest "
                                   f"difference {diff:.3g})")
        finally:
            sim.close()
    return True, f"verified: all {ep.steps} steps of {len(ep.ships)} ships equal bit for bit"


def recorded_tracks(ep: Episode) -> dict[str, np.ndarray]:
    """For an episode of a case imported from AIS (``cases from-ais``), each neighbour's
    recorded track as the case gave it (start and waypoints); {} for any other case."""
    from .tomlcompat import tomllib

    text = ep.attachments.get("case.toml", b"").decode(errors="replace")
    if "Written by 'ilfas-cosim cases from-ais'" not in text:
        return {}
    out = {}
    try:
        cases = tomllib.loads(text).get("cases", [])
    except tomllib.TOMLDecodeError:
        return {}
    for case in cases:
        pts = [case["start"][:2]] + [ev["waypoint"] for ev in case.get("events", [])
                                     if isinstance(ev.get("waypoint"), list)]
        out[f"{case['name']}_1"] = np.array(pts, float)
    return out


def render(ep: Episode, out: Path, max_frames: int = 100) -> Path:
    """Top-down animation (.gif, .mp4) or the whole track in one picture (.png)."""
    from matplotlib.patches import Polygon

    from .cosim.geometry import hull_outlines
    from .cosim.world import load_harbour
    from .render import _pyplot, draw_harbour

    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4", ".png"):
        raise CosimError(f"--render {out}: use a .gif, .mp4 or .png file name")
    if not out.parent.is_dir():
        raise CosimError(f"--render {out}: folder {out.parent} does not exist")
    ffmpeg = _ffmpeg() if suffix == ".mp4" else None
    if suffix == ".mp4" and ffmpeg is None:
        raise CosimError(f"--render {out}: writing mp4 needs ffmpeg on the PATH (or pip "
                         "install imageio-ffmpeg); or render a .gif")
    plt = _pyplot()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "harbour.geojson"
        path.write_bytes(ep.attachments["harbour.geojson"])
        harbour = load_harbour(path)
    states = ep.states()
    vessels = _vessels(ep)
    length = np.array([vessels[sid][0] for sid in ep.ships])
    beam = np.array([vessels[sid][1] for sid in ep.ships])
    times = ep.per_ship["state"][ep.ships[0]]["time"]
    fig, ax = plt.subplots(figsize=(6, 6), dpi=72)
    draw_harbour(ax, harbour)
    colours = ["#1a5fb4"] + ["#333333"] * (len(ep.ships) - 1)
    # animated: left out of the background, drawn over it frame by frame
    trails = [ax.plot([], [], "-", lw=0.8, color=c, zorder=2, animated=True)[0]
              for c in colours]
    hulls = [ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, color=c, zorder=3,
                                  animated=True)) for c in colours]
    title = ax.set_title("", animated=True)

    def draw(i: int) -> list:
        st = states[i]
        outl = hull_outlines(st[:, 0], st[:, 1], st[:, 2], length * 3, beam * 3)
        for k in range(len(ep.ships)):
            trails[k].set_data(states[:i + 1, k, 1], states[:i + 1, k, 0])
            hulls[k].set_xy(outl[k, :, :2][:, ::-1])
        title.set_text(f"{ep.info['case']} episode {ep.info['episode']}: t = {times[i]:.0f} s")
        return [*trails, *hulls, title]

    try:
        if suffix == ".png":  # the whole episode: tracks and how its encounters went
            from .render import encounter_picture

            tracks = tracks_of(ep, harbour, length, beam)
            encounter_picture(harbour, tracks, judge(tracks, _colreg_config(ep)), out,
                              f"{ep.info['case']} episode {ep.info['episode']}: "
                              f"{ep.summary.get('outcome', 'unfinished')}",
                              recorded_tracks(ep))
            return out
        frames = np.unique(np.linspace(0, len(states) - 1, min(max_frames, len(states)))
                           .astype(int))
        pictures = _frames(fig, draw, frames)
        if suffix == ".gif":
            _write_gif(pictures, out, fps=10)
        else:
            _write_mp4(pictures, out, fps=10, ffmpeg=ffmpeg)
    finally:
        plt.close(fig)
    return out


def _frames(fig: Figure, draw: Callable[[int], list[Artist]],
            frames: np.ndarray) -> list[np.ndarray]:
    """RGB pictures of ``draw(i)`` for each frame, blitted over one drawing of the harbour.

    Redrawing the whole figure per frame (as matplotlib's animation writers do) cost 0.4 s
    a frame, nine tenths of it tick labels and harbour patches that never change.
    """
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    pictures = []
    for i in frames:
        canvas.restore_region(background)
        for artist in draw(int(i)):
            fig.draw_artist(artist)
        pictures.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    return pictures


def _write_gif(pictures: list[np.ndarray], out: Path, fps: int) -> None:
    """One palette for every frame (the last holds every trail): quantising each frame on
    its own was the writer's slowest step and made the colours flicker."""
    from PIL import Image

    palette = Image.fromarray(pictures[-1]).quantize(colors=64)
    images = [Image.fromarray(p).quantize(palette=palette, dither=Image.Dither.NONE)
              for p in pictures]
    images[0].save(out, save_all=True, append_images=images[1:], duration=1000 // fps, loop=0)


def _ffmpeg() -> str | None:
    """matplotlib's ffmpeg (on the PATH unless configured), else imageio-ffmpeg's binary."""
    import shutil

    import matplotlib

    found = shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])
    if found is None:
        try:
            import imageio_ffmpeg
        except ImportError:
            return None
        found = imageio_ffmpeg.get_ffmpeg_exe()
    return found


def _write_mp4(pictures: list[np.ndarray], out: Path, fps: int, ffmpeg: str) -> None:
    import subprocess

    h, w, _ = pictures[0].shape
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-pix_fmt", "yuv420p",
           "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", str(out)]
    done = subprocess.run(cmd, input=b"".join(p.tobytes() for p in pictures),
                          capture_output=True)
    if done.returncode != 0:
        last = (done.stderr.decode(errors="replace").strip().splitlines() or ["no message"])[-1]
        raise CosimError(f"--render {out}: ffmpeg failed: {last}")


def tracks_of(ep: Episode, harbour: Harbour, length: np.ndarray, beam: np.ndarray) -> Tracks:
    """A recorded episode's tracks, as ``eval`` keeps them for the COLREG judge: velocity
    over ground from the positions (a tide's set included), a ship sailing until the row it
    ended in."""
    from .colreg import Tracks

    states = ep.states()
    times = np.asarray(ep.per_ship["state"][ep.ships[0]]["time"], float)
    velocity = (np.gradient(states[:, :, :2], times, axis=0) if len(times) > 1
                else np.zeros_like(states[:, :, :2]))
    active = np.stack([ep.per_ship["reward"][s]["active"].astype(bool) for s in ep.ships], 1)
    active = np.concatenate([np.ones((1, len(ep.ships)), bool), active[:-1]], 0)
    lanes = [a for a in harbour.areas if a.kind == "channel_lane"]
    n, e = states[:, 0, 0], states[:, 0, 1]
    in_channel = np.zeros(len(times), bool)
    for lane in lanes:
        in_channel |= lane.contains(n, e)
    contact = ep.summary.get("contact") or {}
    return Tracks(ids=tuple(ep.ships), time=times, pose=states[:, :, :3].copy(),
                  velocity=velocity, length=length, beam=beam, active=active,
                  in_channel=in_channel, collided_with=contact.get("with"))


def _case_map_name(ep: Episode) -> str | None:
    """The relative ``map`` a recorded case file names, if any."""
    from .tomlcompat import tomllib

    try:
        named = tomllib.loads(ep.attachments["case.toml"].decode()).get("map")
    except (ValueError, UnicodeDecodeError):
        return None
    return named if isinstance(named, str) and not Path(named).is_absolute() else None


def _colreg_config(ep: Episode) -> ColregConfig:
    """The thresholds the recording's run was configured with (defaults if it predates
    them)."""
    try:
        recorded = json.loads(ep.attachments.get("config.json", b"{}")).get("colreg", {})
    except (ValueError, AttributeError):
        recorded = {}
    known = {f.name for f in fields(ColregConfig)}
    return ColregConfig(**{k: float(v) for k, v in (recorded or {}).items() if k in known
                           and isinstance(v, (int, float))})


def _vessels(ep: Episode) -> dict[str, tuple[float, float]]:
    """(length, beam) per ship, from the recorded case file and presets."""
    from .tomlcompat import tomllib

    presets = tomllib.loads(ep.attachments["vessels.toml"].decode())
    case = tomllib.loads(ep.attachments["case.toml"].decode())
    own = case.get("own", {}).get("preset", "autonomous_ship")
    out = {"own": own}
    for c in case.get("cases", []):
        for j in range(c.get("ships", 1)):
            out[f"{c['name']}_{j + 1}"] = c["vessel"]
    for t in case.get("targets", []):
        out[t["name"]] = t.get("vessel", "autonomous_ship")
    return {sid: (float(presets[out.get(sid, own)]["parameters"]["L"]),
                  float(presets[out.get(sid, own)]["parameters"]["B"])) for sid in ep.ships}
