"""Run a study's grid on Ray: one task per (preset, arm) group of seeds (or per seed), resumable.

Layout of ``OUT`` (every run directory is a ``mixture train`` run directory)::

    OUT/studies/<study>.json           the study as run (what ``mixture study report OUT`` reads)
    OUT/<preset>/<arm>/seed_<k>/       one run: config.json, metrics.csv, summary.json, checkpoints/
    OUT/<preset>/<arm>/checkpoints/    a group's checkpoint (group.pt), when its seeds trained together
    OUT/<preset>/<arm>/train*.log      each task's output

A run is **done** when its ``summary.json`` reports the whole budget; re-running a study skips done runs,
resumes interrupted ones from their checkpoints and starts the rest. A run directory holding another
configuration is refused before anything starts (the fields that differ are named). A task that fails is
reported with its log and does not stop the others; ``run_study`` returns them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from mixture.errors import InputError
from mixture.studies.registry import Arm, Study, validate_study

#: Config fields that do not change what a run computes, so two configs differing only there are the same run.
NOT_IDENTITY = ("out", "seed", "threads", "logger")


def trial_config(study: Study, preset: str, arm: Arm, seed: int, out: Path):
    """The ``TrainConfig`` of one run of ``study``: ``mixture train --env preset --algo arm.algo`` with the
    study's and the arm's overrides, the study's budget and threads, and its profile (``fast``: the
    ``--fast`` fields not set explicitly, for the arms where ``--fast`` is validated,
    :func:`~mixture.training.config.fast_validated`; the others keep the paper profile)."""
    from mixture.training.config import fast_overrides, make_config

    overrides = {**study.overrides, **arm.overrides}
    if study.frames is not None and "frames" not in overrides and "iterations" not in overrides:
        overrides["frames"] = study.frames
    overrides.setdefault("threads", study.threads)
    if trial_profile(study, preset, arm) == "fast":
        overrides = fast_overrides(preset, arm.algo, overrides)
    return make_config(preset, arm.algo, seed=seed, out=str(out), **overrides)


def trial_profile(study: Study, preset: str, arm: Arm) -> str:
    """The profile ``arm`` runs at on ``preset``: ``paper``, or ``fast`` where the study asks for it on that
    preset (:meth:`Study.profile_of`) and ``--fast`` is validated for the arm (online BC, or an offline
    method; docs/studies.md#profiles)."""
    from mixture.training.config import fast_validated, make_config

    if study.profile_of(preset) != "fast":
        return "paper"
    return "fast" if fast_validated(make_config(preset, arm.algo, **{**study.overrides, **arm.overrides})) \
        else "paper"


def total_iterations(cfg) -> int:
    """What ``Trainer.total_iterations`` gives for ``cfg`` (frames over frames per batch, or iterations)."""
    from mixture.algorithms import get_algorithm

    if cfg.frames is not None and get_algorithm(cfg.algo).ppo:
        return max(1, math.ceil(cfg.frames / cfg.frames_per_batch))
    return cfg.iterations


def identity(cfg) -> dict:
    return {k: v for k, v in dataclasses.asdict(cfg).items() if k not in NOT_IDENTITY}


def check_same_run(cfg, run_dir: Path) -> None:
    from mixture.training.config import TrainConfig

    path = run_dir / "config.json"
    if not path.exists():
        _check_summary_only(cfg, run_dir)
        return
    saved = identity(TrainConfig.from_json(path.read_text()))
    want = identity(cfg)
    diff = [f"{k} {saved.get(k)!r} (wanted {want[k]!r})" for k in want if saved.get(k) != want[k]]
    if diff:
        raise InputError(f"{run_dir} holds a run of another configuration: {'; '.join(diff)}. Choose another "
                         f"--out, or remove that directory to retrain it")


def _check_summary_only(cfg, run_dir: Path) -> None:
    """A run kept as its summary alone (no config.json: e.g. one restored from a report's CSVs): what the
    summary records (preset, algorithm, seed, iterations, env frames) must be what ``cfg`` would run."""
    from mixture.algorithms import get_algorithm

    try:
        saved = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return
    total = total_iterations(cfg)
    want = {"env": cfg.env, "algo": cfg.algo, "seed": cfg.seed, "iterations": total}
    if get_algorithm(cfg.algo).ppo:
        want["frames"] = total * cfg.frames_per_batch
    diff = [f"{k} {saved[k]!r} (wanted {v!r})" for k, v in want.items() if k in saved and saved[k] != v]
    if diff:
        raise InputError(f"{run_dir} holds a run of another configuration (read from its summary.json; it "
                         f"has no config.json): {'; '.join(diff)}. Choose another --out, or remove that "
                         f"directory to retrain it")


def run_done(cfg, run_dir: Path) -> bool:
    path = run_dir / "summary.json"
    if not path.exists():
        return False
    try:
        return json.loads(path.read_text()).get("iterations", 0) >= total_iterations(cfg)
    except (OSError, ValueError):
        return False


def _group_seeds(arm_dir: Path) -> list[int] | None:
    path = arm_dir / "checkpoints" / "group.pt"
    if not path.exists():
        return None
    from mixture.training.checkpoint import load_checkpoint

    try:
        return [int(s) for s in load_checkpoint(path)["seeds"]]
    except Exception:  # an unreadable group checkpoint: its seeds start again
        return None


def _solo_resumable(path: Path) -> bool:
    """Whether ``seed_<k>/checkpoints/last.pt`` can resume a solo run: readable and not a group member's
    (``Trainer.load_state_dict`` refuses those; a member resumes only with its group's ``group.pt``)."""
    if not path.exists():
        return False
    from mixture.training.checkpoint import load_checkpoint

    try:
        return "group" not in load_checkpoint(path)
    except Exception:  # an unreadable checkpoint: the seed starts again
        return False


@dataclass
class Trial:
    """One Ray task: ``seeds`` of (``preset``, ``arm``) trained as a group (``group``) or one solo seed.

    ``out`` is the ``Trainer``'s directory (the arm directory for a group, the seed directory for a solo
    run); ``resume`` says whether a checkpoint of exactly this task is there to continue from.
    """

    preset: str
    arm: str
    seeds: list[int]
    out: Path
    group: bool
    resume: bool
    config: dict = field(repr=False, default_factory=dict)  # the first seed's TrainConfig, as a dict
    threads: int = 1

    @property
    def name(self) -> str:
        seeds = ",".join(map(str, self.seeds))
        return f"{self.preset}/{self.arm} seed{'s' if len(self.seeds) > 1 else ''} {seeds}"

    @property
    def record(self) -> Path:
        """The task's wall time over all its invocations (``{"seeds", "wall_s"}``), for estimates."""
        return self.log.with_suffix(".json")

    @property
    def log(self) -> Path:
        seeds = "-".join(map(str, self.seeds))
        return self.out / (f"train_seeds{seeds}.log" if self.group else "train.log")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["out"] = str(self.out.resolve())  # a Ray worker need not share the driver's working directory
        return d


@dataclass
class Plan:
    """What running a study over ``out`` does: the tasks to run and the runs already done."""

    study: Study
    out: Path
    trials: list[Trial]
    done: list[tuple[str, str, int]]  # (preset, arm, seed)

    @property
    def runs_total(self) -> int:
        return len(self.done) + sum(len(t.seeds) for t in self.trials)


def select(study: Study, *, seeds=None, presets=None, arms=None, profile=None, frames=None) -> Study:
    """``study`` restricted to (or with) the given seeds, presets, arms, profile or budget; validated."""
    changes = {}
    if seeds:
        changes["seeds"] = tuple(int(s) for s in seeds)
    if presets:
        unknown = [p for p in presets if p not in study.presets]
        if unknown:
            raise InputError(f"--presets: study {study.name!r} has no preset {unknown[0]!r}; presets: "
                             f"{', '.join(study.presets)}")
        changes["presets"] = tuple(p for p in study.presets if p in presets)
        changes["profiles"] = {p: v for p, v in study.profiles.items() if p in presets}
        # a claim judged on named presets keeps the selected ones; one left with none is dropped
        changes["claims"] = tuple(
            dataclasses.replace(c, presets=tuple(p for p in c.presets if p in presets)) if c.presets else c
            for c in study.claims if not c.presets or any(p in presets for p in c.presets))
    if arms:
        for a in arms:
            study.arm(a)  # names the arms on a typo
        changes["arms"] = tuple(a for a in study.arms if a.name in arms)
        kept = set(arms)
        every = {a.name for a in study.arms}  # a claim against "every other arm" needs them all
        changes["claims"] = tuple(c for c in changes.get("claims", study.claims)
                                  if c.arm in kept and all(x in kept for x in (c.against or every)))
    if profile:  # the one profile of every selected preset
        changes["profile"] = profile
        changes["profiles"] = {}
    if frames is not None:  # 0 is refused by validate_study, not read as "the study's budget"
        changes["frames"] = int(frames)
    if not changes:
        return study
    out = dataclasses.replace(study, **changes)
    validate_study(out)
    return out


def plan(study: Study, out: str | os.PathLike) -> Plan:
    """The tasks that finish ``study`` in ``out`` (see the module docstring); refuses a run directory that
    holds another configuration."""
    out = Path(out)
    trials: list[Trial] = []
    done: list[tuple[str, str, int]] = []
    for preset in study.presets:
        for arm in study.arms:
            arm_dir = out / preset / arm.name
            cfgs = {s: trial_config(study, preset, arm, s, arm_dir / f"seed_{s}") for s in study.seeds}
            for s, cfg in cfgs.items():
                try:
                    check_same_run(cfg, arm_dir / f"seed_{s}")
                except InputError as err:
                    raise InputError(f"{err}{_other_profile_hint(study, preset, arm, s, arm_dir)}") from None
            missing = []
            for s, cfg in cfgs.items():
                if run_done(cfg, arm_dir / f"seed_{s}"):
                    done.append((preset, arm.name, s))
                else:
                    missing.append(s)
            if not missing:
                continue
            first = cfgs[missing[0]]
            grouping = study.group == "always" or (study.group == "auto" and first.width <= 64)
            group_seeds = _group_seeds(arm_dir)
            interrupted = group_seeds is not None and not any(
                run_done(first, arm_dir / f"seed_{s}") for s in group_seeds)
            unfinished = interrupted and any(s in missing for s in group_seeds)
            if unfinished:  # an interrupted group: continue it as it was started
                trials.append(Trial(preset, arm.name, group_seeds, arm_dir, True, True,
                                    json.loads(first.to_json()), first.threads))
                missing = [s for s in missing if s not in group_seeds]
            # a seed's last.pt resumes it alone unless a group wrote it (then its group.pt is gone or
            # unreadable: the seed starts again)
            partial = [s for s in missing
                       if _solo_resumable(arm_dir / f"seed_{s}" / "checkpoints" / "last.pt")]
            fresh = [s for s in missing if s not in partial]
            # a new group would write its group.pt over an interrupted group's (one path an arm), so while
            # one is there, unselected, the fresh seeds train alone
            new_group = grouping and len(fresh) > 1 and not interrupted
            solo = partial + (fresh if not new_group else [])
            if new_group:
                trials.append(Trial(preset, arm.name, fresh, arm_dir, True, False,
                                    json.loads(cfgs[fresh[0]].to_json()), first.threads))
            for s in sorted(solo):
                trials.append(Trial(preset, arm.name, [s], arm_dir / f"seed_{s}", False, s in partial,
                                    json.loads(cfgs[s].to_json()), first.threads))
    return Plan(study, out, trials, done)


def _other_profile_hint(study: Study, preset: str, arm: Arm, seed: int, arm_dir: Path) -> str:
    """Where the refused run directory holds this arm's run at the other profile, how to use it."""
    mine = study.profile_of(preset)
    other = "paper" if mine == "fast" else "fast"
    at_other = dataclasses.replace(study, profile=other, profiles={})
    try:
        check_same_run(trial_config(at_other, preset, arm, seed, arm_dir / f"seed_{seed}"),
                       arm_dir / f"seed_{seed}")
    except InputError:
        return ""
    return (f". It is this arm's run at the {other} profile: run {preset} with `--presets {preset} --profile "
            f"{other}` to use it (docs/studies.md#profiles)")


def _finished_elsewhere(p: Plan, arm: str) -> list[tuple[str, str, int]]:
    """Finished runs of ``arm`` under ``p.out`` on presets outside ``p``'s selection (a study run one preset
    at a time, or another study sharing the directory: arms of the same name are the same runs)."""
    from mixture.training.config import TrainConfig

    found = []
    for d in sorted(p.out.glob(f"*/{arm}/seed_*")):
        preset, seed = d.parent.parent.name, d.name.removeprefix("seed_")
        if preset in p.study.presets or not seed.isdigit():
            continue
        try:  # a run's own config; a run rebuilt from a report's CSVs has none: the study's for that preset
            cfg = (TrainConfig.from_json((d / "config.json").read_text()) if (d / "config.json").exists()
                   else trial_config(p.study, preset, p.study.arm(arm), int(seed), d))
        except (OSError, ValueError, TypeError, InputError):
            continue
        if run_done(cfg, d):
            found.append((preset, arm, int(seed)))
    return found


def task_hours(p: Plan, t: Trial) -> float | None:
    """Estimated wall hours of task ``t``: the training time of a finished run of the same arm at the same
    difficulty under ``p.out`` (a group's time for a group of as many seeds), minus what a resumed task has
    done; ``None`` without such a run."""
    from mixture.training.config import difficulty_of

    times = []
    for preset, arm, seed in p.done + _finished_elsewhere(p, t.arm):
        if arm != t.arm or difficulty_of(preset) != difficulty_of(t.preset):
            continue
        arm_dir = p.out / preset / arm
        records = [arm_dir / f"seed_{seed}" / "train.json", *arm_dir.glob("train_seeds*.json")]
        for path in records:  # the task's wall time; else the run's training time (no setup, no evaluation)
            try:
                info = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if seed in info.get("seeds", []):
                times.append(float(info["wall_s"]) * len(t.seeds) / len(info["seeds"]))
                break
        else:
            try:
                info = json.loads((arm_dir / f"seed_{seed}" / "summary.json").read_text())
            except (OSError, ValueError):
                continue
            n = len(json.loads((arm_dir / "summary.json").read_text()).get("seeds", [seed])) if (
                arm_dir / "summary.json").exists() else 1
            times.append(float(info.get("train_time_s") or 0.0) * len(t.seeds) / n)
    if not times:
        return None
    hours = sorted(times)[len(times) // 2] / 3600
    if t.resume:
        cfg = t.config
        done_path = (t.out / f"seed_{t.seeds[0]}" if t.group else t.out) / "metrics.csv"
        try:
            done = max(0, len(done_path.read_text().splitlines()) - 2)
            from mixture.training.config import TrainConfig

            hours *= max(0.0, 1 - done / total_iterations(TrainConfig(**cfg)))
        except OSError:
            pass
    return hours


# ---------------------------------------------------------------------------------------------- a task
def _add_wall_time(t: Trial, seconds: float) -> None:
    from mixture.training.checkpoint import atomic_write_text

    try:
        before = json.loads(t.record.read_text()).get("wall_s", 0.0) if t.record.exists() else 0.0
    except (OSError, ValueError):
        before = 0.0
    atomic_write_text(json.dumps({"seeds": t.seeds, "wall_s": before + seconds}), t.record)


def _lock_run_dirs(t: Trial, dirs: list[Path]) -> tuple[list[int], str | None]:
    """Non-blocking exclusive ``flock`` s on every run directory ``t`` writes (on the directories themselves,
    as :func:`_records_lock`: no lock file), in order: ``(descriptors, None)``, or ``([], why)`` when another
    process holds one (a solo task and a group task, or two groups, that cover the same seed lock different
    task logs but the same run directory). Closing a descriptor releases its lock."""
    import fcntl

    held: list[int] = []
    for d in dirs:
        d.mkdir(parents=True, exist_ok=True)
        fd = os.open(d, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            for h in [fd, *held]:
                os.close(h)
            return [], f"another process is training {d} (the directory is locked)"
        held.append(fd)
    return held, None


def execute_trial(trial: dict) -> dict:
    """Train one task (in a Ray worker, or in-process): output to the task's log, exclusive locks on it and
    on every run directory it writes (two processes never train the same runs), every exception caught and
    returned as a failure. Runs that another process finished after the plan was made are not retrained:
    the task trains the rest of its seeds (``"skipped"`` lists the others), or nothing."""
    import fcntl

    t = Trial(**{**trial, "out": Path(trial["out"])})
    t.out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    run_dirs = {s: (t.out / f"seed_{s}" if t.group else t.out) for s in t.seeds}
    with open(t.log, "a") as log:
        try:
            fcntl.flock(log, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return {"status": "failed", "trial": t.name, "log": str(t.log), "seeds": t.seeds,
                    "error": f"another process is training {t.name} (its log {t.log} is locked)"}
        locks, busy = _lock_run_dirs(t, [run_dirs[s] for s in sorted(t.seeds)])
        if busy:
            return {"status": "failed", "trial": t.name, "log": str(t.log), "seeds": t.seeds, "error": busy}
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            try:
                import torch

                from mixture.training.config import TrainConfig
                from mixture.training.trainer import Trainer

                cfg = TrainConfig(**t.config)
                skipped = [s for s in t.seeds if run_done(cfg, run_dirs[s])]
                seeds = [s for s in t.seeds if s not in skipped]
                if skipped:
                    print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {t.name}: seed(s) "
                          f"{', '.join(map(str, skipped))} finished meanwhile (another process): "
                          "not retrained", flush=True)
                if skipped and seeds and t.group and t.resume:
                    raise InputError(f"{t.name}: an interrupted group with finished members "
                                     f"({', '.join(map(str, skipped))}); resume its other seeds by hand")
                if seeds:
                    torch.set_num_threads(cfg.threads)
                    group = t.group and len(seeds) > 1
                    out = t.out if group or not t.group else run_dirs[seeds[0]]
                    print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {t.name} (pid {os.getpid()}, "
                          f"{'resume' if t.resume else 'start'})", flush=True)
                    trainer = Trainer(dataclasses.replace(cfg, seed=seeds[0]), out,
                                      seeds=seeds if group else None, log=lambda *a: print(*a, flush=True))
                    try:
                        trainer.run(resume=t.resume or not group)
                    finally:
                        _add_wall_time(t, time.time() - start)
                    print(f"--- done in {time.time() - start:.0f} s", flush=True)
                values = [float(json.loads((run_dirs[s] / "summary.json").read_text())["episode_len_mean"])
                          for s in t.seeds]
            except BaseException as err:  # noqa: BLE001 (a failed run is reported, never raised)
                traceback.print_exc(file=log)
                log.flush()
                return {"status": "failed", "trial": t.name, "log": str(t.log), "seeds": t.seeds,
                        "error": f"{type(err).__name__}: {err}"}
            finally:
                for fd in locks:
                    os.close(fd)
    return {"status": "done", "trial": t.name, "log": str(t.log), "seeds": t.seeds, "skipped": skipped,
            "episode_len_mean": values, "wall_s": time.time() - start}


# ---------------------------------------------------------------------------------------------- the grid
def _fmt_time(s: float) -> str:
    s = int(max(s, 0))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _merge_claims(old: list[dict], new: list[dict]) -> list[dict]:
    """The claims of a study record after a run of ``new`` (a selection of the study) over ``old``: a claim
    in both is judged on the presets of both (``presets`` empty: on all of them), so running a study one
    preset at a time records each claim with every preset it was run on."""
    by_key = {(c["kind"], c["arm"]): c for c in old}
    merged = []
    for c in new:
        o = by_key.pop((c["kind"], c["arm"]), None)
        if o is not None:
            both = [] if not o.get("presets") or not c.get("presets") else [
                p for p in o["presets"] if p not in c["presets"]] + list(c["presets"])
            c = {**c, "presets": both}
        merged.append(c)
    return list(by_key.values()) + merged


def _budget(frames: int | None) -> str:
    return "the difficulty's default budget" if frames is None else f"--frames {frames:,}"


def check_budget(study: Study, out: Path) -> None:
    """Refuse ``study`` where ``OUT/studies/<name>.json`` records it on other presets at another budget: a
    record holds one ``frames`` for all its presets (the report judges every run by it), so running a second
    preset at another ``--frames`` would hide the first preset's runs from the report. Likewise a preset
    recorded at another profile, with runs under ``out``: the record would flip to this run's profile and the
    report would leave the earlier seeds out."""
    path = out / "studies" / f"{study.name}.json"
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    recorded = old.get("profiles", {})
    for preset in study.presets:  # a preset holds one profile, as a directory holds one budget
        was = recorded.get(preset, old.get("profile", "paper"))
        if preset not in old.get("presets", []) or was == study.profile_of(preset):
            continue
        ran = sorted(str(d.parent.relative_to(out)) for a in study.arms
                     for d in (out / preset / a.name).glob("seed_*/summary.json"))
        if ran:
            listed = ", ".join(ran[:3]) + (", ..." if len(ran) > 3 else "")
            raise InputError(f"{path} records study {study.name} on {preset} at the {was} profile, and "
                             f"{out} holds runs of it ({listed}); this run asks for the "
                             f"{study.profile_of(preset)} profile there. A preset of a study directory holds "
                             f"one profile (the report reads every seed at it): run "
                             f"`--presets {preset} --profile {was}`, or choose another --out")
    others = [p for p in old.get("presets", []) if p not in study.presets]
    if others and old.get("frames") != study.frames:
        want = "" if old.get("frames") is None else f" --frames {old['frames']}"
        raise InputError(f"{path} records study {study.name} on {', '.join(others)} at "
                         f"{_budget(old.get('frames'))}; this run asks for {_budget(study.frames)}. A study "
                         f"directory holds one budget: run `mixture study run {study.name}{want}` here, or "
                         f"choose another --out")


@contextlib.contextmanager
def _records_lock(out: Path):
    """An exclusive lock on the directory ``OUT/studies`` (``flock`` on its descriptor: no lock file to
    archive or commit) while a record is read, merged and written: two drivers on one directory (one per
    core) would otherwise lose one's presets or seeds when they record at once."""
    import fcntl

    (out / "studies").mkdir(parents=True, exist_ok=True)
    fd = os.open(out / "studies", os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def record_study(study: Study, out: Path) -> Path:
    """Write ``OUT/studies/<name>.json``; seeds, presets and arms already recorded there are kept (a report
    covers them), each preset with the profile it ran last at (``profiles`` names the presets whose profile
    is not the record's ``profile``). The read-merge-write holds a lock on ``OUT/studies``."""
    with _records_lock(Path(out)):
        return _record_study(study, Path(out))


def _record_study(study: Study, out: Path) -> Path:
    from mixture.training.checkpoint import atomic_write_text

    path = out / "studies" / f"{study.name}.json"
    data = study.to_dict()
    check_budget(study, out)
    if path.exists():
        try:
            old = json.loads(path.read_text())
            data["seeds"] = sorted(set(old.get("seeds", [])) | set(data["seeds"]))  # a report covers them all
            data["presets"] = [p for p in old.get("presets", []) if p not in data["presets"]] + list(
                data["presets"])
            names = {a["name"] for a in data["arms"]}
            data["arms"] = [a for a in old.get("arms", []) if a["name"] not in names] + list(data["arms"])
            data["claims"] = _merge_claims(old.get("claims", []), data["claims"])
            # each preset keeps the profile it ran at; this run's presets take this run's
            was = old.get("profiles", {})
            ran = {p: was.get(p, old.get("profile", "paper")) for p in old.get("presets", [])}
            ran.update({p: study.profile_of(p) for p in study.presets})
            if any(v != data["profile"] for v in ran.values()):  # mixed: the record's profile stays
                data["profile"] = old.get("profile", data["profile"])
            data["profiles"] = {p: v for p, v in ran.items() if v != data["profile"]}
        except (OSError, ValueError):
            pass
    from mixture.studies.registry import STUDIES

    if study.name in STUDIES:  # the registry's order of presets and arms, whatever order they were run in
        entry = STUDIES[study.name]
        rank = {a.name: i for i, a in enumerate(entry.arms)}
        data["arms"] = sorted(data["arms"], key=lambda a: rank.get(a["name"], len(rank)))
        order = {p: i for i, p in enumerate(entry.presets)}
        data["presets"] = sorted(data["presets"], key=lambda p: order.get(p, len(order)))
        crank = {(c.kind, c.arm): i for i, c in enumerate(entry.claims)}
        data["claims"] = sorted(data["claims"], key=lambda c: crank.get((c["kind"], c["arm"]), len(crank)))
        for c in data["claims"]:
            c["presets"] = sorted(c.get("presets", []), key=lambda p: order.get(p, len(order)))
    atomic_write_text(json.dumps(data, indent=2, sort_keys=True), path)
    return path


def run_study(study: Study, out: str | os.PathLike, *, parallel: int | None = None,
              address: str | None = None, archive: str | os.PathLike | None = None, log=print) -> dict:
    """Run every task of ``plan(study, out)`` on Ray and return ``{"done": [...], "failed": [...],
    "skipped": n}`` (each entry a task's result; a failure carries its error and log path).

    Args:
        parallel: tasks at once (default: this machine's cores over the study's threads, or with
            ``address`` as many as the cluster schedules).
        address: an existing Ray cluster (``ray.init(address=...)``); default: a local instance sized to
            ``parallel`` tasks.
        archive: a directory of finished runs' records (:mod:`mixture.studies.archive`): copied into ``out``
            first (those runs are skipped), and every finished task's records copied there as it ends.
    """
    from mixture.studies.archive import archive as copy_records

    out = Path(out)
    if archive is not None and any((Path(archive) / "studies").glob("*.json")):
        restored = copy_records(archive, out)["runs"]
        log(f"restored {len(restored)} finished runs' records from {archive}")
    check_budget(study, out)
    p = plan(study, out)
    record_study(study, out)
    todo = p.trials
    log(f"study {study.name}: {p.runs_total} runs ({len(study.presets)} presets x {len(study.arms)} arms x "
        f"{len(study.seeds)} seeds), {len(p.done)} done, {len(todo)} task{'s' if len(todo) != 1 else ''} "
        f"to run -> {out}")
    result = {"done": [], "failed": [], "skipped": len(p.done)}

    def keep() -> None:
        if archive is None:
            return
        try:  # a refused archive is reported; it never stops the driver (and Ray's running tasks with it)
            n = len(copy_records(out, archive)["runs"])
        except (InputError, OSError) as err:
            log(f"  NOT archived to {archive}: {err}")
            result.setdefault("archive_errors", []).append(str(err))
            return
        log(f"  archived {n} finished runs' records to {archive}")

    if not todo:
        keep()
        return result
    try:
        import ray
    except ImportError:
        raise InputError("mixture study run needs Ray: pip install 'mixture[ray]'") from None
    threads = max(t.threads for t in todo)
    cores = os.cpu_count() or 1
    if parallel is not None and parallel < 1:
        raise InputError(f"--parallel must be a positive integer; got {parallel}")
    started = False
    previous = None
    if not ray.is_initialized():
        kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=True, logging_level="ERROR")
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=max(threads, (parallel or max(1, cores // threads)) * threads), **kw)
        started = True
    # kill PID: shut Ray and its workers down too. Installed *after* ray.init, whose core worker replaces
    # the SIGTERM handler with one that aborts the driver (status 134, a stack dump, no ray.shutdown).
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _sigterm)
    limit = parallel or max(1, int(ray.cluster_resources().get("CPU", cores)) // threads)
    task = ray.remote(max_calls=1)(execute_trial)
    t0 = time.time()
    runs_left = sum(len(t.seeds) for t in todo)
    runs_done = 0
    queue = list(todo)
    running: dict = {}
    try:
        while queue or running:
            while queue and len(running) < limit:
                t = queue.pop(0)
                ref = task.options(num_cpus=t.threads).remote(t.to_dict())
                running[ref] = t
                log(f"  start {t.name} ({'resume' if t.resume else 'new'}; {t.threads} CPU; log {t.log})")
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                t = running.pop(ref)
                try:
                    r = ray.get(ref)
                except Exception as err:  # the worker died (killed, out of memory)
                    r = {"status": "failed", "trial": t.name, "log": str(t.log), "seeds": t.seeds,
                         "error": f"worker lost: {type(err).__name__}: {err}"}
                runs_done += len(t.seeds)
                elapsed = time.time() - t0
                eta = elapsed / runs_done * (runs_left - runs_done)
                head = (f"[{len(p.done) + runs_done}/{p.runs_total} runs, {_fmt_time(elapsed)} elapsed, "
                        f"ETA {_fmt_time(eta)}]")
                if r["status"] == "done":
                    from mixture.training.stats import iqm

                    v = r["episode_len_mean"]
                    vals = ", ".join(f"{x:.2f}" for x in v)
                    skipped = r.get("skipped") or []
                    log(f"{head} done {t.name}: episode_len {vals}"
                        + (f" (IQM {iqm(v):.2f})" if len(v) > 1 else "") + f" in {_fmt_time(r['wall_s'])}"
                        + (f" (seed {', '.join(map(str, skipped))} was finished meanwhile by another "
                           "process, not retrained)" if skipped else ""))
                    result["done"].append(r)
                    keep()
                else:
                    log(f"{head} FAILED {t.name}: {r['error']} (log: {r['log']})")
                    result["failed"].append(r)
    finally:
        if started:
            ray.shutdown()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return result


def _sigterm(signum, frame):
    raise KeyboardInterrupt("SIGTERM")
