"""The game: scripted key sequences to a win and to a loss, the score, the controls, the message menu."""

from __future__ import annotations

import pytest
from gametools import play_auto, play_keys

from mixture.human import FireCommanderGame, ManualClock, read_recording
from mixture.human._state import load_state
from mixture.human.game import ScriptedKeys, run
from mixture.human.messages import NULL_MESSAGE
from mixture.human.score import Score


def test_scripted_easy_game_is_won(tmp_path):
    game, keys = play_auto("easy", "nocomm", seed=1, out_dir=tmp_path / "a")
    assert game.outcome == "win" and game.final_score >= 50
    assert not game.burning() and game.n_spreads >= 1
    # The same key sequence, fed through the pygame loop (headless) one key per frame with the same timing,
    # plays the same game: same turns, same spreads, same final score.
    clock = ManualClock()
    replayed = FireCommanderGame("easy", "nocomm", seed=1, clock=clock, out_dir=tmp_path / "b",
                                 instructions=False)
    clock.advance(0.4)
    run(replayed, script=ScriptedKeys(keys), fps=0, max_frames=len(keys),
        on_frame=lambda g, v: clock.advance(0.4))
    assert replayed.outcome == "win"
    assert replayed.final_score == pytest.approx(game.final_score)
    a, b = read_recording(game.path), read_recording(replayed.path)
    assert [t["state"] for t in a.turns] == [t["state"] for t in b.turns]
    assert a.end["final_score"] == pytest.approx(b.end["final_score"]) and b.end["outcome"] == "win"


def test_scripted_easy_game_is_lost(tmp_path):
    # Nobody moves: the fire spreads, the score falls below 50, the game ends by itself.
    game, clock = play_keys(["enter"] * 400, "easy", "nocomm", seed=2, out_dir=tmp_path, dt=1.0)
    assert game.outcome == "loss" and game.final_score < 50
    rec = read_recording(game.path)
    assert rec.end["outcome"] == "loss" and rec.end["final_score"] < 50
    # the loss ended the round: no turn after it
    assert rec.turns[-1]["t_action"] <= rec.end["t_end"] and len(rec.turns) < 400
    # the final score is Section 3.5 applied to what happened
    burning = sum(s["n_burning"] for s in rec.spreads)
    expected = 100 - 0.2 * rec.end["t_end"] - 0.2 * burning + 0.2 * rec.end["score_terms"]["found"]
    assert rec.end["final_score"] == pytest.approx(expected)


def test_score_unit():
    s = Score(rate=0.2, t0=10.0)
    assert s.value(10.0) == 100.0
    s.found(13.0)
    s.spread_tick(15.0, 2)
    s.extinguisher(16.0)
    s.killed(16.0, 1)
    # 100 - 0.2 * 7.5 s - 0.2 * 2 existing + 0.2 found + 0.5 killed - 0.1 extinguisher
    assert s.value(17.5) == pytest.approx(98.7)
    assert not s.lost(17.5) and s.lost(10.0 + (98.7 - 50) / 0.2 + 7.5 + 0.01)


def _designed_game(tmp_path, condition="nocomm"):
    """Easy map; Q1 (2,2) sees the fire at (3,3), another fire at (6,6) unseen; no live fire front, so the
    spreads change nothing and the score can be computed by hand."""
    clock = ManualClock()
    game = FireCommanderGame("easy", condition, seed=0, clock=clock, out_dir=tmp_path)  # instructions
    load_state(game.env, {"x": [2, 7, 0, 3, 0], "y": [2, 4, 7, 2, 0], "burning": [3 * 8 + 3, 6 * 8 + 6],
                          "fronts": [[3, 3, False]], "num_extinguished": 0, "known": []})
    return game, clock


def test_score_after_known_events_equals_hand_computation(tmp_path):
    game, clock = _designed_game(tmp_path)
    game.handle_key("enter")  # leave the instructions at t=0: Q1 sees (3,3): found +0.2
    assert game.known == {27} and game.score_value(0.0) == pytest.approx(100.2)
    plan = [(1.0, "enter"),   # Q1 stays
            (2.0, "down"),    # Q2 -> (7,5): sees (6,6): found +0.2
            (3.0, "enter"),   # Q3
            (4.0, "down"),    # R1 -> (3,3), onto the found fire
            (4.5, "ctrl"),    # R2 at (0,0): no found fire here: refused, not charged, still R2's turn
            (4.6, "enter"),   # R2 stays
            # spread tick at t=5: 2 existing firespots: -0.4
            (5.5, "enter"), (6.0, "enter"), (6.5, "enter"),
            (7.0, "ctrl")]    # R1 puts out (3,3): +0.5 killed, -0.1 extinguisher
    for t, key in plan:
        clock.t = t
        game.handle_key(key)
    assert game.known == {54} and game.burning() == {54}
    assert game.turn == 9 and game.score.n_extinguisher == 1
    hand = 100 - 0.2 * 7.0 + 0.2 + 0.2 - 0.2 * 2 + 0.5 - 0.1
    assert game.score_value(7.0) == pytest.approx(hand) == pytest.approx(99.0)
    rec_turns = game.history
    assert rec_turns[-1]["score"] == pytest.approx(99.0)
    assert rec_turns[-1]["events"] == {"found": 0, "killed": 1, "extinguisher": 1}
    clock.t = 10.5  # second tick at t=10: 1 existing firespot: -0.2
    game.update()
    assert game.score_value() == pytest.approx(100 - 0.2 * 10.5 + 0.4 - 0.4 + 0.4 - 0.2) == \
        pytest.approx(98.1)
    # put out the last fire: R2 (at (0,0)) is far; let R1 walk to (6,6) and extinguish -> win
    game.handle_key("enter")  # R2
    for key in ["enter", "enter", "enter", "right", "enter"] * 3 + ["enter", "enter", "enter", "down",
                                                                    "enter"] * 3:
        game.handle_key(key)
    assert game.agent_cell(3) == (6, 6)
    for key in ["enter", "enter", "enter", "ctrl"]:
        game.handle_key(key)
    assert game.outcome == "win" and game.final_score == pytest.approx(98.1 + 0.4)


