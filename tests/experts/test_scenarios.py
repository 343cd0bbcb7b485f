"""Scripted scenarios for the experts, on hand-made observations laid out as in docs/layout.md."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from mixture.envs.presets import SENSING_GROUPS, resolve
from mixture.experts import make_expert
from mixture.experts.explore import explore_actions
from mixture.experts.fire import FireExpert, spread

UP, RIGHT, DOWN, LEFT, STAY, ACT = range(6)


def world_obs(cfg, agents: dict[str, list[tuple[int, int]]], targets: list[tuple[int, int]]) -> dict:
    """Flat observations ``[pos, vision]`` of one env: ``agents[g]`` = (x, y) per agent, ``targets`` = prey or
    burning cells. Channels: one occupancy map per group (env order), targets, boundary (1 outside)."""
    N, v = cfg.map_size, cfg.vision
    groups = list(cfg.groups)
    P = N + 2 * v
    grid = np.zeros((len(groups) + 2, P, P), dtype=np.float32)
    for c, g in enumerate(groups):
        for x, y in agents[g]:
            grid[c, y + v, x + v] = 1
    for x, y in targets:
        grid[len(groups), y + v, x + v] = 1
    grid[-1] = 1
    grid[-1, v:v + N, v:v + N] = 0
    out = {}
    for g in groups:
        rows = []
        for x, y in agents[g]:
            pos = [2 * x / (N - 1) - 1, 2 * y / (N - 1) - 1]
            if g in SENSING_GROUPS:
                crop = grid[:, y:y + 2 * v + 1, x:x + 2 * v + 1].reshape(-1)
                rows.append(np.concatenate([pos, crop]))
            else:
                rows.append(np.asarray(pos))
        out[g] = np.asarray(rows, dtype=np.float32)
    return out


def make_td(cfg, obs: dict, episode_len: int) -> TensorDict:
    d = {g: {"observation": torch.as_tensor(o)[None]} for g, o in obs.items()}
    d["episode_len"] = torch.tensor([[episode_len]])
    return TensorDict(d, batch_size=[1])


def act(policy, cfg, agents, targets, episode_len=0):
    td = policy(make_td(cfg, world_obs(cfg, agents, targets), episode_len))
    return {g: td[g, "action"][0].tolist() for g in cfg.groups}


# ----------------------------------------------------------------------------------- predators / prey
@pytest.mark.parametrize("prey, expected", [((6, 4), RIGHT), ((5, 3), UP), ((4, 4), LEFT), ((5, 5), DOWN),
                                            ((6, 5), RIGHT), ((4, 3), LEFT)])
def test_predator_that_sees_the_prey_steps_towards_it(prey, expected):
    cfg = resolve("pp-10x10")  # vision 1 (3x3)
    pol = make_expert(cfg, seed=0)
    agents = {"predator": [(5, 4), (0, 0), (9, 9), (0, 9), (9, 0), (2, 7)]}
    # diagonal prey (|dx| = |dy|): the x axis wins (docs/original.md#grid-and-actions)
    a = act(pol, cfg, agents, [prey])["predator"]
    assert a[0] == expected
    # every other predator heads for the same (now known) prey too
    assert all(x in (UP, RIGHT, DOWN, LEFT) for x in a[1:])


def test_predator_on_the_prey_stays_and_memory_persists():
    cfg = resolve("pp-10x10")
    pol = make_expert(cfg, seed=0)
    agents = {"predator": [(5, 4), (0, 0), (9, 9), (0, 9), (9, 0), (2, 7)]}
    act(pol, cfg, agents, [(6, 4)], episode_len=0)
    # next step: predator 0 moved onto the prey; predator 5 cannot see it but remembers it
    agents["predator"][0] = (6, 4)
    a = act(pol, cfg, agents, [(6, 4)], episode_len=1)["predator"]
    assert a[0] == STAY
    assert a[5] == RIGHT  # (2, 7) -> (6, 4): |dx| = 4 > |dy| = 3


def test_memory_is_cleared_at_episode_start():
    cfg = resolve("pp-10x10")
    pol = make_expert(cfg, seed=0)
    agents = {"predator": [(5, 4), (0, 0), (9, 9), (0, 9), (9, 0), (2, 7)]}
    act(pol, cfg, agents, [(6, 4)], episode_len=0)
    assert pol.core.prey.any()
    far = {"predator": [(1, 1), (0, 0), (9, 9), (0, 9), (9, 0), (2, 7)]}
    act(pol, cfg, far, [(6, 4)], episode_len=0)  # new episode, prey not in view
    assert not pol.core.prey.any()


def test_is_init_takes_precedence_over_episode_len():
    cfg = resolve("pp-10x10")
    pol = make_expert(cfg, seed=0)
    agents = {"predator": [(5, 4), (0, 0), (9, 9), (0, 9), (9, 0), (2, 7)]}
    act(pol, cfg, agents, [(6, 4)])
    td = make_td(cfg, world_obs(cfg, {"predator": [(1, 1), (0, 0), (9, 9), (0, 9), (9, 0), (2, 7)]},
                                [(6, 4)]), episode_len=3)
    td["is_init"] = torch.tensor([[True]])
    pol(td)
    assert not pol.core.prey.any()


# --------------------------------------------------------------------------------------- capture agents
def test_capture_agent_on_the_prey_captures():
    cfg = resolve("pcp-10x10")
    pol = make_expert(cfg, seed=0)
    agents = {"predator": [(0, 0), (9, 9), (0, 9)], "capture": [(5, 5), (9, 0), (2, 2)]}
    # a predator sees the prey under capture agent 0: it must capture at once
    agents["predator"][0] = (5, 4)
    a = act(pol, cfg, agents, [(5, 5)])
    assert a["capture"][0] == ACT
    assert a["predator"][0] == DOWN


def test_capture_agent_movement_feedback_reveals_the_prey():
    cfg = resolve("pcp-5x5")  # vision 0: predators see only their own cell
    pol = make_expert(cfg, seed=0)
    agents = {"predator": [(0, 0), (4, 4)], "capture": [(2, 2)]}
    a0 = act(pol, cfg, agents, [(2, 3)], episode_len=0)
    assert a0["capture"][0] in (UP, RIGHT, DOWN, LEFT)  # exploring, never stays
    # the capture agent moved onto the prey at (2, 3); next step it is frozen there
    agents = {"predator": [(1, 0), (3, 4)], "capture": [(2, 3)]}
    a1 = act(pol, cfg, agents, [(2, 3)], episode_len=1)
    assert not pol.core.prey.any()  # it moved: only its previous cell is known to be empty
    assert pol.core.observed[0, 2, 2]
    a2 = act(pol, cfg, agents, [(2, 3)], episode_len=2)  # position unchanged -> prey under it
    assert pol.core.prey[0, 3, 2]
    assert a2["capture"][0] == ACT
    assert a2["predator"] == [DOWN, LEFT]  # (1, 0) -> (2, 3): |dy| > |dx|; (3, 4) -> (2, 3): x wins ties
    assert a1["capture"][0] in (UP, RIGHT, DOWN, LEFT)


# ------------------------------------------------------------------------------------------ exploration
@pytest.mark.parametrize("vision", [0, 1, 2])
def test_exploration_never_picks_a_seen_cell_when_an_unseen_one_is_adjacent(vision):
    rng = np.random.default_rng(vision)
    N, B = 8, 400
    observed = rng.random((B, N, N)) < 0.6
    pos = rng.integers(0, N, size=(B, 1, 2))
    moves = explore_actions(observed, pos, vision, rng)[:, 0]
    card = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]])
    checked = 0
    for b in range(B):
        x, y = pos[b, 0]
        ends = [(x + dx, y + dy) for dx, dy in card]

        def unseen(e, b=b):  # unobserved in-grid cells of the window the move reveals
            ex, ey = e
            if not (0 <= ex < N and 0 <= ey < N):
                return -1
            win = observed[b, max(0, ey - vision):ey + vision + 1, max(0, ex - vision):ex + vision + 1]
            return int((~win).sum())

        counts = [unseen(e) for e in ends]
        assert counts[moves[b]] >= 0  # never leaves the grid
        if max(counts) > 0:
            checked += 1
            assert counts[moves[b]] > 0, (b, counts, moves[b])
    assert checked > 100


def test_exploration_teammates_spread_out():
    # two agents side by side on an unexplored map: they never claim the same next cell
    rng = np.random.default_rng(0)
    observed = np.zeros((200, 6, 6), dtype=bool)
    pos = np.tile(np.array([[[2, 2], [3, 2]]]), (200, 1, 1))
    moves = explore_actions(observed, pos, 0, rng)
    card = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]])
    ends = pos + card[moves]
    assert (ends[:, 0] != ends[:, 1]).any(-1).all()


# ------------------------------------------------------------------------------------------ FireCommander
def test_action_agent_on_a_known_fire_douses_it():
    cfg = resolve("fc-5x5")
    pol = make_expert(cfg, seed=0)
    agents = {"perception": [(2, 2), (4, 4)], "action": [(2, 1)]}
    a = act(pol, cfg, agents, [(2, 1)])
    assert a["action"] == [ACT]
    assert pol.core.belief[0, 1, 2] == 0.0  # doused in the team memory


def test_action_agents_head_for_a_known_fire():
    cfg = resolve("fc-10x10")
    agents = {"perception": [(5, 5), (0, 9), (9, 2)], "action": [(3, 6), (9, 9), (0, 0)]}
    res = {}
    for variant in ("original", "corrected"):
        res[variant] = act(make_expert(cfg, variant=variant, seed=0), cfg, agents, [(6, 6)])["action"]
    # agent 0 is matched to the only known fire (6, 6)
    assert res["original"][0] == res["corrected"][0] == RIGHT
    # original: the "nearby" test is always true, so the unmatched agents head for that fire as well
    assert res["original"][1:] == [LEFT, RIGHT]
    # corrected: unmatched agents far from any fire follow their nearest perception agent
    assert res["corrected"][1] == UP  # (9, 9) -> perception agent (9, 2)
    assert res["corrected"][2] == DOWN  # (0, 0) -> perception agent (0, 9)


def test_only_one_action_agent_douses_a_shared_cell():
    cfg = resolve("fc-10x10")
    pol = make_expert(cfg, seed=0)
    agents = {"perception": [(5, 5), (0, 9), (9, 0)], "action": [(5, 4), (5, 4), (0, 0)]}
    a = act(pol, cfg, agents, [(5, 4)])
    assert a["action"][0] == ACT and a["action"][1] != ACT


def test_belief_update_and_gaussian_spread():
    core = FireExpert(5, 1, 1, 1, rng=np.random.default_rng(0))
    core.allocate(1)
    vision = np.zeros((1, 1, 4, 3, 3))
    vision[0, 0, 2, 1, 2] = 1  # burning cell right of the agent at (2, 2) -> (3, 2)
    h, known = core.update_memory(np.array([[[2, 2]]]), vision)
    assert known[0].sum() == 1 and known[0, 2, 3]
    assert core.observed[0, 1:4, 1:4].all() and core.observed[0].sum() == 9
    # reference: the scipy 2-D filter on this env alone
    from scipy.ndimage import gaussian_filter

    p = np.full((5, 5), 0.1)
    p[1:4, 1:4] = 0
    p[2, 3] = 1
    expect = np.maximum(p, gaussian_filter(p, sigma=0.5))
    assert np.allclose(core.belief[0][core.observed[0]], expect[core.observed[0]])
    assert np.allclose(spread(p[None])[0], expect)
    # seen empty cells next to the fire get a small positive belief; unobserved ones are rounded
    assert 0 < core.belief[0, 2, 2] < 0.2
    assert np.all(core.belief[0][~core.observed[0]] == np.round(core.belief[0][~core.observed[0]], 5))
    assert h[0, 2, 3] == 0.0


def test_perception_agents_stay_tethered_to_action_agents():
    rng = np.random.default_rng(0)
    core = FireExpert(10, 1, 3, 3, rng=rng)
    B = 50
    pos = np.stack([rng.choice(100, 6, replace=False) for _ in range(B)])
    pos = np.stack([pos % 10, pos // 10], -1)
    p_pos, a_pos = pos[:, :3], pos[:, 3:]
    h = rng.random((B, 10, 10)) * 0.69
    moves = core.perception_actions(p_pos, a_pos, h)
    card = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]])
    for b in range(B):
        for i in range(3):
            ends = p_pos[b, i] + card
            ok = ((ends >= 0) & (ends < 10)).all(-1)
            d = np.abs(ends[:, None] - a_pos[b][None]).sum(-1).min(-1)
            chosen = moves[b, i]
            assert ok[chosen]
            if (ok & (d <= 3)).any():
                assert d[chosen] <= 3
            else:
                assert d[chosen] == d[ok].min()


def test_tie_breaker_variants():
    # nothing to reveal in any strip; one uncertain cell at (x=9, y=5). The corrected tie-breaker pulls the
    # agent at (5, 5) right, towards it; the original's transposed cell (x=5, y=9) pulls it down.
    h = np.zeros((1, 10, 10))
    h[0, 5, 9] = 0.69
    pos, act_pos = np.array([[[5, 5]]]), np.array([[[5, 5]]])
    orig = FireExpert(10, 1, 1, 1, variant="original").perception_actions(pos, act_pos, h)
    corr = FireExpert(10, 1, 1, 1, variant="corrected").perception_actions(pos, act_pos, h)
    assert orig[0, 0] == DOWN and corr[0, 0] == RIGHT


def test_nearby_fire_variants():
    cfg = resolve("fc-10x10")
    # perception agents see (2, 5) and (1, 8); Manhattan matching: agent 0 -> (1, 8) and agent 1 -> (2, 5)
    # (3 + 2 = 5 beats 1 + 6 and 1 + 9)
    agents = {"perception": [(2, 6), (1, 9), (8, 1)], "action": [(1, 5), (4, 5), (9, 9)]}
    fires = [(2, 5), (1, 8)]
    res = {}
    for variant in ("original", "corrected"):
        res[variant] = act(make_expert(cfg, variant=variant, seed=0), cfg, agents, fires)["action"]
    # original: agent 0 heads for the free fire closest to its target (1, 8): down
    assert res["original"][0] == DOWN
    # corrected: the fire (2, 5) is adjacent to agent 0, so it goes there first
    assert res["corrected"][0] == RIGHT
    assert res["original"][1] == res["corrected"][1] == LEFT


def test_unknown_variant_is_rejected():
    with pytest.raises(ValueError, match="variant"):
        make_expert("fc-5x5", variant="fixed")


@pytest.mark.parametrize("preset", ["fc-5x5", "fc-human-easy"])
def test_fire_expert_refuses_vision_0(preset):
    """At vision 0 every cell a move reveals is within Chebyshev 1 of its perception agent, which the score
    leaves out: the expert would only follow its tie-breaker (3 % of fc-5x5 episodes finished)."""
    with pytest.raises(ValueError, match=r"vision >= 1, got vision=0"):
        make_expert(resolve(preset, vision=0))
    make_expert(resolve(preset, vision=1))  # the presets' own vision stays accepted
