"""``mixture play`` (the FireCommander game), ``mixture replay`` and ``mixture convert-recordings``."""

from __future__ import annotations

import argparse
import sys

from mixture.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="play the FireCommander game of the user study and record the "
                                    "demonstration (needs the 'ui' extra: pygame)")
    p.add_argument("--participant", required=True, help="participant id (written to the recording)")
    p.add_argument("--level", required=True, choices=["practice", "easy", "moderate", "hard"])
    p.add_argument("--mode", required=True, choices=["nocomm", "withcomm"],
                   help="nocomm: environment actions only; withcomm: a message before every move")
    p.add_argument("--out", required=True, help="directory of the recordings (one .jsonl per game)")
    p.add_argument("--seed", type=int, default=None, help="env seed (default: random, recorded)")
    p.add_argument("--spread-period", type=float, default=None,
                   help="seconds between fire spreads (default: the level's; also sets the score's rate)")
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--autopilot", action="store_true",
                   help="a synthetic participant plays (mixture.human.autopilot.FairPlayer: it sees only "
                        "what the screen shows), in real time, one key every --key-interval seconds")
    p.add_argument("--key-interval", type=float, default=0.6, help="--autopilot: seconds per key (0.6)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="--autopilot: probability that a key press is a random key (0)")
    p.add_argument("--player-seed", type=int, default=0, help="--autopilot: the player's own seed (0)")
    p.set_defaults(func=cmd_play)

    s = sub.add_parser("simulate", help="synthetic participants: play games with the fair autopilot on a "
                                        "simulated clock (no window) and write ordinary recordings")
    s.add_argument("--level", required=True, choices=["practice", "easy", "moderate", "hard"])
    s.add_argument("--mode", required=True, choices=["nocomm", "withcomm"])
    s.add_argument("--out", required=True, help="directory of the recordings (one .jsonl per game)")
    s.add_argument("--participants", type=int, default=1, help="games to play, one per synthetic participant")
    s.add_argument("--prefix", default="sim", help="participant ids: PREFIX01, PREFIX02, ...")
    s.add_argument("--key-interval", type=float, default=0.6, help="seconds per key press (0.6)")
    s.add_argument("--noise", type=float, default=0.0, help="probability that a key press is a random key")
    s.add_argument("--seed", type=int, default=0,
                   help="participant i plays env seed SEED+i with player seed SEED+i (0)")
    s.add_argument("--spread-period", type=float, default=None,
                   help="seconds between fire spreads (default: the level's for --mode)")
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser("replay", help="show a recorded game step by step")
    r.add_argument("file", help="a recording (.jsonl) written by `mixture play`")
    r.add_argument("--ascii", action="store_true", help="print every frame as text instead of a window")
    r.add_argument("--png", metavar="DIR", default=None,
                   help="write every frame as a PNG into DIR (headless)")
    r.add_argument("--delay", type=float, default=None, help="advance automatically every DELAY seconds")
    r.add_argument("--truth", action="store_true", help="also draw the fires nobody has found")
    r.add_argument("--no-verify", action="store_true",
                   help="do not replay the recording through the env first")
    r.set_defaults(func=cmd_replay)

    c = sub.add_parser("convert-recordings",
                       help="turn game recordings into a demonstration dataset (the `mixture demos` format)")
    c.add_argument("paths", nargs="+", help="recordings or directories of recordings")
    c.add_argument("--out", required=True, help="dataset directory to write")
    c.add_argument("--level", choices=["practice", "easy", "moderate", "hard"], default=None,
                   help="keep the games of this level (required when the recordings mix levels)")
    c.add_argument("--mode", choices=["nocomm", "withcomm"], default=None,
                   help="keep the games of this condition")
    c.add_argument("--no-messages", action="store_true", help="actions only, even for withcomm games")
    c.add_argument("--include-practice", action="store_true", help="also practice rounds of the level's map")
    c.add_argument("--include-incomplete", action="store_true",
                   help="also games that were quit or killed (their complete rounds)")
    c.add_argument("--wins-only", action="store_true", help="only games that were won")
    c.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    c.add_argument("--strict", action="store_true",
                   help="stop at the first unusable recording (unreadable or inconsistent) instead of "
                        "skipping and reporting it")
    c.set_defaults(func=cmd_convert)


def cmd_play(args) -> int:
    from mixture.human.game import FireCommanderGame, run

    if args.fps < 1:
        raise InputError(f"--fps must be a positive integer (frames a second); got {args.fps}")
    script, info = None, None
    if args.autopilot:
        from mixture.human.autopilot import FairPlayer

        player = FairPlayer(args.noise, args.player_seed)
        info = {"kind": "autopilot", "policy": "fair", "key_interval_s": args.key_interval,
                "noise": args.noise, "seed": args.player_seed, "clock": "real time"}
    game = FireCommanderGame(args.level, args.mode, seed=args.seed, participant=args.participant,
                             out_dir=args.out, spread_period_s=args.spread_period, player=info)
    if args.autopilot:
        from mixture.human.autopilot import AutopilotKeys

        script = AutopilotKeys(game, player, args.key_interval)
    try:
        run(game, fps=args.fps, script=script)
    except ImportError as err:  # pygame missing: one clear line
        print(f"mixture play: error: {err}", file=sys.stderr)
        return 2
    if game.path is not None:
        print(f"recorded {game.path}")
    if game.outcome is not None:
        from mixture.human.score import format_score

        print(f"outcome={game.outcome} final_score={format_score(game.final_score, 2)} turns={game.turn} "
              f"rounds={game.rounds_played} time={game.elapsed():.1f}s")
    return 0


def cmd_simulate(args) -> int:
    from mixture.human.autopilot import participant_ids, simulate
    from mixture.human.score import format_score

    if args.participants < 1:
        raise InputError(f"--participants must be a positive integer; got {args.participants}")
    wins = 0
    for i, pid in enumerate(participant_ids(args.participants, args.prefix)):
        game = simulate(args.level, args.mode, key_interval_s=args.key_interval, noise=args.noise,
                        seed=args.seed + i, player_seed=args.seed + i, participant=pid, out_dir=args.out,
                        spread_period_s=args.spread_period)
        wins += game.outcome == "win"
        print(f"{game.path}: outcome={game.outcome} final_score={format_score(game.final_score, 2)} "
              f"rounds={game.rounds_played} time={game.elapsed():.1f}s")
    print(f"{args.participants} games, {wins} won ({args.level} {args.mode}, {args.key_interval:g} s per "
          f"key, noise {args.noise:g})")
    return 0


def cmd_replay(args) -> int:
    from mixture.human.replay import replay

    if args.ascii and args.png:
        raise InputError("choose one of --ascii and --png")
    mode = "ascii" if args.ascii else "png" if args.png else "window"
    try:
        n = replay(args.file, verify=not args.no_verify, mode=mode, delay=args.delay, frames_dir=args.png,
                   reveal_all=args.truth)
    except ImportError as err:
        print(f"mixture replay: error: {err} (or use --ascii)", file=sys.stderr)
        return 2
    if mode == "png":
        print(f"wrote {n} frames to {args.png}")
    return 0


def cmd_convert(args) -> int:
    from pathlib import Path

    from mixture.data.demos import check_demo_target
    from mixture.human.convert import convert_recordings

    if Path(args.out).exists() and not args.overwrite:
        raise InputError(f"{args.out} exists; pass --overwrite to replace it")
    check_demo_target(args.out, overwrite=args.overwrite)  # before the replays, not after
    td, meta = convert_recordings(args.paths, args.out, level=args.level, condition=args.mode,
                                  comm=False if args.no_messages else None,
                                  include_practice=args.include_practice,
                                  include_incomplete=args.include_incomplete, wins_only=args.wins_only,
                                  overwrite=args.overwrite, strict=args.strict)
    recs = meta["human"]["recordings"]
    wins = sum(r["outcome"] == "win" for r in recs)
    print(f"wrote {args.out}: preset {meta['preset']}, {len(recs)} games ({wins} won), {td.shape[0]} "
          f"transitions, messages {'yes' if meta['comm_size'] else 'no'}")
    for s in meta["human"]["skipped"]:
        print(f"skipped {s['file']}: {s['why']}")
    return 0
