"""The command line (``mixture play`` / ``replay`` / ``convert-recordings``), headless drawing, no-pygame."""

from __future__ import annotations

import sys

import pytest
from gametools import play_auto

from mixture.cli import build_parser, main
from mixture.data import load_demos
from mixture.envs import make


def test_parser_has_the_commands():
    parser = build_parser()
    args = parser.parse_args(["play", "--participant", "p7", "--level", "hard", "--mode", "withcomm",
                              "--out", "x", "--seed", "3"])
    got = (args.participant, args.level, args.mode, args.out, args.seed)
    assert got == ("p7", "hard", "withcomm", "x", 3)
    with pytest.raises(SystemExit):
        parser.parse_args(["play", "--participant", "p", "--level", "extreme", "--mode", "nocomm",
                           "--out", "x"])
    assert parser.parse_args(["replay", "f.jsonl", "--ascii"]).ascii
    assert parser.parse_args(["convert-recordings", "a", "b", "--out", "d"]).paths == ["a", "b"]


def test_convert_and_replay_commands(tmp_path, capsys):
    rec_dir = tmp_path / "rec"
    game, _ = play_auto("easy", "withcomm", seed=2, out_dir=rec_dir, message="52")
    assert main(["convert-recordings", str(rec_dir), "--out", str(tmp_path / "ds"), "--level", "easy"]) == 0
    assert "1 games" in capsys.readouterr().out
    td = load_demos(tmp_path / "ds", make("fc-human-easy", comm_size=26, null_message=True))
    assert (td["perception", "message"] == 17).all()  # option 5, quadrant 2
    assert main(["replay", str(game.path), "--ascii"]) == 0
    text = capsys.readouterr().out
    assert "turn 1 (round 1): Quadcopter 1" in text and "Need a quadcopter to search quadrant 2." in text
    assert main(["replay", str(game.path), "--png", str(tmp_path / "frames")]) == 0
    frames = sorted((tmp_path / "frames").glob("*.png"))
    assert len(frames) == 2 + game.turn + game.n_spreads  # start, every spread and turn, end
    assert main(["convert-recordings", str(tmp_path / "nothing"), "--out", str(tmp_path / "d2")]) == 2


def test_missing_pygame_is_a_clear_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "pygame", None)  # "import pygame" now raises ImportError
    code = main(["play", "--participant", "p", "--level", "easy", "--mode", "nocomm", "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    assert "needs pygame" in err and "mixture[ui]" in err


def test_headless_screens_of_both_modes(tmp_path):
    from mixture.human.screenshots import make_screenshots

    pygame = pytest.importorskip("pygame")
    for path in make_screenshots(tmp_path):
        img = pygame.image.load(str(path))
        assert img.get_width() > 900 and img.get_height() >= 600
        colors = {tuple(img.get_at((x, y)))[:3] for x in range(0, img.get_width(), 23)
                  for y in range(0, img.get_height(), 23)}
        assert len(colors) > 10  # a drawn screen, not a blank one


def test_convert_overwrite_onto_a_non_dataset_is_refused_before_replaying(tmp_path, capsys, monkeypatch):
    import mixture.human.convert as conv

    rec_dir = tmp_path / "rec"
    play_auto("easy", "withcomm", seed=2, out_dir=rec_dir, message="52")
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.jsonl").write_text("{}\n")
    monkeypatch.setattr(conv, "convert_recordings", lambda *a, **k: pytest.fail("replayed first"))
    assert main(["convert-recordings", str(rec_dir), "--out", str(other), "--overwrite"]) == 2
    assert "not a mixture demo set" in capsys.readouterr().err


def test_play_refuses_a_frame_rate_below_one(tmp_path, capsys):
    assert main(["play", "--participant", "p", "--level", "easy", "--mode", "nocomm", "--out", str(tmp_path),
                 "--fps", "0"]) == 2
    assert "--fps must be a positive integer" in capsys.readouterr().err
