"""``replay``: summary, ``--verify``, ``--render``, ``--recover`` of a recording."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import CosimError


def _replay(args: argparse.Namespace) -> int:
    from ..recording.reader import read_episode
    from ..replay import describe, render, verify

    if args.recover:
        from ..recording.recover import recover

        cut = recover(Path(args.file), Path(args.recover))
        state = "whole already" if cut.complete else "cut: read to its last complete record"
        print(f"recovered {cut.messages} messages of {args.file} ({state}) -> {args.recover}")
        args.file = args.recover
    ep = read_episode(args.file)
    if not len(ep.states()):
        raise CosimError(f"{args.file} holds no ship state (the recording stopped before "
                         "its first step); nothing to replay")
    print(describe(ep))
    if args.info:
        from ..recording.reader import mcap_info

        print(mcap_info(args.file))
    status = 0
    if args.render:
        out = render(ep, Path(args.render))
        print(f"  {'picture' if out.suffix == '.png' else 'animation'}: {out}")
    if args.verify:
        ok, report = verify(ep)
        print(f"  {report}")
        status = 0 if ok else 1
    return status


def add_replay_parser(sub: argparse._SubParsersAction) -> None:
    rep = sub.add_parser("replay", help="summarise, draw or re-simulate a recorded episode")
    rep.add_argument("file", help="an episode recording (.mcap)")
    rep.add_argument("--render", metavar="OUT", help="draw it: OUT.gif or .mp4 (animation), "
                                                     ".png (the whole track)")
    rep.add_argument("--verify", action="store_true",
                     help="re-simulate from the recording and compare every state bit for bit")
    rep.add_argument("--info", action="store_true",
                     help="also print the file's summary as the mcap CLI's 'mcap info' does")
    rep.add_argument("--recover", metavar="OUT",
                     help="rewrite a cut recording (its writer died, the power went) into a "
                          "valid MCAP at OUT, to its last complete record; the file itself is "
                          "left as it is")
    rep.set_defaults(func=_replay)
