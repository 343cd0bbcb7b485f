"""A study task as a Ray worker runs it (``execute_trial``, here in-process, the trainer replaced by a fake):
runs another driver finished after the plan was made are not retrained, and two tasks that cover the same
run directory (a solo task and a group task of the same seed) never train it at once."""

from __future__ import annotations

import fcntl
import json
import os

import pytest

from mixture.studies.registry import Arm, Study
from mixture.studies.runner import execute_trial, plan, total_iterations, trial_config


def _study(group="always"):
    return Study("tiny", ("pp-5x5",), (Arm("a", "mixture"),), seeds=(0, 1), group=group,
                 overrides={"iterations": 2, "num_envs": 8, "frames_per_batch": 128})


def _finish(study, out, seed, value):
    """What another driver leaves: a finished run directory of ``seed``."""
    d = out / "pp-5x5" / "a" / f"seed_{seed}"
    d.mkdir(parents=True, exist_ok=True)
    cfg = trial_config(study, "pp-5x5", study.arm("a"), seed, d)
    (d / "config.json").write_text(cfg.to_json())
    (d / "metrics.csv").write_text("iteration,frames,episode_len_mean\n0,128,30.0\n1,256,20.0\n")
    summary = {"iterations": total_iterations(cfg), "episode_len_mean": value}
    (d / "summary.json").write_text(json.dumps(summary))
    return d


@pytest.fixture
def trainers(monkeypatch):
    """Replace the trainer: record how it is built and write each seed's summary as a finished run would."""
    import mixture.training.trainer as trainer_mod

    calls = []

    class FakeTrainer:
        def __init__(self, cfg, out, seeds=None, log=print):
            self.cfg, self.out, self.seeds = cfg, out, seeds
            calls.append({"out": out, "seed": cfg.seed, "seeds": seeds})

        def run(self, resume=False):
            calls[-1]["resume"] = resume
            dirs = [self.out / f"seed_{s}" for s in self.seeds] if self.seeds else [self.out]
            for d in dirs:
                d.mkdir(parents=True, exist_ok=True)
                (d / "summary.json").write_text(json.dumps({"iterations": 2, "episode_len_mean": 11.0}))
            return {}

    monkeypatch.setattr(trainer_mod, "Trainer", FakeTrainer)
    return calls


def test_a_queued_group_does_not_retrain_runs_finished_meanwhile(tmp_path, trainers):
    study = _study()
    (task,) = plan(study, tmp_path).trials  # a fresh group of seeds 0 and 1, planned now ...
    assert task.group and not task.resume and task.seeds == [0, 1]
    before = {s: _finish(study, tmp_path, s, 9.0 + s) for s in (0, 1)}  # ... both finished by another driver
    metrics = {s: (d / "metrics.csv").read_text() for s, d in before.items()}
    r = execute_trial(task.to_dict())
    assert r["status"] == "done" and r["skipped"] == [0, 1] and r["episode_len_mean"] == [9.0, 10.0]
    assert trainers == []  # nothing trained
    assert all((d / "metrics.csv").read_text() == metrics[s] for s, d in before.items())


def test_a_queued_group_trains_only_the_seed_left(tmp_path, trainers):
    study = _study()
    (task,) = plan(study, tmp_path).trials
    _finish(study, tmp_path, 0, 9.0)
    r = execute_trial(task.to_dict())
    assert r["status"] == "done" and r["skipped"] == [0] and r["episode_len_mean"] == [9.0, 11.0]
    # seed 1 alone, as a solo run in its own directory (a group of one would write the arm's group files)
    seed_1 = tmp_path / "pp-5x5" / "a" / "seed_1"
    assert trainers == [{"out": seed_1, "seed": 1, "seeds": None, "resume": True}]


def test_a_run_directory_in_training_is_not_trained_by_a_second_task(tmp_path, trainers):
    # a group task of seeds 0, 1 holds seed_0's lock (as it would while training); a solo task of seed 0
    # planned by another driver locks a different task log, but not the run directory
    study = _study(group="never")
    solo = next(t for t in plan(study, tmp_path).trials if t.seeds == [0])
    seed_dir = tmp_path / "pp-5x5" / "a" / "seed_0"
    seed_dir.mkdir(parents=True)
    held = os.open(seed_dir, os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
    r = execute_trial(solo.to_dict())
    os.close(held)
    assert r["status"] == "failed" and "is locked" in r["error"] and str(seed_dir) in r["error"]
    assert trainers == []
    r = execute_trial(solo.to_dict())  # once it is released, the task runs
    assert r["status"] == "done" and trainers[0]["out"] == seed_dir


def test_recording_a_study_waits_for_another_drivers_record(tmp_path):
    """Two drivers on one directory record their studies one at a time (a lock on OUT/studies): an
    unlocked read-merge-write could lose the other driver's presets or seeds."""
    import threading
    import time

    from mixture.studies.runner import record_study

    study = _study()
    (tmp_path / "studies").mkdir()
    done = threading.Event()
    held = os.open(tmp_path / "studies", os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX)  # another driver is recording
    worker = threading.Thread(target=lambda: (record_study(study, tmp_path), done.set()))
    worker.start()
    time.sleep(0.5)
    assert not done.is_set() and not (tmp_path / "studies" / "tiny.json").exists()
    os.close(held)
    worker.join(10)
    assert done.is_set() and json.loads((tmp_path / "studies" / "tiny.json").read_text())["seeds"] == [0, 1]
