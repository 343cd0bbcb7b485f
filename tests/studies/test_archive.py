"""``mixture study archive``: a study's finished runs, without checkpoints, copied to a directory from which a
fresh study directory skips them and reports them as the original did."""

import json

import pytest
from test_report import _study, fake_run

from mixture.errors import InputError
from mixture.studies import plan, run_study, select
from mixture.studies.archive import archive
from mixture.studies.report import report
from mixture.studies.runner import record_study
from mixture.training.checkpoint import atomic_save


def _original(tmp_path):
    study = _study()
    src = tmp_path / "src"
    for seed in range(3):
        d = fake_run(src, study, "fc-5x5", "ours", seed, [40.0, 20.0, 12.0, 10.0 + seed])
        atomic_save({"weights": 1}, d / "checkpoints" / "last.pt")
    fake_run(src, study, "fc-5x5", "base", 0, [40, 30, 25, 20.0])
    fake_run(src, study, "fc-5x5", "base", 1, [40, 30, 25, 99.0], iterations=1)  # interrupted
    atomic_save({"weights": 1}, src / "fc-5x5" / "base" / "seed_1" / "checkpoints" / "last.pt")
    (src / "fc-5x5" / "ours" / "summary.json").write_text(json.dumps({"seeds": [0, 1, 2]}))  # a group's
    record = {"seeds": [0, 1, 2], "wall_s": 9}
    (src / "fc-5x5" / "ours" / "train_seeds0-2.json").write_text(json.dumps(record))
    (src / "fc-5x5" / "ours" / "train_seeds0-2.log").write_text("progress\n")
    record_study(study, src)
    return study, src


def test_archive_copies_finished_runs_records_and_a_fresh_directory_skips_and_reports_them(tmp_path):
    study, src = _original(tmp_path)
    kept = tmp_path / "kept"
    res = archive(src, kept)
    assert sorted(res["runs"]) == [("fc-5x5", "base", 0)] + [("fc-5x5", "ours", s) for s in range(3)]
    assert res["unfinished"] == [("fc-5x5", "base", 1)]
    files = sorted(str(p.relative_to(kept)) for p in kept.rglob("*") if p.is_file())
    # 4 runs x (config, summary, metrics), the group's summary and wall time, the study record; no
    # checkpoint, no log, nothing of the interrupted run
    assert len(files) == 4 * 3 + 2 + 1 and res["files"] == len(files)
    assert not any("checkpoints" in f or f.endswith(".log") or "base/seed_1" in f for f in files)
    fresh = tmp_path / "fresh"
    archive(kept, fresh)  # back onto a fresh machine
    p = plan(study, fresh)
    assert sorted(p.done) == sorted(res["runs"])
    assert {(t.arm, tuple(t.seeds)) for t in p.trials} == {("base", (1, 2)), ("twin", (0, 1, 2))}
    a = report(src, tmp_path / "rep_a", [study], plots=False)
    b = report(fresh, tmp_path / "rep_b", plots=False)  # the study as recorded in the archive
    assert a["tables"]["synthetic"] == b["tables"]["synthetic"]
    assert (tmp_path / "rep_a" / "curves.csv").read_text() == (tmp_path / "rep_b" / "curves.csv").read_text()


