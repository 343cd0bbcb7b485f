"""Keep a study's finished runs across machines: copy their small records, never their checkpoints.

A study directory (``mixture study run --out DIR``) lives on one machine, and most of its bytes are
checkpoints. What a report and a later ``mixture study run`` need of a *finished* run is small::

    studies/<study>.json                    the studies as run
    <preset>/<arm>/seed_<k>/config.json     the run's configuration (checked before a run is skipped)
    <preset>/<arm>/seed_<k>/summary.json    its final values; "done" when it reports the whole budget
    <preset>/<arm>/seed_<k>/metrics.csv     its curve
    <preset>/<arm>/seed_<k>/train.json      its task's wall time (the ETA of ``mixture study show``)
    <preset>/<arm>/summary.json             a group's IQM and CI, when its seeds trained together
    <preset>/<arm>/train_seeds*.json        a group task's wall time (only when all its seeds are done)

:func:`archive` copies exactly that for every finished run of ``src`` into ``dest`` (a directory under
git, say). Copying back, ``archive(dest, fresh)``, gives a fresh machine a study directory in which
``mixture study run`` skips those runs and ``mixture study report`` reads them. Unfinished runs are never
copied: without their checkpoints they could not resume, and a fresh one starts from scratch either way.
"""

from __future__ import annotations

import json
from pathlib import Path

from mixture.errors import InputError
from mixture.training.checkpoint import atomic_write_text

RUN_FILES = ("config.json", "summary.json", "metrics.csv", "train.json")


def _copy(src: Path, dst: Path) -> None:
    """Copy one (text) record atomically."""
    atomic_write_text(src.read_text(), dst)


def archive(src: str | Path, dest: str | Path) -> dict:
    """Copy the records of every finished run of the studies recorded in ``src`` into ``dest``.

    A run already in ``dest`` is replaced only by the same configuration: a ``dest`` run directory that holds
    another configuration is refused (its differing fields named) before anything is copied. The studies'
    records are merged into ``dest/studies/`` as ``mixture study run`` merges them.

    Returns:
        ``{"runs": [(preset, arm, seed), ...], "files": n, "unfinished": [(preset, arm, seed), ...]}``.
    """
    from mixture.studies.report import load_recorded
    from mixture.studies.runner import check_budget, check_same_run, record_study, run_done, trial_config

    src, dest = Path(src), Path(dest)
    if src.resolve() == dest.resolve():
        raise InputError(f"archive: the source and the destination are the same directory ({src})")
    studies = load_recorded(src)
    for study in studies:  # before anything is copied: a record of another budget there is refused
        check_budget(study, dest)
    runs: list[tuple[str, str, int]] = []
    unfinished: list[tuple[str, str, int]] = []
    for study in studies:
        for preset in study.presets:
            for arm in study.arms:
                for seed in study.seeds:
                    d = src / preset / arm.name / f"seed_{seed}"
                    key = (preset, arm.name, seed)
                    if key in runs or key in unfinished:
                        continue
                    cfg = trial_config(study, preset, arm, seed, d)
                    if run_done(cfg, d):
                        check_same_run(cfg, d)
                        check_same_run(cfg, dest / preset / arm.name / f"seed_{seed}")
                        runs.append(key)
                    elif d.exists():
                        unfinished.append(key)
    files = 0
    arm_dirs = set()
    for preset, arm, seed in runs:
        for name in RUN_FILES:
            f = src / preset / arm / f"seed_{seed}" / name
            if f.exists():
                _copy(f, dest / preset / arm / f"seed_{seed}" / name)
                files += 1
        arm_dirs.add((preset, arm))
    for preset, arm in sorted(arm_dirs):
        group = src / preset / arm / "summary.json"
        records = []
        for f in sorted((src / preset / arm).glob("train_seeds*.json")):
            try:
                seeds = json.loads(f.read_text()).get("seeds", [])
            except ValueError:
                continue
            if seeds and all((preset, arm, int(s)) in runs for s in seeds):  # an unfinished group's time
                records.append(f)  # would be added to by its fresh start: it stays behind with its run
        if group.exists():
            seeds = json.loads(group.read_text()).get("seeds", [])
            if all((preset, arm, int(s)) in runs for s in seeds):  # a group: only when all of it is done
                records.append(group)
        for f in records:
            _copy(f, dest / preset / arm / f.name)
            files += 1
    for study in studies:
        record_study(study, dest)
        files += 1
    return {"runs": runs, "files": files, "unfinished": unfinished}
