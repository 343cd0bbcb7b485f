"""``benchmarks/human_study.py`` on a tiny budget: synthetic participants -> datasets -> training -> table,
and a rerun continues (skips what is done) instead of starting over."""

from __future__ import annotations

import json
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def test_study_pipeline_runs_and_resumes(tmp_path, capsys):
    sys.path.insert(0, str(BENCH))
    try:
        import human_study
    finally:
        sys.path.remove(str(BENCH))
    argv = ["--out", str(tmp_path), "--levels", "easy", "--conditions", "nocomm", "withcomm",
            "--methods", "bc-dc", "nc-ma-gail", "--seeds", "0", "--participants", "2", "--iterations", "1",
            "--bc-epochs", "1", "--num-envs", "8", "--frames-per-batch", "128",
            "--segments-per-minibatch", "4", "--width", "16", "--train-eval-episodes", "4",
            "--eval-episodes", "4"]
    assert human_study.main(argv) == 0
    res = json.loads((tmp_path / "results.json").read_text())
    assert [(r["condition"], r["method"]) for r in res["table"]] == [
        ("nocomm", "bc-dc"), ("nocomm", "nc-ma-gail"), ("withcomm", "bc-dc"), ("withcomm", "nc-ma-gail")]
    assert res["synthetic"] and all(d["games"] == 2 for d in res["datasets"].values())
    for r in res["table"]:  # one seed: the CI is over the evaluation's episodes, around the mean
        assert r["ci95"][0] <= r["iqm"] <= r["ci95"][1] and r["per_seed"] == [r["iqm"]]
    cfg = json.loads((tmp_path / "runs" / "easy_withcomm_nc-ma-gail_s0" / "config.json").read_text())
    assert cfg["env_overrides"] == {"comm_size": 26, "null_message": True}
    recordings = sorted(p.name for p in (tmp_path / "recordings").rglob("*.jsonl"))
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("summary.json")}
    capsys.readouterr()
    assert human_study.main(argv) == 0  # the same command again: nothing is redone
    assert sorted(p.name for p in (tmp_path / "recordings").rglob("*.jsonl")) == recordings
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("summary.json")} == mtimes
    assert "| easy | withcomm | nc-ma-gail |" in (tmp_path / "results.md").read_text()
    # one condition again (cached): the other condition's rows stay in the table, its own are rewritten
    before = json.loads((tmp_path / "results.json").read_text())
    argv_one = list(argv)
    argv_one[argv_one.index("withcomm")] = "--seed"  # "--conditions nocomm --seed 0": nocomm only
    argv_one.insert(argv_one.index("--seed") + 1, "0")
    assert human_study.main(argv_one) == 0
    after = json.loads((tmp_path / "results.json").read_text())
    assert after["table"] == before["table"] and after["runs"] == before["runs"]
    assert "--conditions nocomm --seed 0" in after["command"]
    assert after["commands"] == [before["command"], after["command"]]  # both invocations named
    assert "| easy | withcomm | nc-ma-gail |" in (tmp_path / "results.md").read_text()


def test_a_recording_killed_mid_game_is_played_again(tmp_path):
    """A simulation killed before its end record (the study stopped mid-game) must not count as played: the
    rerun sets the file aside and plays the participant again, so the dataset holds every game."""
    import argparse

    sys.path.insert(0, str(BENCH))
    try:
        import human_study
    finally:
        sys.path.remove(str(BENCH))
    from mixture.human.recording import read_recording

    args = argparse.Namespace(recordings=None, participants=2, key_interval=0.6, noise=0.1, seed=0)
    folder = human_study.stage_recordings(args, "easy", "nocomm", tmp_path, lambda msg: None)
    first = sorted(folder.glob("sim01_*.jsonl"))
    assert len(first) == 1 and read_recording(first[0]).complete
    whole = read_recording(first[0])
    lines = first[0].read_text().splitlines(keepends=True)
    first[0].write_text("".join(lines[:-1]))  # killed before the end record
    assert not read_recording(first[0]).complete
    other = sorted(folder.glob("sim02_*.jsonl"))
    mtime = other[0].stat().st_mtime_ns
    human_study.stage_recordings(args, "easy", "nocomm", tmp_path, lambda msg: None)
    again = sorted(folder.glob("sim01_*.jsonl"))
    assert len(again) == 1 and read_recording(again[0]).complete
    assert [t["turn"] for t in read_recording(again[0]).turns] == [t["turn"] for t in whole.turns]
    assert read_recording(again[0]).end["outcome"] == whole.end["outcome"]
    assert len(list(folder.glob("sim01_*.jsonl.unfinished"))) == 1  # set aside, not lost
    assert other[0].stat().st_mtime_ns == mtime  # the finished game is not played again
