"""The replay window's keys and frames, and the converter's batch policy (one rule for unusable
recordings)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from gametools import play_auto

from mixture.cli import main
from mixture.human import FireCommanderGame, ManualClock, RecordingError, read_recording
from mixture.human.convert import convert_recordings
from mixture.human.game import ScriptedKeys
from mixture.human.replay import REPLAY_KEYS, ReplayGame, ReplayKeys, frames_of, replay


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec")
    game, _ = play_auto("easy", "withcomm", seed=2, out_dir=out, message="31")
    return game


def test_enter_on_the_last_frame_closes_the_replay(recorded):
    keys = ReplayKeys(ReplayGame(read_recording(recorded.path)))
    g = keys.game
    assert keys.handle("enter") and g.index == 1  # Enter is "next frame" ...
    assert keys.handle("other:end") and g.index == len(g.frames) - 1
    assert g.outcome == "win"  # the end frame, with its overlay
    assert not keys.handle("enter")  # ... and closes the replay on the last frame, as the overlay says
    pytest.importorskip("pygame")
    n = replay(recorded.path, script=ScriptedKeys(["right", "other:end", "enter"]), max_frames=50)
    assert n == len(g.frames)  # the window closed on the third key (before max_frames)


def test_the_replay_panel_lists_the_replay_keys(recorded):
    pytest.importorskip("pygame")
    from mixture.human.replay import REPLAY_END_HINT, replay_view

    game = ReplayGame(read_recording(recorded.path))
    view = replay_view(game, display=False)  # the view of the window and of --png
    view.draw()
    texts = [t for t, _ in view.texts]
    assert all(line in texts for line in REPLAY_KEYS)
    assert not any("Ctrl" in t for t in texts)  # not the game's controls
    game.show(len(game.frames) - 1)
    view.draw()
    assert REPLAY_END_HINT in [t for t, _ in view.texts]


def test_a_killed_games_last_spreads_are_frames(tmp_path):
    clock = ManualClock()
    game = FireCommanderGame("easy", "nocomm", seed=3, clock=clock, out_dir=tmp_path, instructions=False)
    for _ in range(7):
        clock.advance(0.5)
        game.handle_key("enter")
    clock.advance(2 * game.level.spread_period_s)  # two spreads after the last turn, then the game dies
    game.update()
    game.close()  # no end record: as after kill -9
    lines = [json.loads(x) for x in Path(game.path).read_text().splitlines()]
    kinds = [x["type"] for x in lines]
    assert "end" not in kinds and kinds[-2:] == ["spread", "spread"]
    frames = frames_of(read_recording(game.path))
    assert len(frames) == 1 + kinds.count("turn") + kinds.count("spread")  # the start + one per event
    assert "did not finish" in frames[-1]["caption"] and "spreads" in frames[-1]["caption"]


def _tamper(src: Path, dst: Path) -> Path:
    lines = src.read_text().splitlines()
    for i, line in enumerate(lines):
        obj = json.loads(line)
        if obj["type"] == "turn" and obj["action"] == 4 and obj["group"] == "perception":
            obj["action"] = 1 if obj["state"]["x"][obj["agent"]] == 0 else 3  # a move that never happened
            lines[i] = json.dumps(obj)
            break
    dst.write_text("\n".join(lines) + "\n")
    return dst


def test_one_rule_for_unusable_recordings(tmp_path, capsys):
    folder = tmp_path / "rec"
    good, _ = play_auto("easy", "nocomm", seed=1, out_dir=folder)
    _tamper(Path(good.path), folder / "b_tampered.jsonl")
    (folder / "c_broken.jsonl").write_text("not json\n")
    td, meta = convert_recordings([folder])
    why = {s["file"]: s["why"] for s in meta["human"]["skipped"]}
    assert why["b_tampered.jsonl"].startswith("inconsistent")
    assert why["c_broken.jsonl"].startswith("unreadable")
    assert [r["file"] for r in meta["human"]["recordings"]] == [Path(good.path).name]
    # the command line reports both and converts the rest
    assert main(["convert-recordings", str(folder), "--out", str(tmp_path / "ds")]) == 0
    out = capsys.readouterr().out
    assert "skipped b_tampered.jsonl: inconsistent" in out and "skipped c_broken.jsonl: unreadable" in out
    # --strict stops at the first one, whichever kind
    with pytest.raises(RecordingError, match="inconsistent"):
        convert_recordings([folder / "b_tampered.jsonl", Path(good.path)], strict=True)
    with pytest.raises(RecordingError, match="not JSON"):
        convert_recordings([folder], strict=True)
    assert main(["convert-recordings", str(folder), "--out", str(tmp_path / "ds2"), "--strict"]) == 2


def test_an_existing_output_names_the_flag(tmp_path, capsys):
    folder = tmp_path / "rec"
    play_auto("easy", "nocomm", seed=1, out_dir=folder)
    assert main(["convert-recordings", str(folder), "--out", str(tmp_path / "ds")]) == 0
    capsys.readouterr()
    assert main(["convert-recordings", str(folder), "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err
    assert "pass --overwrite to replace it" in err and "overwrite=True" not in err
    assert main(["convert-recordings", str(folder), "--out", str(tmp_path / "ds"), "--overwrite"]) == 0


def _damage(src: Path, dst: Path, kind: str, edit) -> Path:
    """``dst``: ``src`` with ``edit(obj)`` applied to its first record of type ``kind`` (valid JSON still)."""
    lines = src.read_text().splitlines()
    for i, line in enumerate(lines):
        obj = json.loads(line)
        if obj["type"] == kind:
            edit(obj)
            lines[i] = json.dumps(obj)
            break
    dst.write_text("\n".join(lines) + "\n")
    return dst


@pytest.mark.parametrize("kind, edit, why", [
    ("header", lambda o: o.update(format_version="1a"), "field 'format_version' must be a JSON int"),
    ("header", lambda o: o.pop("level"), "field 'level' must be a JSON str; got missing"),
    ("header", lambda o: o.update(level="Easy"), "level 'Easy' / condition 'withcomm'; allowed: levels"),
    ("turn", lambda o: o.pop("state"), "field 'state' must be a JSON dict; got missing"),
    ("turn", lambda o: o.update(action="5"), "field 'action' must be a JSON int; got '5'"),
    ("end", lambda o: o["final_state"].pop("known"), "field 'final_state' lacks its 'known' cells"),
    ("turn", lambda o: o.update(message=99), "the replay fails"),  # out of the 26 messages: the env refuses
])
def test_a_damaged_recording_beside_a_good_one_is_skipped_and_named(recorded, tmp_path, kind, edit, why):
    """Valid JSON with a field missing, of another type or out of range: that file is skipped and reported
    (``--strict``: raised, naming it), the good one is converted; never a bare KeyError for the batch."""
    good = Path(recorded.path)
    bad = _damage(good, tmp_path / "bad.jsonl", kind, edit)
    td, meta = convert_recordings([good, bad])
    skipped = {s["file"]: s["why"] for s in meta["human"]["skipped"]}
    assert list(skipped) == ["bad.jsonl"] and why in skipped["bad.jsonl"]
    assert [r["file"] for r in meta["human"]["recordings"]] == [good.name]
    with pytest.raises(RecordingError, match="bad.jsonl"):
        convert_recordings([good, bad], strict=True)


def test_an_unknown_level_or_condition_is_refused_with_the_allowed_ones(recorded):
    with pytest.raises(ValueError, match="unknown level 'Easy'; allowed: practice, easy"):
        convert_recordings([recorded.path], level="Easy")
    with pytest.raises(ValueError, match="unknown condition 'comm'; allowed: nocomm, withcomm"):
        convert_recordings([recorded.path], condition="comm")
