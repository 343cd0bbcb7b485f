"""``mixture demos``: generate, save, print the episode statistics."""

from __future__ import annotations

import re

from mixture.cli import main
from mixture.data import demo_metadata, episode_lengths, load_demos


def test_cli_demos_writes_a_loadable_dataset(tmp_path, capsys):
    out = tmp_path / "pcp"
    rc = main(["demos", "pcp-5x5", "--timesteps", "150", "--seed", "2", "--out", str(out),
               "--comm-size", "26", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    m = re.search(r"episodes=(\d+) transitions=(\d+) episode_length=([\d.]+) ± ([\d.]+)", text)
    assert m, text
    td = load_demos(out)
    lengths = episode_lengths(td).double()
    assert int(m.group(1)) == lengths.numel() and int(m.group(2)) == td.shape[0] >= 150
    assert abs(float(m.group(3)) - float(lengths.mean())) < 1e-3
    assert abs(float(m.group(4)) - float(lengths.std(unbiased=False))) < 1e-3
    meta = demo_metadata(td)
    assert meta["preset"] == "pcp-5x5" and meta["seed"] == 2 and meta["comm_size"] == 26


def test_cli_demos_refuses_existing_out(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["demos", "pp-5x5", "--timesteps", "50", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["demos", "pp-5x5", "--timesteps", "50", "--out", str(out), "--no-progress"]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["demos", "pp-9x9", "--timesteps", "50", "--out", str(tmp_path / "x")]) == 2
    assert "unknown preset" in capsys.readouterr().err


def test_cli_demos_refuses_a_non_demo_out_before_generating(tmp_path, capsys, monkeypatch):
    """--overwrite onto a directory that is not a demo set is refused before minutes of generating."""
    import mixture.data as data

    out = tmp_path / "results"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    calls = []
    monkeypatch.setattr(data, "generate_demos", lambda *a, **k: calls.append(a))
    assert main(["demos", "pp-5x5", "--timesteps", "50", "--out", str(out), "--overwrite",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "not a mixture demo set" in err and calls == []
    assert (out / "notes.txt").read_text() == "mine"
    assert main(["demos", "pp-5x5", "--timesteps", "50", "--out", str(out), "--no-progress"]) == 2
    assert "pass --overwrite to replace it" in capsys.readouterr().err and calls == []
