"""The human-data study of the paper, on synthetic participants: per level, N participants in each condition
-> datasets -> MixTURE vs BC+DC vs NC MA-GAIL (per condition's dataset, per seed), steps-to-finish with CIs.

Pipeline (every stage is skipped when its output is already there, and a killed training run resumes from
its last checkpoint, so rerunning the same command continues the study):

1. **recordings** — ``OUT/recordings/<level>_<condition>/``: ``--participants`` games per level and condition
   played by the fair synthetic participant (:func:`mixture.human.autopilot.simulate`: it sees only what the
   screen shows; one key every ``--key-interval`` s, a random key with probability ``--noise``; participant
   ``i`` plays env seed ``--seed + i``; a game killed before its end record is set aside as
   ``*.jsonl.unfinished`` and played again). With ``--recordings DIR`` the recordings under ``DIR`` (real
   ones, from ``mixture play``) are used instead.
2. **datasets** — ``OUT/datasets/<level>_<condition>``: ``mixture convert-recordings`` of them (withComm
   datasets keep the messages).
3. **training** — ``OUT/runs/<level>_<condition>_<method>_s<seed>``: ``mixture train --demos DATASET
   --algo METHOD`` (the env, messages included, from the dataset's metadata) with the human-study defaults
   of ``mixture.training.config`` unless ``--iterations`` (PPO methods) / ``--bc-epochs`` (bc-dc) /
   ``--width`` / ... reduce them.
4. **evaluation** — the best checkpoint of every run on ``--eval-episodes`` episodes of the training preset
   (``fc-human-*``: 80-step cap, a failure counts 80); per run mean ± 95 % normal CI over episodes, per
   (level, condition, method) the IQM across seeds with a percentile-bootstrap 95 % CI
   (mixture.training.stats).

Results: ``OUT/results.json`` and ``OUT/results.md`` (a table), written atomically after every method. An
invocation replaces only its own rows: rows of levels, conditions or methods it did not run are kept from
the file, so ``--levels easy`` and ``--levels moderate`` may run one after the other (or side by side) into
one ``OUT`` and the table holds both. Reproduce / continue::

    python benchmarks/human_study.py --out runs/human_study                        # the full study (hours)
    python benchmarks/human_study.py --out runs/human_study_easy --levels easy --seeds 0 --iterations 20
    python benchmarks/human_study.py --out runs/real --recordings recordings/ --participants 0   # real data

Prints a table, the command, and a last JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

METHODS = ("mixture", "bc-dc", "nc-ma-gail")
LEVELS = ("easy", "moderate", "hard")
CONDITIONS = ("nocomm", "withcomm")


def stage_recordings(args, level: str, cond: str, out: Path, log) -> Path:
    """Simulated participants' recordings (or ``--recordings``); returns the folder to convert."""
    from mixture.human.autopilot import participant_ids, simulate

    if args.recordings:
        return Path(args.recordings)
    folder = out / "recordings" / f"{level}_{cond}"
    folder.mkdir(parents=True, exist_ok=True)
    for i, pid in enumerate(participant_ids(args.participants)):
        played = sorted(folder.glob(f"{pid}_*.jsonl"))
        if any(_finished(p) for p in played):
            continue  # played in an earlier run of the study
        for p in played:  # a game killed mid-way (no end record): set aside, and played again from its seed
            p.rename(p.with_name(p.name + ".unfinished"))
        game = simulate(level, cond, key_interval_s=args.key_interval, noise=args.noise, seed=args.seed + i,
                        player_seed=args.seed + i, participant=pid, out_dir=folder)
        log(f"  {level} {cond} {pid}: {game.outcome}, {game.rounds_played} rounds, {game.elapsed():.0f} s")
    return folder


def _finished(path: Path) -> bool:
    """Whether the recording at ``path`` reached its end record (a killed simulation leaves it without)."""
    from mixture.human.recording import RecordingError, read_recording

    try:
        return read_recording(path).complete
    except RecordingError:
        return False


