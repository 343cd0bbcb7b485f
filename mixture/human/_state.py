"""Env construction and state snapshots shared by the game, the converter and the replay."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from mixture.envs.presets import PAPER_COMM_SIZE

#: The game's env never truncates (a human round lasts until it is won or lost).
GAME_MAX_STEPS = 1_000_000
STAY = 4
EXTINGUISH = 5


def make_game_env(preset: str, seed: int, comm: bool = False):
    """The env a game plays: ``preset`` with no in-step spread (the game spreads on wall-clock time)."""
    from mixture.envs import make

    kw = {"comm_size": PAPER_COMM_SIZE, "null_message": True} if comm else {}
    return make(preset, num_envs=1, seed=int(seed), fire_propagation_period=None,
                max_steps=GAME_MAX_STEPS, **kw)


def agent_table(env) -> list[dict]:
    """One entry per agent in env order: ``{"agent", "group", "index", "name"}``."""
    out = []
    for g in env.groups:
        s, e = env.slices[g]
        for k, a in enumerate(range(s, e)):
            label = "Quadcopter" if g == "perception" else "Ground robot"
            out.append({"agent": a, "group": g, "index": k, "name": f"{label} {k + 1}"})
    return out


def burning_cells(env) -> list[int]:
    return env.target[0].nonzero().flatten().tolist()


def snapshot(env, known=()) -> dict:
    """The JSON state of env 0 (see :mod:`mixture.human.recording`)."""
    fronts = [[int(x), int(y), bool(a)] for x, y, a in
              zip(env.fx[0].tolist(), env.fy[0].tolist(), env.alive[0].tolist())]
    return {"x": env.x[0].tolist(), "y": env.y[0].tolist(), "burning": burning_cells(env),
            "known": sorted(int(c) for c in known), "fronts": fronts,
            "num_extinguished": int(env.num_extinguished[0])}


def same_state(a: dict, b: dict) -> list[str]:
    """Names of the fields (known fires aside) in which two snapshots differ."""
    return [k for k in ("x", "y", "burning", "fronts", "num_extinguished") if a.get(k) != b.get(k)]


def load_state(env, state: dict) -> None:
    """Set env 0's agents, burning cells and fire fronts from a snapshot."""
    N = env.N
    env.x[0] = torch.tensor(state["x"], dtype=torch.long)
    env.y[0] = torch.tensor(state["y"], dtype=torch.long)
    env.target[0] = False
    if state["burning"]:
        env.target[0, torch.tensor(state["burning"], dtype=torch.long)] = True
    fr = torch.tensor(state["fronts"], dtype=torch.float32).view(-1, 3)
    env.fx[0], env.fy[0], env.alive[0] = fr[:, 0], fr[:, 1], fr[:, 2] > 0
    env.num_extinguished[0] = int(state["num_extinguished"])
    env.won[0] = not state["burning"]
    assert env.target.shape[1] == N * N


def joint_actions(env, actions, messages=None) -> TensorDict:
    """The action TensorDict of env 0 from per-agent lists (env order)."""
    data = {}
    for g in env.groups:
        s, e = env.slices[g]
        sub = {"action": torch.tensor([actions[s:e]], dtype=torch.long)}
        if messages is not None:
            sub["message"] = torch.tensor([messages[s:e]], dtype=torch.long)
        data[g] = TensorDict(sub, batch_size=(1, e - s))
    return TensorDict(data, batch_size=(1,))


def step_one(env, agent: int, action: int, messages=None) -> TensorDict:
    """Step env 0 with ``agent`` taking ``action`` and every other agent staying (one turn of the game)."""
    acts = [STAY] * env.n_agents
    acts[agent] = int(action)
    return env.step(joint_actions(env, acts, messages))


def spread_fire(env) -> None:
    """Move env 0's fire one random-walk step now (``SimpleFireCommanderEnv.spread``)."""
    env.spread()
