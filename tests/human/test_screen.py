"""What the game's window shows (headless, SDL's dummy driver): names, the turn arrow, labels, fires under
robots, the score's meaning, the menu, the message list, the end numbers, resizing."""

from __future__ import annotations

import math
import re

import pytest
from gametools import play_keys

from mixture.human import FireCommanderGame, ManualClock, read_recording
from mixture.human._state import load_state
from mixture.human.score import format_score

pygame = pytest.importorskip("pygame")

from mixture.human.game import COLORS, GameView, ScriptedKeys, run  # noqa: E402


def _view(game, **kw):
    view = GameView(game, display=False, **kw)
    view.draw()
    return view


def _texts(view) -> list[str]:
    return [t for t, _ in view.texts]


def _designed(level="easy", condition="nocomm", state=None, **kw):
    clock = ManualClock()
    game = FireCommanderGame(level, condition, seed=0, clock=clock, **kw)
    if state is not None:
        load_state(game.env, state)
    game.handle_key("enter")  # leave the instructions
    return game, clock


EASY = {"x": [2, 7, 0, 3, 0], "y": [2, 4, 7, 2, 0], "burning": [3 * 8 + 3, 6 * 8 + 6],
        "fronts": [[3, 3, False]], "num_extinguished": 0, "known": []}


def test_quadrants_and_robots_have_different_names():
    game, _ = _designed(state=EASY)
    texts = _texts(_view(game))
    assert [t for t in texts if t.startswith("quadrant ")][:4] == [f"quadrant {q}" for q in (1, 2, 3, 4)]
    # Q.. and R.. name robots only: the easy team is 3 quadcopters and 2 ground robots
    names = {t for t in texts if re.fullmatch(r"[QR]\d+", t)}
    assert names == {"Q1", "Q2", "Q3", "R1", "R2"}


def _inside(points, rect) -> bool:
    return all(rect.left <= x <= rect.right and rect.top <= y <= rect.bottom for x, y in points)


def test_turn_arrow_is_in_the_current_robots_own_cell():
    # Q1 at (2,2), R1 at (2,3) right below it, Q2 and Q3 share (5,5)
    state = {"x": [2, 5, 5, 2, 0], "y": [2, 5, 5, 3, 0], "burning": [7 * 8 + 7], "fronts": [[7, 7, False]],
             "num_extinguished": 0, "known": []}
    game, _ = _designed(state=state)
    view = GameView(game, display=False)
    seen = []
    for _ in range(4):  # Q1, Q2, Q3 (sharing a cell), R1
        view.draw()
        a = game.current
        x, y = game.agent_cell(a)
        cell = view.cell_rect(x, y)
        assert _inside(view.arrow, cell), (a, view.arrow, cell)
        mates = [b for b in range(game.A) if game.agent_cell(b) == (x, y)]
        slot = view.slots(mates, cell)[mates.index(a)]
        assert _inside(view.arrow, slot)  # and in its own share of a shared cell
        seen.append(a)
        game.handle_key("enter")
    assert seen == [0, 1, 2, 3]
    # the cell above R1 is Q1's: R1's arrow must not be drawn there (it was)
    q1 = view.cell_rect(2, 2)
    game.current = 3
    view.draw()
    assert not any(q1.collidepoint(p) and p[1] < q1.bottom for p in view.arrow)


def test_labels_on_the_20x20_map_are_outlined_and_big_enough():
    game, _ = _designed("hard")
    view = _view(game)
    assert view.cs >= 34  # cells of 34 px (30 before)
    labels = [(t, r) for t, r in view.texts if re.fullmatch(r"[QR]\d+", t)]
    assert len(labels) == 10
    surf = view.surface
    for text, rect in labels:
        assert rect.height >= 11, text
        # white letters with a dark outline: both in the label's box, whatever the background
        px = [tuple(surf.get_at((x, y)))[:3] for x in range(rect.left, rect.right)
              for y in range(rect.top, rect.bottom)]
        assert any(sum(p) > 700 for p in px) and any(sum(p) < 120 for p in px), text


def _fire_pixels(view, rect) -> int:
    fire = COLORS["fire"]
    return sum(tuple(view.surface.get_at((x, y)))[:3] == fire for x in range(rect.left, rect.right)
               for y in range(rect.top, rect.bottom))


def test_a_robot_on_a_fire_does_not_hide_it():
    # R1 stands on the found fire at (2,3), in Q1's view; the found fire at (4,3) (Q2's view) has no robot
    state = {"x": [2, 4, 7, 2, 0], "y": [2, 2, 6, 3, 7], "burning": [3 * 8 + 2, 3 * 8 + 4],
             "fronts": [[2, 3, False]], "num_extinguished": 0, "known": []}
    game, _ = _designed(state=state)
    assert game.known == {26, 28}
    view = _view(game)
    assert [cell for cell, _ in view.fire_badges] == [(2, 3)]  # a badge on R1's cell only
    badge = view.fire_badges[0][1]
    assert view.cell_rect(2, 3).contains(badge) and badge.width >= view.cs // 3
    # the badge is a whole fire icon, drawn over the robot: as many fire pixels as the icon drawn alone
    alone = GameView(game, display=False)
    alone.surface = pygame.Surface(badge.size, 0, 32)
    alone._fire(pygame.Rect((0, 0), badge.size), COLORS["fire"])
    icon = _fire_pixels(alone, pygame.Rect((0, 0), badge.size))
    assert icon > 30 and _fire_pixels(view, badge) == icon