def stage_dataset(args, level: str, cond: str, recordings: Path, out: Path) -> tuple[Path, dict]:
    from mixture.data.demos import META_FILE
    from mixture.human.convert import convert_recordings

    path = out / "datasets" / f"{level}_{cond}"
    if not (path / META_FILE).is_file():
        convert_recordings([recordings], path, level=level, condition=cond)
    meta = json.loads((path / META_FILE).read_text())
    recs = meta["human"]["recordings"]
    info = {"games": len(recs), "wins": sum(r["outcome"] == "win" for r in recs),
            "transitions": meta["num_transitions"], "episode_length_mean": meta["episode_length_mean"],
            "skipped": len(meta["human"]["skipped"])}
    return path, info


def stage_train(args, dataset: Path, method: str, seed: int, run: Path, log) -> dict:
    from mixture.training.config import make_config
    from mixture.training.trainer import Trainer

    summary = run / "summary.json"
    budget = {k: getattr(args, k) for k in ("iterations", "width", "num_envs", "frames_per_batch",
                                            "segments_per_minibatch", "eval_every", "ppo_epochs")}
    if method == "bc-dc":  # its iterations are BC epochs (cheap): --bc-epochs, not --iterations
        budget["iterations"] = args.bc_epochs
    cfg = make_config(_preset_of(dataset), method, seed=seed, demos=str(dataset),
                      threads=args.threads, eval_episodes=args.train_eval_episodes,
                      **{k: v for k, v in budget.items() if v is not None})
    if summary.is_file():
        done = json.loads(summary.read_text())
        if done.get("iterations") == cfg.iterations:
            return done
    t0 = time.perf_counter()
    result = Trainer(cfg, run, log=log).run(resume=True)
    result["wall_s"] = time.perf_counter() - t0
    return result


def _preset_of(dataset: Path) -> str:
    from mixture.data.demos import demo_env

    preset, _ = demo_env(dataset)
    return preset


def stage_eval(args, run: Path) -> dict:
    import torch

    from mixture.training.evaluation import evaluate, make_policy_env
    from mixture.training.trainer import env_overrides, load_run

    cache = run / f"final_eval_{args.eval_episodes}.json"
    if cache.is_file():
        return json.loads(cache.read_text())
    cfg, policy, state = load_run(run, "best")
    torch.manual_seed(12345)
    env = make_policy_env(cfg.env, args.eval_episodes, 12345, [policy.make_tensordict_primer()],
                          **env_overrides(cfg))
    r = evaluate(policy, env)
    half = 1.96 * r["episode_len_std"] / math.sqrt(max(1, r["episodes"] - 1))
    r.update(ci95=[r["episode_len_mean"] - half, r["episode_len_mean"] + half], iteration=state["iteration"],
             frames=state["frames"])
    cache.write_text(json.dumps(r))
    return r


def _order(row: dict) -> tuple:
    return (LEVELS.index(row["level"]), CONDITIONS.index(row["condition"]),
            METHODS.index(row["method"]) if row["method"] in METHODS else len(METHODS), row["method"])


def merge_results(old: dict, new: dict) -> dict:
    """``new`` with the rows of ``old`` (an earlier invocation's ``results.json``) that ``new`` did not
    produce: datasets and runs by name, table rows by (level, condition, method), ordered as the study
    runs them. ``new``'s command and wall time stand; ``commands`` lists every invocation's, oldest first."""
    merged = dict(new)
    earlier = old.get("commands", [old["command"]] if "command" in old else [])
    merged["commands"] = list(dict.fromkeys([*earlier, *new.get("commands", []), new["command"]]))
    for key in ("datasets", "runs"):
        merged[key] = {**old.get(key, {}), **new.get(key, {})}
    mine = {(r["level"], r["condition"], r["method"]) for r in new.get("table", [])}
    kept = [r for r in old.get("table", []) if (r["level"], r["condition"], r["method"]) not in mine]
    merged["table"] = sorted(kept + list(new.get("table", [])), key=_order)
    return merged


def write_results(out: Path, results: dict) -> dict:
    """Merge ``results`` into ``OUT/results.json`` (an unreadable file is replaced) and write it atomically;
    returns what was written."""
    from mixture.training.checkpoint import atomic_write_text

    path = out / "results.json"
    try:
        old = json.loads(path.read_text()) if path.is_file() else {}
    except ValueError:
        old = {}
    merged = merge_results(old if isinstance(old, dict) else {}, results)
    atomic_write_text(json.dumps(merged, indent=1), path)
    return merged


