"""Recording -> dataset -> ``load_demos``; the converted observations are the env's for the same states."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from gametools import play_auto

from mixture.data import DatasetError, episode_lengths, load_demos
from mixture.envs import make
from mixture.human import FireCommanderGame, ManualClock, RecordingError, read_recording
from mixture.human.autopilot import autopilot_keys
from mixture.human.convert import convert_recordings

A = 5  # easy: 3 quadcopters + 2 ground robots


@pytest.fixture(scope="module")
def games(tmp_path_factory):
    out = tmp_path_factory.mktemp("recordings")
    played = {}
    for cond, seeds in (("nocomm", (1, 2)), ("withcomm", (1, 3))):
        for seed in seeds:
            game, _ = play_auto("easy", cond, seed=seed, out_dir=out, message="11")
            played[(cond, seed)] = read_recording(game.path)
    # a practice round and a game of another level in the same folder
    play_auto("practice", "nocomm", seed=4, out_dir=out)
    play_auto("moderate", "nocomm", seed=4, out_dir=out, max_keys=40)
    return out, played


def _round_actions(rec, key="action", pad=4):
    rows = []
    for r in range(-(-len(rec.turns) // A)):
        row = [pad] * A
        for t in rec.turns[r * A:(r + 1) * A]:
            row[t["agent"]] = t[key]
        rows.append(row)
    return rows


@pytest.mark.parametrize("cond", ["nocomm", "withcomm"])
def test_round_trip_load_demos(games, tmp_path, cond):
    folder, played = games
    out = tmp_path / f"ds_{cond}"
    td, meta = convert_recordings([folder], out, level="easy", condition=cond)
    comm = {"comm_size": 26, "null_message": True} if cond == "withcomm" else {}
    loaded = load_demos(out, make("fc-human-easy", **comm))  # the training env accepts it
    assert loaded.shape == td.shape
    recs = [r for (c, _), r in sorted(played.items()) if c == cond]
    recs.sort(key=lambda r: str(r.path))
    assert episode_lengths(loaded).tolist() == [-(-len(r.turns) // A) for r in recs]
    acts = torch.cat([loaded["perception", "action"], loaded["action", "action"]], dim=1)
    expected = sum((_round_actions(r) for r in recs), [])
    assert acts.tolist() == expected
    if cond == "withcomm":
        msgs = torch.cat([loaded["perception", "message"], loaded["action", "message"]], dim=1)
        assert msgs.tolist() == sum((_round_actions(r, "message", 25) for r in recs), [])
    else:
        assert ("perception", "message") not in loaded.keys(True)
    starts = torch.cumsum(episode_lengths(loaded), 0) - episode_lengths(loaded)
    assert loaded["is_init"].squeeze(-1).nonzero().squeeze(-1).tolist() == starts.tolist()
    ends = torch.cumsum(episode_lengths(loaded), 0) - 1
    won = torch.tensor([r.outcome == "win" for r in recs])
    assert loaded["next", "terminated"].squeeze(-1)[ends].tolist() == won.tolist()
    assert loaded["next", "done"].squeeze(-1).sum() == len(recs)
    assert meta["expert"]["name"] == "human" and meta["preset"] == "fc-human-easy"
    assert [Path(s["file"]).name for s in meta["human"]["recordings"]] == [Path(r.path).name for r in recs]
    # a dataset for the other condition's env is refused
    other = {} if cond == "withcomm" else {"comm_size": 26, "null_message": True}
    with pytest.raises(DatasetError):
        load_demos(out, make("fc-human-easy", **other))


def test_selection_errors(games, tmp_path):
    folder, _ = games
    with pytest.raises(ValueError, match="several presets"):
        convert_recordings([folder], include_incomplete=True)
    with pytest.raises(ValueError, match="both conditions"):
        convert_recordings([folder], level="easy")
    td, meta = convert_recordings([folder], level="easy", condition="nocomm", include_practice=True)
    assert len(meta["human"]["recordings"]) == 3  # two easy games + the practice round (same map)


def test_observations_equal_an_env_rollout(tmp_path):
    """Spreads only between rounds: then the game's rounds are env steps, and the dataset must equal an
    independent rollout of the env (observations with incoming messages, rewards, flags)."""
    clock = ManualClock()
    game = FireCommanderGame("easy", "withcomm", seed=6, clock=clock, out_dir=tmp_path, instructions=False)
    spreads_at_round = []
    while game.playing:
        if game.current == 0:
            clock.advance(game.level.spread_period_s)  # exactly one spread before each round
            game.update()
            spreads_at_round.append(game.n_spreads)
        for k in autopilot_keys(game, message=str(1 + game.turn % 8) + "2"):
            game.handle_key(k)
    assert game.outcome == "win" and game.n_spreads >= 3
    rec = read_recording(game.path)
    td, _ = convert_recordings([tmp_path], level="easy", condition="withcomm")
    env = make("fc-human-easy", num_envs=1, seed=6, fire_propagation_period=None, comm_size=26,
               null_message=True, max_steps=1000)
    obs = env.reset()
    applied = 0
    for r in range(td.shape[0]):
        while applied < spreads_at_round[r]:
            env.spread()
            applied += 1
        step = td[r : r + 1].select(*[(g, k) for g in env.groups for k in ("action", "message")])
        out = env.step(step.clone())["next"]
        for g in env.groups:
            assert torch.equal(td[r][g, "observation"], obs[g, "observation"][0]), (r, g)
            assert torch.equal(td[r]["next", g, "observation"], out[g, "observation"][0]), (r, g)
            assert torch.equal(td[r]["next", g, "reward"], out[g, "reward"][0]), (r, g)
        for k in ("terminated", "num_extinguished", "num_burning", "won"):
            assert torch.equal(td[r]["next", k], out[k][0]), (r, k)
        obs = out
    assert bool(td["next", "terminated"][-1]) and len(rec.turns) <= A * td.shape[0]


def _crop(state, agent, n=8, v=1):
    """Independent decoding of a recorded state: the vision an agent would see (channel-major)."""
    xs, ys = state["x"], state["y"]
    burning = set(state["burning"])
    out = []
    for ch in range(4):
        for dy in range(-v, v + 1):
            for dx in range(-v, v + 1):
                cx, cy = xs[agent] + dx, ys[agent] + dy
                inside = 0 <= cx < n and 0 <= cy < n
                if ch == 3:
                    out.append(float(not inside))
                elif not inside:
                    out.append(0.0)
                elif ch == 2:
                    out.append(float(cy * n + cx in burning))
                else:
                    group = range(0, 3) if ch == 0 else range(3, 5)
                    out.append(float(any((xs[b], ys[b]) == (cx, cy) for b in group)))
    pos = [2 * xs[agent] / (n - 1) - 1, 2 * ys[agent] / (n - 1) - 1]
    return pos + out


def test_observations_equal_the_recorded_states(games, tmp_path):
    """With spreads in the middle of rounds too: every observation decodes to the recorded state."""
    folder, played = games
    rec = played[("nocomm", 1)]
    assert any(t["n_spreads"] != rec.turns[(t["turn"] // A) * A]["n_spreads"] for t in rec.turns)
    td, _ = convert_recordings([rec.path], level="easy")
    states = [rec.header["initial_state"]] + [rec.turns[(r + 1) * A - 1]["state"]
                                              for r in range(len(rec.turns) // A)]
    if len(rec.turns) % A:
        states.append(rec.end["final_state"])
    assert len(states) == td.shape[0] + 1
    for r in range(td.shape[0]):
        for which, state in (((), states[r]), (("next",), states[r + 1])):
            got = td[r][(*which, "perception", "observation")]
            want = torch.tensor([_crop(state, a) for a in range(3)])
            assert torch.allclose(got, want), (r, which)
            pos = td[r][(*which, "action", "observation")]
            want_pos = torch.tensor([_crop(state, a)[:2] for a in (3, 4)])
            assert torch.allclose(pos, want_pos)


def test_inconsistent_recording_is_refused(games, tmp_path):
    _, played = games
    rec = played[("nocomm", 2)]
    lines = Path(rec.path).read_text().splitlines()
    for i, line in enumerate(lines):
        obj = json.loads(line)
        if obj["type"] == "turn" and obj["action"] == 4 and obj["group"] == "perception":
            obj["action"] = 1 if obj["state"]["x"][obj["agent"]] == 0 else 3  # a move that never happened
            lines[i] = json.dumps(obj)
            break
    bad = tmp_path / "tampered.jsonl"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match="inconsistent"):
        convert_recordings([bad], level="easy")
