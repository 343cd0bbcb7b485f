"""A tiny study (1 preset x 2 arms x 2 seeds) on a local Ray instance: killed mid-run (kill -9 of every
process of its session), then run again: the finished arm is not recomputed, the interrupted one resumes
from its checkpoint, and a failing arm is reported with its log without stopping the others."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

STUDY = """
name = "tiny"
presets = ["pp-5x5"]
seeds = [0, 1]
[overrides]
num_envs = 8
frames_per_batch = 128
eval_every = 1
eval_episodes = 4
demo_timesteps = 300
segments_per_minibatch = 4
checkpoint_every = 1
[[arms]]
name = "short"
algo = "mixture"
overrides = { iterations = 2 }
[[arms]]
name = "long"
algo = "nc-ma-gail"
overrides = { iterations = 12 }
[[arms]]
name = "broken"
algo = "mixture"
overrides = { iterations = 2, demos = "no-such-demos.td" }
[[claims]]
kind = "beats-all"
arm = "short"
against = ["long"]
"""


def _cmd(study, out):
    return [sys.executable, "-m", "mixture.cli", "study", "run", str(study), "--out", str(out),
            "--parallel", "1"]


def _kill_session(sid: int) -> None:
    """SIGKILL every process of session ``sid`` and wait until none is left running. Killing the process
    group is not enough: Ray's raylet starts each worker in a process group of its own (same session), and
    that worker only notices its raylet's death a moment later — on a fast machine long enough to finish
    the arm it was training."""
    os.killpg(sid, signal.SIGKILL)  # driver, raylet, GCS (without /proc, all that is killed)
    deadline = time.time() + 30
    while True:
        alive = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue  # exited meanwhile
            if int(fields[3]) == sid and fields[0] != "Z":  # fields: state, ppid, pgrp, session, ...
                alive.append(int(stat.parent.name))
        if not alive:
            return
        assert time.time() < deadline, f"processes of session {sid} still alive: {alive}"
        for pid in alive:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.1)


def _rows(path: Path) -> int:
    return max(0, len(path.read_text().splitlines()) - 1) if path.exists() else 0


@pytest.mark.heavy
def test_a_killed_study_resumes_without_recomputing_finished_runs(tmp_path):
    study = tmp_path / "tiny.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(_cmd(study, out), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)
    long_metrics = out / "pp-5x5" / "long" / "seed_0" / "metrics.csv"
    deadline = time.time() + 150
    while _rows(long_metrics) < 4 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()[0]  # still running: the long arm is mid-way
    _kill_session(proc.pid)  # the driver, Ray and its workers (the driver leads the session)
    first = proc.communicate()[0]
    assert "done pp-5x5/short seeds 0,1" in first, first
    short = out / "pp-5x5" / "short"
    stamps = {p: p.stat().st_mtime_ns for p in short.rglob("*") if p.is_file()}
    assert not (out / "pp-5x5" / "long" / "seed_0" / "summary.json").exists()
    time.sleep(1.0)

    kept = tmp_path / "kept"  # the finished runs' records, kept as each task ends
    again = subprocess.run(_cmd(study, out) + ["--archive", str(kept)], capture_output=True, text=True,
                           env=env, timeout=240)
    log = again.stdout + again.stderr
    assert again.returncode == 1, log  # the broken arm failed (again): reported, not fatal to the others
    assert "6 runs (1 presets x 3 arms x 2 seeds), 2 done" in log, log
    assert "start pp-5x5/short" not in log  # finished: not recomputed
    assert {p: p.stat().st_mtime_ns for p in short.rglob("*") if p.is_file()} == stamps
    assert "start pp-5x5/long seeds 0,1 (resume" in log and "done pp-5x5/long seeds 0,1" in log
    train_log = (out / "pp-5x5" / "long" / "train_seeds0-1.log").read_text()
    assert "resumed from" in train_log and "at iteration 0" not in train_log
    assert "FAILED pp-5x5/broken seeds 0,1" in log and "train_seeds0-1.log" in log
    assert "no-such-demos.td" in (out / "pp-5x5" / "broken" / "train_seeds0-1.log").read_text()
    for arm in ("short", "long"):
        for seed in (0, 1):
            summary = json.loads((out / "pp-5x5" / arm / f"seed_{seed}" / "summary.json").read_text())
            assert summary["iterations"] == (2 if arm == "short" else 12)
            assert _rows(out / "pp-5x5" / arm / f"seed_{seed}" / "metrics.csv") == summary["iterations"] + 1

    assert "archived 4 finished runs' records" in log, log
    assert sorted(str(p.relative_to(kept)) for p in kept.rglob("seed_*/*")) == [
        f"pp-5x5/{arm}/seed_{s}/{f}" for arm in ("long", "short") for s in (0, 1)
        for f in ("config.json", "metrics.csv", "summary.json")]

    rep = subprocess.run([sys.executable, "-m", "mixture.cli", "study", "report", str(out), "--no-plots"],
                         capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    md = (out / "report" / "report.md").read_text()
    assert "| pp-5x5 |" in md and "beats-all" in md


@pytest.mark.heavy
def test_sigterm_to_the_driver_shuts_ray_down_and_says_how_to_resume(tmp_path):
    """`kill PID` of `mixture study run` (docs/studies.md): the driver shuts its Ray instance down — the
    training worker stops, no abort (status 134) — and its last line says how to resume. Seen here before
    the fix: Ray's core worker had replaced the driver's SIGTERM handler, which then never ran."""
    study = tmp_path / "tiny.toml"
    study.write_text(STUDY.split("[[arms]]")[0] + '[[arms]]\nname = "long"\nalgo = "nc-ma-gail"\n'
                     "overrides = { iterations = 1000 }\n")
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(_cmd(study, out), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)
    metrics = out / "pp-5x5" / "long" / "seed_0" / "metrics.csv"
    try:
        deadline = time.time() + 150
        while _rows(metrics) < 3 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()[0]  # training
        proc.send_signal(signal.SIGTERM)  # the driver only, as `kill PID` does
        log = proc.communicate(timeout=60)[0]
        assert proc.returncode == 130, (proc.returncode, log)
        assert "Ray was shut down; run the same command again to resume" in log, log
        assert "SIGTERM received" not in log  # Ray's abort handler did not run
        rows = _rows(metrics)
        time.sleep(3.0)
        assert _rows(metrics) == rows  # the worker is gone: nothing trains on
        assert rows < 1001
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
