"""Exact rollouts pinned from the reference implementation: any change of observable behaviour
(observations, rewards, done flags, state planes, metrics, RNG streams, auto-resets) changes a digest.

The digests were recorded before the step was optimised; an intended behaviour change must update them
(run this file with ``-s`` and ``PIN_PRINT=1`` to print the new values).
"""

import hashlib
import os

import pytest
import torch

from mixture.envs import make

CASES = {
    # name: (preset, num_envs, steps, overrides)
    "pp-5x5": ("pp-5x5", 5, 30, {}),
    "pp-10x10-b1": ("pp-10x10", 1, 30, {"max_steps": 9}),
    "pp-10x10-comm": ("pp-10x10", 3, 25, {"comm_size": 5, "max_steps": 11}),
    "pcp-5x5": ("pcp-5x5", 6, 30, {"max_steps": 13}),
    "pcp-10x10-null": ("pcp-10x10", 3, 20, {"comm_size": 4, "null_message": True}),
    "pcp-20x20": ("pcp-20x20", 2, 10, {}),
    "fc-5x5": ("fc-5x5", 5, 30, {"max_steps": 12}),
    "fc-10x10": ("fc-10x10", 3, 30, {"n_fires": 2, "max_steps": 17}),
    "fc-20x20-b1": ("fc-20x20", 1, 20, {}),
    "fc-human-moderate": ("fc-human-moderate", 4, 30, {"max_steps": 14}),
    "fc-human-easy-comm": ("fc-human-easy", 2, 30, {"comm_size": 3, "max_steps": 10}),
    "pp-5x5-one": ("pp-5x5", 8, 30, {"n_predator": 1}),
    "pcp-5x5-one": ("pcp-5x5", 8, 40, {"n_predator": 1, "n_capture": 1}),
    "fc-5x5-douse": ("fc-5x5", 8, 40, {"n_action": 3}),
    "fc-human-easy-douse": ("fc-human-easy", 8, 40, {}),
}

EXPECTED = {
    "fc-10x10": "15e7bece28ba2a24d706",
    "fc-20x20-b1": "2f64e99957f9d02c7b8f",
    "fc-5x5": "f6e0045f7145496b6b22",
    "fc-5x5-douse": "07720eb5bc3edda87226",
    "fc-human-easy-comm": "c8cead105cfeb0f0a556",
    "fc-human-easy-douse": "a2888d64ddaacd5e4791",
    "fc-human-moderate": "9187dd396ef6b8d65af5",
    "pcp-10x10-null": "3d32847b9ee2c9fef0d8",
    "pcp-20x20": "cebbb2bfff66e6fabdb4",
    "pcp-5x5": "c91fbcf4166212a30d5f",
    "pcp-5x5-one": "82e6c69b116eb6a505f2",
    "pp-10x10-b1": "4d5953ed6bcd335ae88e",
    "pp-10x10-comm": "656d1ead771927d97c00",
    "pp-5x5": "2306a356ffa54b499c16",
    "pp-5x5-one": "8e7c670d74cbc4d62931",
}


def digest(td) -> str:
    h = hashlib.sha256()
    for key in sorted(td.keys(include_nested=True, leaves_only=True), key=str):
        t = td.get(key).contiguous()
        h.update(repr((key, t.dtype, tuple(t.shape))).encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.dtype != torch.bool
                 else t.to(torch.uint8).numpy().tobytes())
    return h.hexdigest()[:20]


def _policy(env):
    def policy(td):
        td = env.rand_action(td)
        for g in env.groups:
            if env.config.n_actions(g) == 6:  # capture / extinguish half of the time
                a = td.get((g, "action"))
                td.set((g, "action"), torch.where(torch.rand(a.shape) < 0.5, 5, a))
        return td
    return policy


def pinned_rollout(name):
    preset, b, steps, kw = CASES[name]
    torch.manual_seed(1234)  # random actions from the global RNG; the env uses its own streams
    env = make(preset, num_envs=b, seed=77, **kw)
    return env.rollout(steps, _policy(env), break_when_any_done=False)


@pytest.mark.parametrize("name", sorted(CASES))
def test_pinned_rollout(name):
    got = digest(pinned_rollout(name))
    if os.environ.get("PIN_PRINT"):
        print(f'    "{name}": "{got}",')
    assert got == EXPECTED[name], name


@pytest.mark.parametrize("preset", ["pp-5x5", "pcp-10x10", "fc-20x20"])
def test_lookup_vision_equals_bit_unpacking(preset):
    """The row-mask + lookup-table vision equals the plain bit-packed crop (also the wide-FOV fallback),
    with agents stacked on shared cells and arbitrary targets."""
    env = make(preset, num_envs=7, seed=3)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    env.x.copy_(torch.randint(0, 2, env.x.shape, generator=gen))  # many shared cells
    env.y.copy_(torch.randint(0, 2, env.y.shape, generator=gen))
    env.target.copy_(torch.rand(env.target.shape, generator=gen) < 0.3)
    state = env.global_state()
    assert env._lut_vision
    assert torch.equal(env._vision(state), env._vision_bits(state))
    rows = torch.tensor([5, 1])
    assert torch.equal(env._vision(state[rows], rows), env._vision_bits(state[rows], rows))


@pytest.mark.parametrize("width", [52, 56])
def test_vision_sees_targets_at_both_ends_of_wide_rows(width):
    """Rows are packed as float sums of powers of two; past 53 bits those drop the low columns, so maps that
    wide take the bit-unpacking path. Hand case: a prey beside the agent at each end of a row is seen at the
    left / right of its 3x3 crop (target channel ``G``, crop ``[dy, dx]``)."""
    env = make("pp-5x5", num_envs=1, seed=0, map_size=width, vision=1)
    env.reset()
    assert env._lut_vision == (width + 1 <= 53)
    n = env.n_agents
    env.x.copy_(torch.tensor([[1, width - 2] + [width // 2] * (n - 2)]))
    env.y.copy_(torch.tensor([[3, 3] + [10] * (n - 2)]))
    env.target.zero_()
    env.target.view(1, width, width)[0, 3, 0] = True
    env.target.view(1, width, width)[0, 3, width - 1] = True
    state = env.global_state()
    crops = env._vision(state).view(1, n, env.n_channels, 3, 3)
    G = len(env.groups)
    assert crops[0, 0, G].tolist() == [[0, 0, 0], [1, 0, 0], [0, 0, 0]]
    assert crops[0, 1, G].tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 0]]
    assert torch.equal(crops.view(1, n, -1), env._vision_bits(state))
