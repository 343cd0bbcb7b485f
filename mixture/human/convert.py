"""Recordings -> demonstration datasets in the format of :mod:`mixture.data` (``save_demos``/``load_demos``).

Each recorded game is **replayed through the env**: a fresh env of the level's preset with the recorded seed
(hence the same initial placement and the same random-walk stream), the recorded number of wall-clock
spreads (``env.spread()``) before every turn, then the turn's action as an env step in which only that robot
acts. Every replayed state is compared with the state the game recorded (a mismatch raises
:class:`~.recording.RecordingError`), so a dataset can only come from a consistent recording.

One transition is one **round** (every robot took one turn, in env order), the env's step of the whole team:

* ``(g, "observation")`` — the env's observation of the state when the round starts (with withComm: the
  team's messages of the previous round as incoming messages, all-zero "null" at the start);
  ``("next", g, "observation")`` — the state after the round's last turn, with this round's messages.
  Wall-clock spreads after the last turn of a round belong to the next round. The observations are computed
  by the env itself (:meth:`step` with every robot staying from the replayed state), never re-implemented.
* ``(g, "action")`` — the env action of every robot in the round; ``(g, "message")`` (withComm) — the
  message each chose (0..25, 25 = null).
* ``("next", g, "reward")`` — the env's reward for the round: ``-0.1`` per burning cell just before the
  round's first action, ``+10`` to a ground robot whose extinguishing removed a fire front and to every
  quadcopter then.
* done flags: ``terminated`` on the last round of a won game, ``truncated`` on the last round of a lost (or,
  with ``include_incomplete``, unfinished) one; ``episode_len`` counts rounds; ``won``,
  ``num_extinguished``, ``num_burning`` as the env reports them.

A game that ended (win or loss) in the middle of a round gets that round with the robots that had not yet
acted staying (and sending null); an unfinished game (killed, or Esc) loses its incomplete last round.

The dataset's env config is the training preset's (``fc-human-easy`` etc., with ``comm_size=26,
null_message=True`` for withComm), so ``load_demos(path, make(preset, ...))`` accepts it; how the fire
actually spread (wall-clock periods) is in the metadata under ``"human"``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch
from tensordict import TensorDict

from mixture.envs.fire_commander import FIRE_REWARD, SOURCE_BONUS
from mixture.envs.presets import PAPER_COMM_SIZE
from mixture.errors import InputError

from ._state import (
    EXTINGUISH,
    STAY,
    joint_actions,
    load_state,
    make_game_env,
    same_state,
    snapshot,
    spread_fire,
    step_one,
)
from .levels import CONDITIONS, get_level
from .messages import NULL_MESSAGE
from .recording import Recording, RecordingError, find_recordings, read_recording

__all__ = ["replay_recording", "recording_to_transitions", "select_recordings", "convert_recordings"]


def replay_recording(rec: Recording, *, check: bool = True) -> dict:
    """Replay a recording through the env.

    Returns ``{"initial", "after_turn", "final", "deleted", "burning_before"}``: ``after_turn[k]`` is the
    state after turn ``k``, ``final`` the state at the end (after the spreads that followed the last turn),
    ``deleted[k]`` whether turn ``k`` removed a live fire front, ``burning_before[k]`` the number of burning
    cells just before turn ``k``'s action (after the spreads that preceded it). With ``check``
    every state must equal the recorded one (raises :class:`RecordingError`).
    """
    h = rec.header
    env = make_game_env(h["preset"], h["seed"])
    env.reset()
    where = rec.path or "recording"

    def verify(state, recorded, what):
        if check and recorded is not None:
            bad = same_state(state, recorded)
            if bad:
                raise RecordingError(f"{where}: replaying {what} through the env gives another state "
                                     f"(differs in {', '.join(bad)}); the recording is inconsistent")

    initial = snapshot(env, h["initial_state"]["known"])
    verify(initial, h["initial_state"], "the reset")
    applied = 0
    after, deleted, burning_before = [], [], []
    for turn in rec.turns:
        while applied < int(turn["n_spreads"]):
            spread_fire(env)
            applied += 1
        burning_before.append(int(env.target[0].sum()))
        alive = env.alive[0].clone()
        step_one(env, int(turn["agent"]), int(turn["action"]))
        deleted.append(bool((alive & ~env.alive[0]).any()))
        state = snapshot(env, turn["state"]["known"])
        verify(state, turn["state"], f"turn {turn['turn']}")
        after.append(state)
    final = after[-1] if after else initial
    if rec.end is not None:
        while applied < int(rec.end["n_spreads"]):
            spread_fire(env)
            applied += 1
        final = snapshot(env, rec.end["final_state"]["known"])
        verify(final, rec.end["final_state"], "the end of the game")
    env.close()
    return {"initial": initial, "after_turn": after, "final": final, "deleted": deleted,
            "burning_before": burning_before}


class _Observer:
    """Observations, flags and extras of the env for a given state (env 0 of a game env of the preset)."""

    def __init__(self, preset: str, seed: int, comm: bool):
        self.env = make_game_env(preset, seed, comm=comm)
        self.env.reset()
        self.comm = comm

    def __call__(self, state: dict, incoming: list[int] | None, t: int) -> TensorDict:
        env = self.env
        load_state(env, state)
        env.t[0] = t - 1
        out = env.step(joint_actions(env, [STAY] * env.n_agents, incoming if self.comm else None))
        nxt = out.get("next")[0].clone()
        # the stay-step changed nothing: it only computed the env's outputs for this state
        assert not same_state(snapshot(env, state["known"]), state)
        return nxt.exclude("state")


def recording_to_transitions(rec: Recording, *, comm: bool | None = None,
                             check: bool = True) -> tuple[TensorDict | None, dict]:
    """One episode (``[R]`` rounds, see the module docstring) and a summary dict of the recording.

    ``comm``: keep the messages (default: withComm recordings do); ``False`` converts a withComm game to
    actions only. Returns ``(None, summary)`` for a game with no complete round.
    """
    h = rec.header
    if comm is None:
        comm = rec.condition == "withcomm"
    if comm and rec.condition != "withcomm":
        raise InputError(f"{rec.path}: a noComm recording has no messages (comm=True needs withComm)")
    rep = replay_recording(rec, check=check)
    A = rec.n_agents
    turns = rec.turns
    n_full, partial = divmod(len(turns), A)
    over = rec.end is not None and rec.outcome in ("win", "loss")
    padded = (A - partial) if (over and partial) else 0
    n_rounds = n_full + (1 if padded else 0)
    summary = {"file": None if rec.path is None else Path(rec.path).name, "participant": h["participant"],
               "level": h["level"], "condition": h["condition"], "seed": h["seed"], "outcome": rec.outcome,
               "final_score": rec.end["final_score"] if rec.end else None, "n_turns": len(turns),
               "n_rounds": n_rounds, "padded_turns": padded,
               "dropped_turns": 0 if padded else partial, "spread_period_s": h["spread_period_s"]}
    if rec.path is not None:
        summary["sha256"] = hashlib.sha256(Path(rec.path).read_bytes()).hexdigest()
    if n_rounds == 0:
        return None, summary
    snaps = [rep["initial"]] + [rep["after_turn"][(r + 1) * A - 1] for r in range(n_full)]
    if padded:
        snaps.append(rep["final"])
    obs = _Observer(h["preset"], h["seed"], comm)
    groups = list(obs.env.groups)
    slices = obs.env.slices
    prev_msgs = [NULL_MESSAGE] * A
    frames = []
    for r in range(n_rounds):
        rt = turns[r * A:(r + 1) * A]
        actions = [STAY] * A
        msgs = [NULL_MESSAGE] * A
        deleted = [False] * A
        for k, t in enumerate(rt):
            a = int(t["agent"])
            if a != k:
                raise RecordingError(f"{rec.path}: turn {t['turn']} is agent {a}, expected {k} (turn order)")
            actions[a] = int(t["action"])
            msgs[a] = int(t.get("message", NULL_MESSAGE))
            deleted[a] = rep["deleted"][r * A + k] and actions[a] == EXTINGUISH
        root = obs(snaps[r], prev_msgs, r)
        nxt = obs(snaps[r + 1], msgs, r + 1)
        last = r == n_rounds - 1
        term = last and rec.outcome == "win"
        trunc = last and not term
        rewards = torch.full((A,), FIRE_REWARD * rep["burning_before"][r * A])
        s, e = slices["action"]
        ps, pe = slices["perception"]
        for a in range(s, e):
            rewards[a] += SOURCE_BONUS * deleted[a]
        if any(deleted):
            rewards[ps:pe] += SOURCE_BONUS
        for key in ("done", "terminated", "truncated"):
            root.set(key, torch.zeros(1, dtype=torch.bool))
        nxt.set("terminated", torch.tensor([term]))
        nxt.set("truncated", torch.tensor([trunc]))
        nxt.set("done", torch.tensor([term or trunc]))
        for g in groups:
            gs, ge = slices[g]
            n = ge - gs
            for key in ("done", "terminated", "truncated"):
                root.set((g, key), torch.zeros(n, 1, dtype=torch.bool))
                nxt.set((g, key), nxt.get(key).expand(n, 1).clone())
            nxt.set((g, "reward"), rewards[gs:ge].unsqueeze(-1).clone())
            root.set((g, "action"), torch.tensor(actions[gs:ge], dtype=torch.long))
            if comm:
                root.set((g, "message"), torch.tensor(msgs[gs:ge], dtype=torch.long))
        root = root.exclude(*[(g, "reward") for g in groups])
        root.set("is_init", torch.tensor([r == 0]))
        root.set("next", nxt)
        frames.append(root)
        prev_msgs = msgs
    obs.env.close()
    return torch.stack(frames), summary


def select_recordings(paths, *, level: str | None = None, condition: str | None = None,
                      include_practice: bool = False, include_incomplete: bool = False,
                      wins_only: bool = False,
                      strict: bool = False) -> tuple[list[Recording], list[tuple[str, str]]]:
    """Read the recordings under ``paths`` and keep those that match.

    Returns ``(kept, [(file, why it was skipped)])``. An unreadable file is skipped (``"unreadable: ..."``),
    or, with ``strict``, raises its :class:`RecordingError`."""
    if level is not None:
        get_level(level)  # an unknown level is refused with the allowed ones, not matched by nothing
    if condition is not None and condition not in CONDITIONS:
        raise InputError(f"unknown condition {condition!r}; allowed: {', '.join(CONDITIONS)}")
    kept, skipped = [], []
    for p in find_recordings(paths):
        try:
            rec = read_recording(p)
        except RecordingError as err:
            if strict:
                raise
            skipped.append((str(p), f"unreadable: {err}"))
            continue
        lv = rec.level
        if level is not None and lv != level and not (include_practice and lv == "practice"
                                                     and get_level(level).preset == rec.header["preset"]):
            skipped.append((str(p), f"level {lv}"))
        elif level is None and lv == "practice" and not include_practice:
            skipped.append((str(p), "practice round"))
        elif condition is not None and rec.condition != condition:
            skipped.append((str(p), f"condition {rec.condition}"))
        elif not rec.complete and not include_incomplete:
            skipped.append((str(p), "unfinished game (no end record)"))
        elif rec.complete and rec.outcome == "quit" and not include_incomplete:
            skipped.append((str(p), "game quit before its end"))
        elif wins_only and rec.outcome != "win":
            skipped.append((str(p), f"outcome {rec.outcome}"))
        else:
            kept.append(rec)
    return kept, skipped


def convert_recordings(paths, out: str | os.PathLike | None = None, *, level: str | None = None,
                       condition: str | None = None, comm: bool | None = None, include_practice: bool = False,
                       include_incomplete: bool = False, wins_only: bool = False, overwrite: bool = False,
                       check: bool = True, strict: bool = False) -> tuple[TensorDict, dict]:
    """Convert recordings (files or directories) into one demonstration dataset.

    **Batch policy (one rule):** a recording that cannot be used — unreadable (not a recording, damaged
    header or line) or inconsistent (the env does not reproduce it) — is skipped and reported, like the
    recordings the filters leave out: every skipped file is in the returned metadata's
    ``meta["human"]["skipped"]`` with its reason (and printed by ``mixture convert-recordings``). With
    ``strict`` the first unusable recording raises its :class:`RecordingError` instead. If nothing is left to
    convert the call raises, naming the skipped files (a :class:`RecordingError` when some were unusable).

    Keeps the recordings of ``level`` (``easy``/``moderate``/``hard``; ``practice`` rounds with
    ``include_practice``) and ``condition``; all kept recordings must play the same preset and, with
    messages, be withComm. ``comm`` defaults to keeping messages when every kept recording is withComm.
    With ``out`` the dataset is written with :func:`mixture.data.save_demos` and read back with
    :func:`mixture.data.load_demos` against the preset's env config (the validation every dataset gets).
    Returns ``(dataset TensorDict [T], metadata)``.
    """
    from mixture.data import EPISODE_KEY, load_demos, save_demos
    from mixture.envs.presets import resolve

    recs, skipped = select_recordings(paths, level=level, condition=condition,
                                      include_practice=include_practice,
                                      include_incomplete=include_incomplete, wins_only=wins_only,
                                      strict=strict)

    def nothing_left(what: str) -> Exception:
        why = "; ".join(f"{Path(f).name}: {w}" for f, w in skipped[:10]) or "no *.jsonl files"
        unusable = any(w.startswith(("unreadable", "inconsistent")) for _, w in skipped)
        return (RecordingError if unusable else InputError)(f"{what} ({why})")

    if not recs:
        raise nothing_left("no recording to convert")
    presets = sorted({r.header["preset"] for r in recs})
    if len(presets) > 1:
        raise InputError(f"recordings of several presets ({', '.join(presets)}): pick one with --level")
    preset = presets[0]
    conds = sorted({r.condition for r in recs})
    if comm is None:
        if len(conds) > 1:
            raise InputError("recordings of both conditions (nocomm and withcomm): pick one with --mode, or "
                             "mix their actions with --no-messages")
        comm = conds == ["withcomm"]
    if comm and conds != ["withcomm"]:
        raise InputError("messages need withComm recordings only (pick --mode withcomm, or drop messages)")
    episodes, summaries = [], []
    for rec in recs:
        try:
            td, info = recording_to_transitions(rec, comm=comm, check=check)
        except (RecordingError, KeyError, TypeError, ValueError) as err:  # ValueError: the env's InputError
            if not isinstance(err, RecordingError):
                err = RecordingError(f"{rec.path}: the replay fails ({type(err).__name__}: {err}); the "
                                     "recording is inconsistent")
            if strict:
                raise err from None
            skipped.append((str(rec.path), f"inconsistent: {err}"))
            continue
        summaries.append(info)
        if td is not None:
            episodes.append(td)
    if not episodes:
        raise nothing_left("no recording has a complete round of turns")
    lengths = torch.tensor([e.shape[0] for e in episodes])
    data = torch.cat(episodes)
    data.set(EPISODE_KEY, torch.repeat_interleave(torch.arange(len(episodes)), lengths))
    cfg = resolve(preset, **({"comm_size": PAPER_COMM_SIZE, "null_message": True} if comm else {}))
    meta = {
        "preset": preset, "overrides": {}, "env_config": json.loads(json.dumps(cfg.as_dict())),
        "expert": {"name": "human", "variant": "withcomm" if comm else "nocomm"},
        "seed": None, "comm_size": PAPER_COMM_SIZE if comm else None, "null_message": bool(comm),
        "comm_heuristic": None,
        "human": {
            "source": "mixture play recordings", "transition": "one round of turns (every robot once)",
            "fire_spread": "wall-clock: env.spread() every spread_period_s seconds (see each recording); "
                           "the env config above is the training preset's",
            "recordings": [s for s in summaries],
            "skipped": [{"file": Path(f).name, "why": w} for f, w in skipped],
        },
    }
    if out is None:
        return data, meta
    try:
        path = save_demos(data, out, meta=meta, overwrite=overwrite)
    except FileExistsError as err:
        raise InputError(str(err)) from None
    loaded = load_demos(path, cfg)
    return loaded, meta
