"""``mixture study report``: a study's figures in the paper's layout, its table of final IQMs with 95 %
bootstrap CIs, and a verdict for each of its claims, from the run directories of ``mixture study run``.

Only finished runs count (a run is finished when its ``summary.json`` reports its whole budget); the table
says how many seeds each cell has. The final value of a run is its last evaluation's mean episode length
(``summary.json``'s ``episode_len_mean``: steps to finish, lower is better).

Verdicts (``d`` = the other arm's IQM minus the claimed arm's, its 95 % percentile-bootstrap CI from
:func:`mixture.training.stats.iqm_diff_ci`; a positive ``d`` means the claimed arm is better). A comparison
is past a bound only when the CI is *and* Welch's one-sided t-test (:func:`mixture.training.stats.welch_p`,
p < 0.025) agrees: with 2-3 seeds an arm the bootstrap alone is far too narrow.

* **beats-all**: holds when every comparison is above 0, fails when any is below 0, otherwise inconclusive.
* **competitive** (margin ``m``): holds when every comparison is above ``-m x`` the other arm's IQM (at most
  ``m`` worse), fails when any is below it, else inconclusive. The bound moves with the other arm, so the CI
  and the test are on ``(1 + m) x theirs - mine`` against 0 (both arms' spread counted).
* **sample-efficiency**: per seed, the frames at which its curve first reaches the level ``1.1 x`` the claimed
  arm's final IQM (a run that never does counts the largest budget of the compared runs, so a baseline
  that never gets there is slower, and two runs that never do tie), read on the evaluations every compared
  run has (arms evaluated on grids of different spacing, e.g. a ``--profile fast`` arm beside paper-profile
  ones, are compared on the coarser grid); ``d`` is on those frames, judged as beats-all.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mixture.algorithms import get_algorithm
from mixture.errors import InputError
from mixture.studies.registry import Claim, Study, study_from_dict
from mixture.studies.runner import check_same_run, run_done, total_iterations, trial_config, trial_profile
from mixture.training.metrics import read_metrics
from mixture.training.plot import BC_DC_REFERENCE, EXPERT_REFERENCE
from mixture.training.stats import bootstrap_iqm, iqm, iqm_ci, iqm_diff_ci, welch_p

#: Fig. 6's layout: rows (difficulties) x columns (families).
FIG6_ROWS = ("easy", "medium", "hard")
FIG6_COLS = ("pp", "pcp", "fc")
_SIZE = {"easy": "5x5", "medium": "10x10", "hard": "20x20"}
#: A sample-efficiency level: this factor times the claimed arm's final IQM.
LEVEL_FACTOR = 1.1
#: An arm whose final IQM is at least this fraction of the episode cap has not learned the task.
CAP_FRACTION = 0.95


def _cap(preset: str) -> int:
    from mixture.envs.presets import resolve

    return resolve(preset).max_steps


@dataclass
class RunResult:
    """A finished run: its evaluation curve ``frames`` / ``values`` (``[n_evals]``) and final values."""

    preset: str
    arm: str
    seed: int
    frames: np.ndarray
    values: np.ndarray
    final: float
    success: float
    train_time_s: float
    group: tuple[int, ...] = ()  # the seeds of the group it trained in (they share one train_time_s)


def _float(v) -> float:
    return float("nan") if v is None else float(v)


def collect(study: Study, out: Path,
            left_out: list[str] | None = None) -> dict[tuple[str, str], list[RunResult]]:
    """Every finished run of ``study`` under ``out``, by (preset, arm). A directory holding a run of another
    configuration (e.g. another recorded study's profile for the same preset and arm) is not this study's
    run: without ``left_out`` it raises ``InputError``; with it, the reason is appended, the run skipped."""
    runs: dict[tuple[str, str], list[RunResult]] = defaultdict(list)
    for preset in study.presets:
        for arm in study.arms:
            for seed in study.seeds:
                d = out / preset / arm.name / f"seed_{seed}"
                cfg = trial_config(study, preset, arm, seed, d)
                if not run_done(cfg, d):
                    if left_out is not None and (d / "summary.json").exists():
                        try:  # finished under another budget or configuration: say so, as below
                            check_same_run(cfg, d)
                        except InputError as e:
                            left_out.append(f"{preset}/{arm.name} seed {seed}: {e}")
                    continue
                try:
                    check_same_run(cfg, d)
                except InputError as e:
                    if left_out is None:
                        raise
                    left_out.append(f"{preset}/{arm.name} seed {seed}: {e}")
                    continue
                summary = json.loads((d / "summary.json").read_text())
                rows = [r for r in read_metrics(d / "metrics.csv") if r.get("episode_len_mean") is not None]
                runs[(preset, arm.name)].append(RunResult(
                    preset, arm.name, seed, np.asarray([r["frames"] for r in rows], dtype=float),
                    np.asarray([r["episode_len_mean"] for r in rows], dtype=float),
                    float(summary["episode_len_mean"]), _float(summary.get("success_rate")),
                    _float(summary.get("train_time_s")), _group_of(out / preset / arm.name, seed)))
    return runs


def _group_of(arm_dir: Path, seed: int) -> tuple[int, ...]:
    """The seeds of the group ``seed`` trained in (``ARM/summary.json``'s ``seeds``), ``()`` if it ran alone
    (an arm directory can hold both: a solo seed 0 and a group of seeds 1 and 2)."""
    try:
        seeds = json.loads((arm_dir / "summary.json").read_text()).get("seeds", [])
    except (OSError, ValueError):
        return ()
    return tuple(int(s) for s in seeds) if seed in seeds else ()


def load_recorded(out: Path) -> list[Study]:
    """The studies recorded under ``OUT/studies/`` by ``mixture study run``."""
    paths = sorted((out / "studies").glob("*.json"))
    if not paths:
        raise InputError(f"{out} holds no study (no {out / 'studies'}/*.json): run `mixture study run NAME "
                         f"--out {out}` first, or pass --study NAME")
    return [study_from_dict(json.loads(p.read_text()), where=str(p)) for p in paths]


# ---------------------------------------------------------------------------------------------- verdicts
def frames_to_level(run: RunResult, level: float, grid: np.ndarray | None = None,
                    censor: float | None = None) -> float:
    """Frames at the first evaluation at or below ``level``, reading only the evaluations at ``grid``'s
    frames when given (the frames every compared run was evaluated at). A run that never gets there counts
    ``censor`` (default: its last frames): the compared runs share one such value, so two runs that both
    never reach the level tie, whatever their budgets' rounding."""
    frames, values = run.frames, run.values
    if grid is not None:
        keep = np.isin(frames, grid)
        frames, values = frames[keep], values[keep]
    hit = np.flatnonzero(values <= level)
    if hit.size:
        return float(frames[hit[0]])
    return float(run.frames[-1]) if censor is None else float(censor)


def common_grid(runs: list[RunResult]) -> np.ndarray:
    """The frames at which every run of ``runs`` was evaluated (their evaluation grids' intersection)."""
    grid = runs[0].frames
    for r in runs[1:]:
        grid = np.intersect1d(grid, r.frames)
    return grid


def _verdict(lo: float, hi: float, p: tuple[float, float], bound: float) -> str:
    if lo > bound and p[0] < 0.025:
        return "holds"
    if hi < bound and p[1] < 0.025:
        return "fails"
    return "inconclusive"


def judge(claim: Claim, study: Study, runs: dict, preset: str) -> dict:
    """``{"verdict", "details": [...]}`` of ``claim`` on ``preset`` (see the module docstring)."""
    others = claim.against or tuple(a.name for a in study.arms if a.name != claim.arm)
    mine = runs.get((preset, claim.arm), [])
    details, verdicts = [], []
    for other in others:
        theirs = runs.get((preset, other), [])
        offline = not get_algorithm(study.arm(other).algo).ppo
        if claim.kind == "sample-efficiency" and offline:  # trains on the demos only: no env frames to count
            details.append(f"{other}: an offline method (no env frames), not compared")
            continue
        if len(mine) < 2 or len(theirs) < 2:
            details.append(f"{other}: {len(theirs)} finished seeds, {claim.arm}: {len(mine)} (needs 2 each)")
            verdicts.append("missing")
            continue
        if claim.kind == "sample-efficiency":
            level = LEVEL_FACTOR * iqm([r.final for r in mine])
            grid = common_grid(mine + theirs)
            censor = max(float(r.frames[-1]) for r in mine + theirs)  # "not within the budget", for all
            a = [frames_to_level(r, level, grid, censor) for r in theirs]
            b = [frames_to_level(r, level, grid, censor) for r in mine]
            d, lo, hi = iqm_diff_ci(a, b)
            unit = "frames"
            what = f"frames to reach {level:.2f}: {iqm(b):,.0f} vs {iqm(a):,.0f}"
            if len(grid) < max(len(r.frames) for r in mine + theirs):
                what += f" (on the {len(grid)} evaluations all compared runs have)"
            fmt = "{:+,.0f}"
        else:
            a = [r.final for r in theirs]
            b = [r.final for r in mine]
            d, lo, hi = iqm_diff_ci(a, b)
            unit = "steps"
            what = f"final {iqm(b):.2f} vs {iqm(a):.2f}"
            fmt = "{:+.2f}"
        if claim.kind == "competitive":  # at most m worse: (1 + m) x theirs - mine > 0, both arms' spread
            bound = -claim.margin * iqm(a)  # (scaled by 1 + m on their side) in the CI and the test
            scaled = [(1 + claim.margin) * x for x in a]
            _, lo_t, hi_t = iqm_diff_ci(scaled, b)
            p = welch_p(scaled, b, 0.0)
            v = _verdict(lo_t, hi_t, p, 0.0)
            test = (f", bound {bound:+.2f} ({claim.margin:.0%} of {iqm(a):.2f}; (1 + {claim.margin:g}) x "
                    f"theirs - mine [{lo_t:+.2f}, {hi_t:+.2f}])")
        else:
            p = welch_p(a, b, 0.0)
            v = _verdict(lo, hi, p, 0.0)
            test = ""
        verdicts.append(v)
        note = ""
        cap = _cap(preset)
        if min(iqm([r.final for r in rs]) for rs in (mine, theirs)) >= CAP_FRACTION * cap:
            note = f" (neither learned: both within {1 - CAP_FRACTION:.0%} of the {cap}-step cap)"
        side = "above" if p[0] <= p[1] else "below"
        welch = f"Welch p {min(p):.3f} ({side})" if np.isfinite(min(p)) else "Welch p n/a"
        details.append(f"{other}: {what}, d = {fmt.format(d)} {unit} [{fmt.format(lo)}, {fmt.format(hi)}]"
                       f"{test}, {welch} -> {v}{note}")
    if not verdicts:
        return {"verdict": "not applicable", "details": details}
    if "missing" in verdicts:
        anything = mine or any(runs.get((preset, o)) for o in others)
        verdict = "incomplete" if anything else "not run"
    elif "fails" in verdicts:
        verdict = "fails"
    elif all(v == "holds" for v in verdicts):
        verdict = "holds"
    else:
        verdict = "inconclusive"
    return {"verdict": verdict, "details": details}


# ---------------------------------------------------------------------------------------------- figures
def _panel(ax, study: Study, runs: dict, preset: str) -> None:
    any_line = False
    for arm in study.arms:
        rs = runs.get((preset, arm.name), [])
        if not rs:
            continue
        if not get_algorithm(arm.algo).ppo:  # offline (BC epochs, no env frames): its final IQM as a line
            point = iqm([r.final for r in rs])
            ax.axhline(point, ls="-.", lw=1.2, color="tab:brown",
                       label=f"{arm.title}, final ({len(rs)} seed{'s' if len(rs) > 1 else ''}; offline)")
            any_line = True
            continue
        n = min(len(r.values) for r in rs)
        frames = rs[0].frames[:n]
        lo, mid, hi = bootstrap_iqm(np.stack([r.values[:n] for r in rs]))
        ax.plot(frames, mid, label=f"{arm.title} ({len(rs)} seed{'s' if len(rs) > 1 else ''})")
        if len(rs) > 1:
            ax.fill_between(frames, lo, hi, alpha=0.2)
        any_line = True
    if preset in EXPERT_REFERENCE:
        ax.axhline(EXPERT_REFERENCE[preset], color="k", ls=":", lw=1, label="expert (Table 3)")
    if preset in BC_DC_REFERENCE:
        ax.axhline(BC_DC_REFERENCE[preset], color="gray", ls="--", lw=1, label="BC+DC (original)")
    if not any_line:
        ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes, color="gray")
    ax.set_title(preset, fontsize=9)
    ax.set_xlabel("env frames", fontsize=8)
    ax.set_ylabel("steps to finish", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6)


def plot_study(studies: list[Study], runs: dict, out: Path, name: str) -> Path:
    """One PNG: Fig. 6's 3x3 grid when ``name == "fig6"`` (rows easy / medium / hard, columns PP / PCP /
    FC), else one row with a panel per preset."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if name == "fig6":
        by_preset = {p: s for s in studies for p in s.presets}
        fig, axes = plt.subplots(3, 3, figsize=(13, 10), squeeze=False)
        for i, row in enumerate(FIG6_ROWS):
            for j, col in enumerate(FIG6_COLS):
                preset = f"{col}-{_SIZE[row]}"
                study = by_preset.get(preset, studies[0])
                _panel(axes[i][j], study, runs if preset in by_preset else {}, preset)
    else:
        study = studies[0]
        n = len(study.presets)
        fig, axes = plt.subplots(1, n, figsize=(4.4 * n, 3.6), squeeze=False)
        for ax, preset in zip(axes[0], study.presets):
            _panel(ax, study, runs, preset)
    fig.suptitle(name + " (IQM across seeds, 95 % bootstrap band; lower is better)", fontsize=10)
    fig.tight_layout()
    path = out / f"{name}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------- the report
def compute_hours(runs: dict) -> float:
    """Training hours of the runs: each solo run's ``train_time_s``, and each group's once."""
    total = 0.0
    for rs in runs.values():
        total += sum(r.train_time_s for r in rs if not r.group)
        groups: dict[tuple[int, ...], float] = {}
        for r in rs:
            if r.group:
                groups[r.group] = max(groups.get(r.group, 0.0), r.train_time_s)
        total += sum(groups.values())
    return total / 3600


def _cell(rs: list[RunResult], n_seeds: int) -> str:
    if not rs:
        return "–"
    point, lo, hi = iqm_ci([r.final for r in rs])
    seeds = f" ({len(rs)}/{n_seeds} seeds)" if len(rs) < n_seeds else ""
    return f"{point:.2f} [{lo:.2f}, {hi:.2f}]{seeds}"


def report(out: str | Path, dest: str | Path | None = None, studies: list[Study] | None = None,
           plots: bool = True) -> dict:
    """Write ``report.md``, one PNG per figure, ``runs.csv`` (each finished run's final values) and
    ``curves.csv`` (each run's evaluations) to ``dest`` (default ``OUT/report``); returns
    ``{"tables": {study: {(preset, arm): (iqm, lo, hi, n)}}, "claims": [...], "files": [...],
    "left_out": {study: [reason, ...]}}`` (finished runs of another configuration, listed in the report)."""
    out = Path(out)
    dest = Path(dest) if dest is not None else out / "report"
    dest.mkdir(parents=True, exist_ok=True)
    studies = studies or load_recorded(out)
    result = {"tables": {}, "claims": [], "files": []}
    lines = [f"# Study report: {out}", "",
             "Final steps to finish (lower is better): IQM across finished seeds [95 % percentile-bootstrap "
             "CI]. "
             "A comparison passes its bound only when the 95 % bootstrap CI of the IQM difference and a "
             "one-sided Welch t-test (p < 0.025; \"above\" / \"below\": the side of the bound it tests) "
             "agree (mixture.studies.report).", ""]
    all_runs: list[RunResult] = []
    figures: dict[str, list[Study]] = defaultdict(list)
    runs_by_study = {}
    result["left_out"] = {}
    for study in studies:
        left_out: list[str] = []
        runs = collect(study, out, left_out)
        if left_out:
            result["left_out"][study.name] = left_out
        runs_by_study[study.name] = runs
        figures[study.figure or study.name].append(study)
        all_runs += [r for rs in runs.values() for r in rs]
        arms = study.arms
        per = {}
        for preset in study.presets:  # each online arm's env frames (offline arms have none)
            by_frames: dict[int, list[str]] = {}
            for a in study.arms:
                if get_algorithm(a.algo).ppo:
                    cfg = trial_config(study, preset, a, study.seeds[0], out)
                    by_frames.setdefault(total_iterations(cfg) * cfg.frames_per_batch, []).append(a.name)
            key = (f"{next(iter(by_frames), 0):,} frames" if len(by_frames) <= 1 else " / ".join(
                f"{f:,} frames ({', '.join(names)})" for f, names in by_frames.items()))
            per.setdefault(key, []).append(preset)
        budget = "; ".join(f"{k} ({', '.join(ps)})" for k, ps in per.items())
        fast = [p for p in study.presets if study.profile_of(p) == "fast"]
        if study.profiles:  # presets at different profiles
            by = defaultdict(list)
            for p in study.presets:
                by[study.profile_of(p)].append(p)
            profile = "profile " + ", ".join(f"`{v}` on {', '.join(ps)}" for v, ps in by.items())
        else:
            profile = f"profile `{study.profile}`"
        paper = [a.title for a in arms if any(trial_profile(study, p, a) == "paper" for p in fast)]
        if paper:
            profile += (f" (the paper profile for {', '.join(paper)}"
                        + (f" on {', '.join(fast)}" if study.profiles else "")
                        + ": `--fast` is validated only for methods with online BC, "
                          "docs/studies.md#profiles)")
        lines += [f"## {study.name}", "", study.description or "", "",
                  f"{profile}, budget {budget} per run, seeds "
                  f"{', '.join(map(str, study.seeds))}", "",
                  "| preset | " + " | ".join(a.title for a in arms)
                  + " | expert (Table 3) | BC+DC (original) |",
                  "|---" * (len(arms) + 3) + "|"]
        table = {}
        for preset in study.presets:
            cells = []
            for a in arms:
                rs = runs.get((preset, a.name), [])
                cells.append(_cell(rs, len(study.seeds)))
                if rs:
                    point, lo, hi = iqm_ci([r.final for r in rs])
                    table[(preset, a.name)] = (point, lo, hi, len(rs))
            lines.append(f"| {preset} | " + " | ".join(cells) + f" | {EXPERT_REFERENCE.get(preset, '–')} | "
                         f"{BC_DC_REFERENCE.get(preset, '–')} |")
        result["tables"][study.name] = table
        if left_out:
            lines += ["", f"Left out of {study.name} (not its configuration; `mixture study run` refuses "
                      "these directories too):"] + [f"- {m}" for m in left_out]
        if study.claims:
            lines += ["", "| claim | preset | verdict | details |", "|---|---|---|---|"]
            for claim in study.claims:
                for preset in claim.presets or study.presets:
                    j = judge(claim, study, runs, preset)
                    result["claims"].append({"study": study.name, "claim": claim.text or claim.kind,
                                             "kind": claim.kind, "arm": claim.arm, "preset": preset, **j})
                    lines.append(f"| {claim.text or claim.kind} | {preset} | **{j['verdict']}** | "
                                 f"{'<br>'.join(j['details'])} |")
        lines += ["", f"Training time of its finished runs: {compute_hours(runs):.1f} h (a group of seeds "
                  f"counts its time once).", ""]
    if plots:
        for name, group in figures.items():
            merged = {k: v for s in group for k, v in runs_by_study[s.name].items()}
            path = plot_study(group, merged, dest, name)
            result["files"].append(str(path))
            lines += [f"![{name}]({path.name})", ""]
    with open(dest / "runs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["preset", "arm", "seed", "episode_len_mean", "success_rate", "train_time_s"])
        for r in sorted(set((r.preset, r.arm, r.seed, r.final, r.success, r.train_time_s) for r in all_runs)):
            w.writerow(r)
    with open(dest / "curves.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["preset", "arm", "seed", "frames", "episode_len_mean"])
        seen = set()
        for r in all_runs:
            if (r.preset, r.arm, r.seed) in seen:
                continue
            seen.add((r.preset, r.arm, r.seed))
            for fr, v in zip(r.frames, r.values):
                w.writerow([r.preset, r.arm, r.seed, int(fr), f"{v:.4f}"])
    (dest / "report.md").write_text("\n".join(lines) + "\n")
    result["files"] += [str(dest / n) for n in ("report.md", "runs.csv", "curves.csv")]
    return result