def test_controls(tmp_path):
    game, clock = _designed_game(tmp_path)
    game.handle_key("enter")
    clock.t = 0.5
    game.handle_key("ctrl")  # a quadcopter cannot extinguish
    assert game.turn == 0 and "Only ground robots" in game.hint
    game.handle_key("other:a")
    assert game.turn == 0
    game.handle_key("enter")  # Q1
    game.handle_key("right")  # Q2 at x=7: off the map, refused
    assert game.turn == 1 and "leave the map" in game.hint
    game.handle_key("up")  # Q2 -> (7,3)
    assert game.agent_cell(1) == (7, 3) and game.current == 2
    # the found fire stays marked when its viewer leaves; hidden fires are not marked
    game.handle_key("enter")  # Q3
    game.handle_key("enter")  # R1
    game.handle_key("enter")  # R2
    game.handle_key("left")  # Q1 -> (1,2): (3,3) leaves its view
    assert 27 not in game.visible_cells() and 27 in game.known and 54 not in game.known
    game.handle_key("escape")
    assert game.outcome == "quit" and game.closed
    assert read_recording(game.path).end["outcome"] == "quit"


def test_current_robot_and_turn_rotation():
    game, _ = play_keys(["enter"] * 7, "easy", "nocomm", seed=3)
    assert game.turn == 7 and game.current == 2 and game.round == 1
    assert [t["agent"] for t in game.history] == [0, 1, 2, 3, 4, 0, 1]


def test_wrong_key_in_menu_records_null(tmp_path):
    keys = ["left", "enter",        # wrong key in the menu (an arrow) -> null; then the move
            "9", "enter",           # not an option -> null
            "3", "up", "enter",     # option 3 then a wrong quadrant key -> null
            "7", "enter",           # previous statement incorrect -> 24
            "2", "4", "enter",      # option 2, quadrant 4 -> (2-1)*4 + 3 = 7
            "8", "enter"]           # null
    game, _ = play_keys(keys, "easy", "withcomm", seed=4, out_dir=tmp_path)
    rec = read_recording(game.path)
    null = NULL_MESSAGE
    assert [t["message"] for t in rec.turns] == [null, null, null, 24, 7, null]
    assert [t["action"] for t in rec.turns] == [4] * 6  # the wrong menu key did not move the robot
    assert rec.turns[0]["message_keys"] == ["left"] and rec.turns[2]["message_keys"] == ["3", "up"]


def test_fire_spreads_on_wall_clock_also_in_menu():
    clock = ManualClock()
    game = FireCommanderGame("easy", "withcomm", seed=5, clock=clock, instructions=False, spread_period_s=5.0)
    assert game.phase == "menu"
    clock.advance(5.0 * 3 + 0.1)
    game.update()
    assert game.n_spreads == 3 and game.phase == "menu"
    assert game.score_value() < 100 - 0.2 * 15


def test_levels_match_table_2():
    from mixture.human.levels import LEVELS

    rows = {name: (lv.config.map_size, 2 * lv.config.vision + 1, lv.config.teams["perception"],
                   lv.config.teams["action"], lv.config.n_targets) for name, lv in LEVELS.items()}
    assert rows == {"practice": (8, 3, 3, 2, 1), "easy": (8, 3, 3, 2, 1), "moderate": (10, 3, 2, 2, 5),
                    "hard": (20, 5, 4, 6, 10)}
    for name in ("moderate", "hard"):
        game = FireCommanderGame(name, "nocomm", seed=0, clock=ManualClock(), instructions=False)
        assert len(game.burning()) == LEVELS[name].config.n_targets and game.A == sum(
            LEVELS[name].config.teams.values())


def test_an_infinite_spread_period_is_refused_before_a_recording_is_opened(tmp_path):
    for period in (float("inf"), float("nan"), 0.0):
        with pytest.raises(ValueError, match="spread period must be a finite number of seconds > 0"):
            FireCommanderGame("easy", "nocomm", seed=1, spread_period_s=period, out_dir=tmp_path,
                              instructions=False)
    assert list(tmp_path.iterdir()) == []


def test_bad_arguments():
    with pytest.raises(ValueError, match="condition"):
        FireCommanderGame("easy", "chat")
    with pytest.raises(ValueError, match="level"):
        FireCommanderGame("impossible", "nocomm")