def test_the_score_is_explained_on_screen_and_red_near_50():
    game, clock = _designed(state=EASY)
    texts = _texts(_view(game))
    assert "the round is lost below 50" in texts and any("falls with time" in t for t in texts)
    clock.t = 5.0 * (100 - 58)  # the time term alone takes the score to ~58 (below the red mark of 60)
    game.score.n_found = 0
    game.next_tick = math.inf  # no spreads: only the time term
    view = _view(game)
    texts = _texts(view)
    assert "red: close to 50!" in texts
    score = next(r for t, r in view.texts if t.startswith("Score "))
    colors = {tuple(view.surface.get_at((x, score.centery)))[:3] for x in range(score.left, score.right)}
    assert COLORS["bad"] in colors


def test_the_menu_keeps_controls_and_last_messages_on_screen():
    game, _ = _designed(state=EASY, condition="withcomm")
    for k in ("1", "2", "enter"):  # Q1 says "I see fire in quadrant 2" and stays
        game.handle_key(k)
    assert game.phase == "menu"
    texts = _texts(_view(game))
    assert "Choose its message:" in texts
    assert any(t.startswith("Arrow keys: move") for t in texts) and "Last messages:" in texts
    assert "Q1: fire in quadrant 2" in texts


def test_every_last_message_fits_on_the_hard_panel():
    game, _ = _designed("hard", "withcomm")
    game.last_messages = [20 + a % 4 for a in range(game.A)]  # the longest option for all 10 robots
    view = _view(game)
    panel = view.panel_rect
    for text, rect in view.texts:
        if rect.left >= panel.left:
            assert panel.contains(rect), (text, rect, panel)
    lines = [t for t in _texts(view) if re.match(r"[QR]\d+: ", t)]
    assert [t.split(":")[0] for t in lines] == [f"Q{i}" for i in range(1, 5)] + [f"R{i}" for i in range(1, 7)]


def test_format_score_rounds_down():
    assert format_score(49.99) == "49.9" and format_score(49.999999) == "49.9"
    assert format_score(100 - 0.2 * 6.5 - 0.1 + 0.1) == "98.7"  # 98.69999999999999 in floats
    assert format_score(50.0) == "50.0" and format_score(49.996, 2) == "49.99"


def test_loss_screen_numbers_agree(tmp_path):
    game, _ = play_keys(["enter"] * 400, "easy", "nocomm", seed=2, out_dir=tmp_path, dt=1.0)
    assert game.outcome == "loss" and game.final_score < 50
    texts = _texts(_view(game))
    shown = math.floor(game.final_score * 10) / 10  # rounded down by hand
    assert f"Final score {shown:.1f}" in texts and "Your score dropped below 50: game over." in texts
    rec = read_recording(game.path)
    rounds = -(-len(rec.turns) // 5)  # rounds begun, 5 robots
    assert rec.end["n_rounds"] == rounds and rec.end["n_complete_rounds"] == len(rec.turns) // 5
    assert any(t.endswith(f"moves in {rounds} rounds") for t in texts)


def test_enter_closes_the_end_screen():
    clock = ManualClock()
    game = FireCommanderGame("easy", "nocomm", seed=2, clock=clock, instructions=False)
    while game.phase != "over":  # nobody moves: the round is lost
        clock.advance(1.0)
        game.handle_key("enter")
    assert not game.closed
    game.handle_key("enter")
    assert game.closed


def test_a_resized_window_is_scaled_and_the_game_goes_on(tmp_path):
    clock = ManualClock()
    game = FireCommanderGame("easy", "nocomm", seed=1, clock=clock, out_dir=tmp_path, instructions=False)
    view = GameView(game)
    sizes = {3: (700, 500), 6: (1200, 780)}
    shown = {}

    def on_frame(g, v):
        clock.advance(0.4)
        n = len(shown) + 1
        if n in sizes:  # what a window manager does: it resizes the window, an event follows
            pygame.event.post(pygame.event.Event(pygame.VIDEORESIZE, size=sizes[n], w=sizes[n][0],
                                                 h=sizes[n][1]))
        win = pygame.display.get_surface()
        shown[n] = (win.get_size(), len({tuple(win.get_at((x, y)))[:3] for x in range(0, win.get_width(), 37)
                                         for y in range(0, win.get_height(), 37)}))

    keys = ["enter"] * 8 + ["escape"]
    run(game, script=ScriptedKeys(keys), view=view, fps=0, max_frames=len(keys), on_frame=on_frame)
    assert view.resizes == 2
    assert shown[4][0] == (700, 500) and shown[8][0] == (1200, 780)
    assert all(colors > 10 for _, colors in shown.values())  # a drawn picture in every size
    assert game.turn == 8 and game.outcome == "quit"  # Esc, the last key, quit the game
    rec = read_recording(game.path)
    assert len(rec.turns) == 8 and rec.end["outcome"] == "quit"


def test_a_failing_window_keeps_the_recording(tmp_path, monkeypatch):
    clock = ManualClock()
    game = FireCommanderGame("easy", "nocomm", seed=1, clock=clock, out_dir=tmp_path, instructions=False)
    view = GameView(game)
    calls = {"n": 0}
    real = view.draw

    def draw(now=None):
        calls["n"] += 1
        if calls["n"] == 3:
            raise pygame.error("Unsupported pixel format")
        return real(now)

    monkeypatch.setattr(view, "draw", draw)
    with pytest.raises(pygame.error, match="pixel format"):
        run(game, script=ScriptedKeys(["enter"] * 5), view=view, fps=0,
            on_frame=lambda g, v: clock.advance(1))
    rec = read_recording(game.path)
    assert len(rec.turns) == 3 and rec.end["outcome"] == "quit"
    assert "Unsupported pixel format" in rec.end["error"]
