"""The fair synthetic participant: it sees only the screen, keeps its key interval, slips at its noise level,
and writes ordinary recordings (``simulate``, ``mixture simulate``, ``mixture play --autopilot``)."""

from __future__ import annotations

import copy

import pytest

from mixture.cli import main
from mixture.human import FireCommanderGame, ManualClock, read_recording
from mixture.human.autopilot import FairPlayer, participant_ids, screen_of, simulate
from mixture.human.convert import convert_recordings


def _midgame(level="easy", condition="nocomm", seed=4, keys=12):
    clock = ManualClock()
    game = FireCommanderGame(level, condition, seed=seed, clock=clock, instructions=False)
    player = FairPlayer(seed=1)
    for _ in range(keys):
        clock.advance(0.6)
        game.handle_key(player.key(screen_of(game)))
    return game, player


@pytest.mark.parametrize("condition", ["nocomm", "withcomm"])
def test_hidden_fires_change_nothing_the_player_sees_or_does(condition):
    game, player = _midgame("moderate", condition)
    assert game.playing
    before = screen_of(game)
    twin = copy.deepcopy(player)
    hidden = sorted(set(range(game.N * game.N)) - game.known - game.visible_cells() - game.burning())
    assert len(hidden) > 20
    game.env.target[0, hidden[:20]] = True  # 20 more burning cells, none of them in view
    after = screen_of(game)
    assert after == before
    assert player.key(before) == twin.key(after)
    # ... while a fire that comes into view is on the screen
    seen = sorted(game.visible_cells() - game.known)
    game.env.target[0, seen[0]] = True
    game._reveal(game.clock())
    assert screen_of(game).known == before.known | {seen[0]}


def test_the_screen_is_built_from_what_is_drawn():
    game, _ = _midgame()
    s = screen_of(game)
    assert s.known == frozenset(game.known) and s.visible == frozenset(game.visible_cells())
    assert s.positions == tuple(game.agent_cell(a) for a in range(game.A)) and s.current == game.current
    assert s.spread_period_s == game.level.spread_period_s == 5.0  # easy noComm


def test_one_key_per_interval(tmp_path):
    game = simulate("easy", "nocomm", key_interval_s=0.7, seed=3, out_dir=tmp_path)
    rec = read_recording(game.path)
    assert rec.header["player"] == {"kind": "autopilot", "policy": "fair", "key_interval_s": 0.7,
                                    "noise": 0.0, "seed": 0}
    # a noComm turn is one key unless a move was refused: turn k is pressed at a multiple of 0.7 s,
    # after at least k + 1 keys
    for k, t in enumerate(rec.turns):
        presses = t["t_action"] / 0.7
        assert presses == pytest.approx(round(presses)) and round(presses) >= k + 1
    assert rec.end["outcome"] in ("win", "loss")


def test_withcomm_turns_take_a_message_then_a_move(tmp_path):
    game = simulate("easy", "withcomm", key_interval_s=0.5, seed=2, out_dir=tmp_path)
    rec = read_recording(game.path)
    for t in rec.turns:
        keys = t["message_keys"]
        assert keys in (["8"], ["7"]) or (len(keys) == 2 and keys[0] in "123456" and keys[1] in "1234")
        assert t["t_action"] - t["t_message"] == pytest.approx(0.5)  # the move is the key after the message
    messages = {t["message"] for t in rec.turns}
    assert len(messages) > 2  # it says things, not only Null


def test_noise_is_the_share_of_random_keys():
    game, _ = _midgame()
    s = screen_of(game)
    calm = [FairPlayer(0.0, seed=i).key(s) for i in range(200)]
    assert len(set(calm)) == 1  # without noise the choice depends on the screen only
    keys = [FairPlayer(1.0, seed=i).key(s) for i in range(600)]
    allowed = {"up", "right", "down", "left", "enter"}
    if s.groups[s.current] == "action":
        allowed.add("ctrl")
    assert set(keys) == allowed
    half = [FairPlayer(0.5, seed=i).key(s) for i in range(2000)]
    # with p = 0.5 a key is random, and a random key equals the planned one 1 time in |allowed|
    expect = 0.5 + 0.5 / len(allowed)
    assert abs(half.count(calm[0]) / len(half) - expect) < 0.04
    with pytest.raises(ValueError, match="noise must be a probability"):
        FairPlayer(1.5)


def test_synthetic_recordings_convert_like_any_other(tmp_path):
    for i in range(2):
        simulate("easy", "withcomm", seed=10 + i, player_seed=i, participant=f"sim{i}", out_dir=tmp_path)
    td, meta = convert_recordings([tmp_path], tmp_path / "ds")
    assert len(meta["human"]["recordings"]) == 2 and ("perception", "message") in td.keys(True)


def test_simulate_command(tmp_path, capsys):
    assert participant_ids(3) == ["sim01", "sim02", "sim03"] and participant_ids(120)[0] == "sim001"
    assert main(["simulate", "--level", "easy", "--mode", "nocomm", "--participants", "3", "--out",
                 str(tmp_path), "--key-interval", "0.6", "--noise", "0.05", "--seed", "7"]) == 0
    out = capsys.readouterr().out
    files = sorted(tmp_path.glob("*.jsonl"))
    assert [f.name.split("_")[0] for f in files] == ["sim01", "sim02", "sim03"]
    heads = [read_recording(f).header for f in files]
    assert [h["seed"] for h in heads] == [7, 8, 9] and {h["player"]["noise"] for h in heads} == {0.05}
    assert "3 games" in out
    assert main(["simulate", "--level", "easy", "--mode", "nocomm", "--out", str(tmp_path),
                 "--key-interval", "0"]) == 2
    assert "key_interval_s must be > 0" in capsys.readouterr().err


def test_play_autopilot_in_the_window(tmp_path, capsys):
    pytest.importorskip("pygame")
    code = main(["play", "--participant", "bot", "--level", "practice", "--mode", "nocomm", "--out",
                 str(tmp_path), "--autopilot", "--key-interval", "0.01", "--fps", "200", "--seed", "1"])
    assert code == 0
    rec = read_recording(next(tmp_path.glob("*.jsonl")))
    assert rec.end["outcome"] == "win" and rec.header["player"]["kind"] == "autopilot"
    assert "outcome=win" in capsys.readouterr().out
