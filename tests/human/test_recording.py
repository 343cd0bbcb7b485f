"""Recordings: every turn on disk as it happens; a killed game keeps every completed turn."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from gametools import play_auto, play_keys

from mixture.human import RecordingError, read_recording
from mixture.human.convert import convert_recordings, recording_to_transitions
from mixture.human.recording import RecordingWriter

ROOT = Path(__file__).resolve().parents[2]


def test_metadata_and_turn_records(tmp_path):
    game, _ = play_auto("easy", "withcomm", seed=1, out_dir=tmp_path, message="31")
    rec = read_recording(game.path)
    h = rec.header
    for key in ("participant", "level", "condition", "seed", "started_at", "preset", "spread_period_s",
                "score_rate", "initial_state", "agents"):
        assert key in h
    assert (h["level"], h["condition"], h["seed"], h["participant"]) == ("easy", "withcomm", 1, "anon")
    assert rec.complete and rec.end["outcome"] == game.outcome and "ended_at" in rec.end
    assert rec.end["final_score"] == pytest.approx(game.final_score)
    assert len(rec.turns) == game.turn and all(t["message"] == 8 for t in rec.turns)
    assert [s["n_spreads"] for s in rec.spreads] == list(range(1, game.n_spreads + 1))
    t = rec.turns[0]
    assert t["t_prompt"] <= t["t_message"] <= t["t_action"] and "score" in t and "state" in t


def test_every_record_is_fsynced(tmp_path, monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(fd), real(fd)))
    game, _ = play_keys(["enter"] * 6, "easy", "nocomm", seed=0, out_dir=tmp_path)
    n_lines = len(Path(game.path).read_text().splitlines())
    assert n_lines == 1 + 6  # header + 6 turns (no spread yet)
    assert len(calls) >= n_lines


def test_cut_last_line_is_dropped_but_corruption_is_refused(tmp_path):
    game, _ = play_keys(["enter"] * 4, "easy", "nocomm", seed=0, out_dir=tmp_path)
    game.close()
    p = Path(game.path)
    with open(p, "a") as f:
        f.write('{"type":"turn","turn":4,"rou')  # the game died while writing this line
    rec = read_recording(p)
    assert len(rec.turns) == 4 and rec.truncated_tail and not rec.complete
    lines = p.read_text().splitlines()
    lines[2] = lines[2][:-5]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match="line 3"):
        read_recording(p)
    with pytest.raises(FileExistsError):
        RecordingWriter(p)  # never overwrites


SCRIPT = textwrap.dedent("""
    import os, sys
    os.environ["SDL_VIDEODRIVER"] = "dummy"
    sys.path.insert(0, {tests!r})
    from mixture.human import FireCommanderGame
    from mixture.human.game import ScriptedKeys, run
    game = FireCommanderGame("easy", "withcomm", seed=7, out_dir={out!r}, participant="p01")
    # instructions; then per 5 keys two turns: message 3-2 + stay, wrong menu key (null) + stay
    keys = ["enter"] + ["3", "2", "enter", "left", "enter"] * 4
    run(game, script=ScriptedKeys(keys), fps=60)  # keeps running after the script, waiting for keys
""")


def test_killed_game_keeps_every_completed_turn(tmp_path):
    out = tmp_path / "rec"
    code = SCRIPT.format(tests=str(Path(__file__).parent), out=str(out))
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    # the script makes 8 complete turns, then the game waits for keys: kill it mid-game
    expected = 8
    deadline = time.time() + 40
    try:
        while time.time() < deadline:
            files = list(out.glob("*.jsonl")) if out.exists() else []
            lines = files[0].read_text().splitlines() if files else []
            if sum('"type":"turn"' in line for line in lines) >= expected:
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        else:
            pytest.fail("the scripted game did not record its turns in time")
        time.sleep(0.3)  # it is now idle, mid-game
        proc.send_signal(signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    rec = read_recording(files[0])
    assert not rec.complete and rec.outcome == "incomplete"
    assert len(rec.turns) == expected and rec.header["participant"] == "p01"
    assert [t["turn"] for t in rec.turns] == list(range(expected))
    for line in files[0].read_text().splitlines():
        json.loads(line)  # every line whole
    # the completed rounds convert (as an unfinished game)
    td, info = recording_to_transitions(rec)
    assert td.shape[0] == expected // 5 and info["dropped_turns"] == expected % 5
    assert bool(td["next", "truncated"][-1]) and not bool(td["next", "terminated"].any())
    with pytest.raises(ValueError, match="unfinished"):
        convert_recordings([out], level="easy")
    data, _ = convert_recordings([out], level="easy", include_incomplete=True)
    assert data.shape[0] == expected // 5