def test_archive_refuses_a_destination_run_of_another_configuration_before_copying(tmp_path):
    study, src = _original(tmp_path)
    dest = tmp_path / "dest"
    d = fake_run(dest, study, "fc-5x5", "base", 0, [40, 30, 25, 20.0])
    cfg = json.loads((d / "config.json").read_text())
    cfg["lr"] = 0.5
    (d / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(InputError, match=r"another configuration: lr 0.5"):
        archive(src, dest)
    assert not (dest / "fc-5x5" / "ours").exists() and not (dest / "studies").exists()
    with pytest.raises(InputError, match="holds no study"):
        archive(tmp_path / "nothing", dest)
    with pytest.raises(InputError, match="same directory"):
        archive(src, src)


def test_the_cli_archives_and_says_what_it_left(tmp_path, capsys):
    from mixture.cli import main

    _, src = _original(tmp_path)
    assert main(["study", "archive", str(src), "--to", str(tmp_path / "kept")]) == 0
    out = capsys.readouterr().out
    assert "archived 4 finished runs (15 files)" in out and "left 1 unfinished runs" in out


def test_run_study_with_an_archive_restores_it_first_and_keeps_what_is_done(tmp_path):
    study, src = _original(tmp_path)
    kept = tmp_path / "kept"
    archive(src, kept)
    ours = select(study, arms=["ours"])  # all three seeds finished in the archive: nothing to train, no Ray
    lines = []
    result = run_study(ours, tmp_path / "fresh", archive=kept, log=lines.append)
    assert result == {"done": [], "failed": [], "skipped": 3}
    assert lines[0] == f"restored 4 finished runs' records from {kept}"
    assert "3 runs (1 presets x 1 arms x 3 seeds), 3 done, 0 tasks to run" in lines[1]
    assert (tmp_path / "fresh" / "fc-5x5" / "ours" / "seed_2" / "metrics.csv").read_text() == (
        src / "fc-5x5" / "ours" / "seed_2" / "metrics.csv").read_text()
    new = tmp_path / "new_archive"  # not there yet: nothing to restore; the finished runs are kept in it
    run_study(ours, src, archive=new, log=lines.append)
    assert sorted(p.name for p in (new / "fc-5x5" / "ours" / "seed_0").iterdir()) == [
        "config.json", "metrics.csv", "summary.json"]


def test_a_study_run_one_preset_at_a_time_records_each_claim_on_every_preset_it_ran(tmp_path):
    # fig8 judges "MIM does not hurt PP and PCP" on pp-5x5 and pcp-5x5: run (recorded) one preset at a time,
    # in any order, the record must hold the registry's claims, not only the last selection's
    from mixture.studies.registry import STUDIES

    full = STUDIES["fig8"]
    for preset in ("pcp-5x5", "fc-5x5", "pp-5x5", "pcp-5x5"):
        path = record_study(select(full, presets=[preset]), tmp_path)
    data = json.loads(path.read_text())
    assert data["claims"] == json.loads(json.dumps(full.to_dict()))["claims"]
    assert data["presets"] == list(full.presets)


def test_a_refused_archive_is_reported_and_does_not_stop_the_driver(tmp_path, monkeypatch):
    """Archiving a finished task's records can be refused (a run of another configuration in the archive):
    the driver says so and goes on (an exception there ended it, and Ray's running tasks with it)."""
    import sys

    archive_mod = sys.modules["mixture.studies.archive"]  # (mixture.studies.archive is also the function)
    study, src = _original(tmp_path)
    ours = select(study, arms=["ours"])
    calls = []

    def refusing(src_dir, dest_dir):  # keeping the records in the archive is refused
        calls.append(dest_dir)
        raise InputError("kept/fc-5x5/ours/seed_0 holds a run of another configuration: lr 0.5")

    monkeypatch.setattr(archive_mod, "archive", refusing)
    lines = []
    result = run_study(ours, src, archive=tmp_path / "kept", log=lines.append)
    why = "kept/fc-5x5/ours/seed_0 holds a run of another configuration: lr 0.5"
    assert result["archive_errors"] == [why]
    assert calls == [tmp_path / "kept"]
    assert any(line.startswith(f"  NOT archived to {tmp_path / 'kept'}: ") for line in lines)


def test_archive_leaves_an_unfinished_groups_wall_time_behind(tmp_path):
    """A group's wall-time record is its task's: copied with an unfinished group, a fresh machine's restart of
    that group would add its time to the lost attempt's."""
    study, src = _original(tmp_path)
    record = {"seeds": [1, 2], "wall_s": 5}
    (src / "fc-5x5" / "base" / "train_seeds1-2.json").write_text(json.dumps(record))  # seed 1 interrupted
    kept = tmp_path / "kept"
    archive(src, kept)
    assert (kept / "fc-5x5" / "ours" / "train_seeds0-2.json").exists()  # a finished group's is kept
    assert (kept / "fc-5x5" / "base" / "seed_0" / "summary.json").exists()
    assert not (kept / "fc-5x5" / "base" / "train_seeds1-2.json").exists()