def main(argv=None) -> int:
    import numpy as np
    import torch

    from mixture.training.checkpoint import atomic_write_text
    from mixture.training.stats import bootstrap_iqm, iqm

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="study directory (rerun the same command to continue)")
    p.add_argument("--levels", nargs="*", default=list(LEVELS), choices=list(LEVELS))
    p.add_argument("--conditions", nargs="*", default=list(CONDITIONS), choices=list(CONDITIONS))
    p.add_argument("--methods", nargs="*", default=list(METHODS))
    p.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2], help="training seeds")
    p.add_argument("--participants", type=int, default=20,
                   help="synthetic participants per level and condition")
    p.add_argument("--recordings", default=None,
                   help="use the recordings under this folder (real ones) instead of simulating")
    p.add_argument("--key-interval", type=float, default=0.6, help="synthetic participants: seconds per key")
    p.add_argument("--noise", type=float, default=0.1, help="synthetic participants: share of random keys")
    p.add_argument("--seed", type=int, default=0, help="participant i plays env seed SEED+i")
    for name, type_ in (("iterations", int), ("width", int), ("num_envs", int), ("frames_per_batch", int),
                        ("segments_per_minibatch", int), ("eval_every", int), ("ppo_epochs", int)):
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=type_, default=None,
                       help="training budget (default: the human-study default of mixture train)")
    p.add_argument("--bc-epochs", type=int, default=None,
                   help="bc-dc's BC epochs (default: the human-study default of mixture train, 250)")
    p.add_argument("--train-eval-episodes", type=int, default=100,
                   help="episodes of the evaluations during training")
    p.add_argument("--eval-episodes", type=int, default=500, help="episodes of the final evaluation per run")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def log(msg):
        print(msg, flush=True)

    command = "python benchmarks/human_study.py " + " ".join(sys.argv[1:] if argv is None else argv)
    results = {"command": command, "synthetic": args.recordings is None, "datasets": {}, "runs": {},
               "table": []}
    t_start = time.perf_counter()
    for level in args.levels:
        for cond in args.conditions:
            log(f"[{level} {cond}] recordings")
            rec = stage_recordings(args, level, cond, out, log)
            dataset, info = stage_dataset(args, level, cond, rec, out)
            results["datasets"][f"{level}_{cond}"] = info
            log(f"[{level} {cond}] dataset {dataset}: {info}")
            for method in args.methods:
                finals = []
                for seed in args.seeds:
                    run = out / "runs" / f"{level}_{cond}_{method}_s{seed}"
                    log(f"[{level} {cond}] train {method} seed {seed} -> {run}")
                    summary = stage_train(args, dataset, method, seed, run, log)
                    ev = stage_eval(args, run)
                    keep = ("iterations", "frames", "train_time_s", "best_episode_len_mean", "wall_s")
                    results["runs"][run.name] = {"train": {k: summary.get(k) for k in keep}, "eval": ev}
                    finals.append(ev["episode_len_mean"])
                row = {"level": level, "condition": cond, "method": method, "seeds": len(finals),
                       "per_seed": finals, "iqm": iqm(finals), "expert_demos": info["episode_length_mean"]}
                if len(finals) > 1:
                    lo, _, hi = bootstrap_iqm(np.asarray(finals)[:, None])
                    row["ci95"] = [float(lo[0]), float(hi[0])]
                else:
                    row["ci95"] = results["runs"][f"{level}_{cond}_{method}_s{args.seeds[0]}"]["eval"]["ci95"]
                results["table"].append(row)
                write_results(out, results)
    results["wall_s"] = time.perf_counter() - t_start
    merged = write_results(out, results)
    lines = ["| level | condition | method | steps-to-finish (IQM) | 95 % CI | seeds | per seed | "
             "demos' mean |", "|---|---|---|---:|---|---:|---|---:|"]
    for r in merged["table"]:
        lines.append(f"| {r['level']} | {r['condition']} | {r['method']} | {r['iqm']:.2f} | "
                     f"[{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | {r['seeds']} | "
                     f"{', '.join(f'{v:.2f}' for v in r['per_seed'])} | {r['expert_demos']:.2f} |")
    atomic_write_text("\n".join(lines) + "\n", out / "results.md")
    print("\n".join(lines))
    print(f"command: {results['command']}")
    print(json.dumps({"benchmark": "human_study", "table": results["table"], "wall_s": results["wall_s"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
