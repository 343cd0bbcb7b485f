"""``mixture study list | show | run | report | archive``: the paper's comparisons as resumable grids on
Ray."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="run the paper's comparisons (Fig. 6-9) or your own study as a "
                       "resumable grid on Ray, and report them with IQMs, CIs and claim verdicts")
    ss = p.add_subparsers(dest="study_command", metavar="SUBCOMMAND")

    ls = ss.add_parser("list", help="the registered studies")
    ls.set_defaults(func=cmd_list)

    sh = ss.add_parser("show", help="a study's grid and each run's configuration")
    sh.add_argument("study", metavar="NAME|FILE")
    _selection(sh)
    sh.add_argument("--out", default=None, help="also say which runs are done / to resume / new in DIR")
    sh.set_defaults(func=cmd_show)

    r = ss.add_parser("run", help="train every run of a study on Ray (skips done runs, resumes "
                      "interrupted ones)")
    r.add_argument("study", metavar="NAME|FILE", help="a registered study (mixture study list) or a .toml / "
                   ".json study file")
    r.add_argument("--out", required=True, help="the study directory (several studies may share one: arms of "
                   "the same name are the same runs)")
    _selection(r)
    r.add_argument("--parallel", type=int, default=None, help="tasks at once (default: cores / threads; with "
                   "--address: what the cluster schedules)")
    r.add_argument("--address", default=None, help="an existing Ray cluster (default: a local Ray instance "
                   "sized to this machine)")
    r.add_argument("--archive", default=None, metavar="DEST", help="keep finished runs' records (no "
                   "checkpoints) in DEST: copied into --out first, and each finished task's copied there "
                   "(mixture study archive)")
    r.set_defaults(func=cmd_run)

    rep = ss.add_parser("report", help="figures, a table of final IQMs [95%% CI] and the claims' verdicts")
    rep.add_argument("dir", metavar="DIR", help="a study directory of `mixture study run`")
    rep.add_argument("--out", default=None, help="where to write report.md, the PNGs and CSVs (default "
                     "DIR/report)")
    rep.add_argument("--study", nargs="+", default=None, metavar="NAME|FILE",
                     help="report these studies (default: those run in DIR, as they were run)")
    _selection(rep)
    rep.add_argument("--no-plots", action="store_true")
    rep.set_defaults(func=cmd_report)

    ar = ss.add_parser("archive", help="copy the small records of a study's finished runs (no checkpoints) "
                       "to another directory: one under git, or back into a fresh study directory")
    ar.add_argument("dir", metavar="DIR", help="a study directory of `mixture study run`")
    ar.add_argument("--to", required=True, metavar="DEST", help="where the records go (created if missing)")
    ar.set_defaults(func=cmd_archive)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _selection(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default: the study's)")
    p.add_argument("--presets", nargs="+", default=None, help="only these of the study's presets")
    p.add_argument("--arms", nargs="+", default=None, help="only these of the study's arms")
    p.add_argument("--profile", choices=["paper", "fast"], default=None, help="override the study's profile "
                   "(fast: mixture train --fast)")
    p.add_argument("--frames", type=int, default=None, help="override the study's budget (env frames "
                   "per run)")


def _study(args):
    from mixture.studies import get_study, select

    return select(get_study(args.study), seeds=args.seeds, presets=args.presets, arms=args.arms,
                  profile=args.profile, frames=args.frames)


def cmd_list(args) -> int:
    from mixture.studies import STUDIES

    for name, s in STUDIES.items():
        grid = f"{len(s.presets)} presets x {len(s.arms)} arms x {len(s.seeds)} seeds"
        print(f"{name:12s} {grid}  {s.description}")
    return 0


def cmd_show(args) -> int:
    from mixture.studies.runner import identity, plan, total_iterations, trial_config, trial_profile

    study = _study(args)
    print(f"{study.name}: {study.description}")
    per = "".join(f", {v} on {p}" for p, v in study.profiles.items())
    print(f"  profile {study.profile}{per}, seeds {list(study.seeds)}, group {study.group}, "
          f"threads {study.threads}")
    for preset in study.presets:
        for arm in study.arms:
            cfg = trial_config(study, preset, arm, study.seeds[0], Path("."))
            keys = ("lr", "bc", "bc_coef", "discriminator", "comm", "mim_coef", "width", "num_envs",
                    "segments_per_minibatch", "ppo_epochs")
            ident = identity(cfg)
            print(f"  {preset:10s} {arm.name:22s} {trial_profile(study, preset, arm):5s} "
                  f"{total_iterations(cfg)} it x {cfg.frames_per_batch} frames; "
                  + " ".join(f"{k}={ident[k]}" for k in keys))
    for c in study.claims:
        print(f"  claim {c.kind} ({c.arm}): {c.text}")
    if args.out:
        from mixture.studies.runner import task_hours

        p = plan(study, args.out)
        print(f"in {args.out}: {len(p.done)} of {p.runs_total} runs done; tasks:")
        known, unknown = 0.0, 0
        for t in p.trials:
            h = task_hours(p, t)
            known += h or 0.0
            unknown += h is None
            est = f", ~{h:.1f} h (from finished runs of this arm and difficulty)" if h is not None else ""
            print(f"  {t.name} ({'resume' if t.resume else 'new'}{', group' if t.group else ''}{est})")
        if p.trials:
            print(f"estimated compute left: {known:.1f} task-hours for {len(p.trials) - unknown} tasks"
                  + (f"; {unknown} tasks without a finished run of their arm and difficulty to go by"
                     if unknown else ""))
    return 0


def cmd_run(args) -> int:
    from mixture.studies import run_study

    try:
        result = run_study(_study(args), args.out, parallel=args.parallel, address=args.address,
                           archive=args.archive)
    except KeyboardInterrupt as err:  # Ctrl-C or SIGTERM: Ray is shut down, the checkpoints are on disk
        print(f"interrupted ({str(err) or 'Ctrl-C'}): Ray was shut down; run the same command again to "
              f"resume from the checkpoints in {args.out}", file=sys.stderr)
        return 130
    n_fail = len(result["failed"])
    print(f"finished: {len(result['done'])} tasks done, {n_fail} failed, {result['skipped']} runs were "
          f"already done; report: mixture study report {args.out}")
    for r in result["failed"]:
        print(f"  FAILED {r['trial']}: {r['error']} (log: {r['log']})")
    return 1 if n_fail else 0


def cmd_archive(args) -> int:
    from mixture.studies.archive import archive

    result = archive(args.dir, args.to)
    print(f"archived {len(result['runs'])} finished runs ({result['files']} files) from {args.dir} to "
          f"{args.to}"
          + (f"; left {len(result['unfinished'])} unfinished runs (they cannot resume without their "
             f"checkpoints)" if result["unfinished"] else ""))
    return 0


def _select_recorded(args) -> list:
    """The studies recorded in ``args.dir``, each restricted to the selected presets / arms it has (a study
    with none of them is left out) and seeds, profile, budget; refuses a selection no study has."""
    from pathlib import Path

    from mixture.errors import InputError
    from mixture.studies import select
    from mixture.studies.report import load_recorded

    recorded = load_recorded(Path(args.dir))
    for flag, wanted, has in (("--presets", args.presets, lambda st: st.presets),
                              ("--arms", args.arms, lambda st: [a.name for a in st.arms])):
        known = {x for st in recorded for x in has(st)}
        unknown = [x for x in wanted or () if x not in known]
        if unknown:
            raise InputError(f"{flag}: no study recorded in {args.dir} has {unknown[0]!r}; they have "
                             f"{', '.join(sorted(known))}")
    studies = []
    for st in recorded:
        presets = [p for p in st.presets if p in args.presets] if args.presets else None
        arms = [a.name for a in st.arms if a.name in args.arms] if args.arms else None
        if presets == [] or arms == []:
            continue
        studies.append(select(st, seeds=args.seeds, presets=presets, arms=arms, profile=args.profile,
                              frames=args.frames))
    if not studies:
        raise InputError(f"no study recorded in {args.dir} has both the --presets and the --arms selected")
    return studies


def cmd_report(args) -> int:
    from mixture.studies import get_study, select
    from mixture.studies.report import report

    studies = None
    if args.study:
        studies = [select(get_study(s), seeds=args.seeds, presets=args.presets, arms=args.arms,
                          profile=args.profile, frames=args.frames) for s in args.study]
    elif args.seeds or args.presets or args.arms or args.profile or args.frames is not None:
        studies = _select_recorded(args)
    result = report(args.dir, args.out, studies, plots=not args.no_plots)
    for c in result["claims"]:
        print(json.dumps({k: c[k] for k in ("study", "preset", "claim", "verdict")}))
    print("wrote " + ", ".join(result["files"]))
    return 0
