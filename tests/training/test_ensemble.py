"""A group of seeds with stacked parameters (mixture.training.ensemble) computes, in one vmapped call, what
each seed's own modules compute: losses, gradients, random draws, clipping and state dicts, per seed."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from trainopts import TINY, rollout_segments

from mixture.modules.noise import uniform
from mixture.training.config import make_config
from mixture.training.ensemble import (
    SeedEnsemble,
    parameter_names,
    slice_optimizer_state,
    stack_optimizer_states,
)
from mixture.training.trainer import Trainer

SEEDS = (0, 1, 2)


def _loss_terms(out):
    return {k: v for k, v in out.items() if k.startswith("loss_")}


@pytest.fixture(scope="module")
def group(tmp_path_factory):
    """Three fc-5x5 trainers (seeds 0-2, their own inits) and one minibatch of segments + demos each."""
    trainers, batches = [], []
    for s in SEEDS:
        cfg = make_config("fc-5x5", "mixture", seed=s, **(TINY | {"frames_per_batch": 256, "width": 16}))
        tr = Trainer(cfg, tmp_path_factory.mktemp(f"s{s}"))
        segs = rollout_segments(tr)
        trainers.append(tr)
        batches.append((segs[:4], tr.demo_segments[:4]))
    return trainers, batches


def test_vmapped_losses_and_gradients_equal_each_seeds_own(group):
    trainers, batches = group
    ens = SeedEnsemble([tr.loss for tr in trainers])
    assert ens.params.batch_size == torch.Size([3])
    pol = torch.stack([b for b, _ in batches])
    exp = torch.stack([e for _, e in batches])
    gens = [torch.Generator().manual_seed(0) for _ in SEEDS]  # what each solo call below starts from
    out = ens.vmap(lambda m, b, e: TensorDict(_loss_terms(m(b, expert=e))), pol, exp, generators=gens)
    sum(v.sum() for v in out.values()).backward()
    names = parameter_names(trainers[0].loss, trainers[0].loss.policy_parameters())
    stacked = dict(zip(names, ens.parameters(names)))
    # The critic's within-class shuffles and the sampler draw from the RNG: each solo call starts from the
    # state its seed's generator had.
    for k, tr in enumerate(trainers):
        torch.manual_seed(0)
        solo = _loss_terms(tr.loss(*batches[k][:1], expert=batches[k][1]))
        for key, v in solo.items():
            torch.testing.assert_close(out[key][k], v, rtol=1e-4, atol=1e-5, msg=f"seed {k} {key}")
        tr.loss.zero_grad()
        sum(solo.values()).backward()
        for name, p in tr.loss.named_parameters():
            if name in stacked and p.grad is not None:
                scale = p.grad.abs().max().clamp(min=1e-3)
                torch.testing.assert_close(stacked[name].grad[k] / scale, p.grad / scale, rtol=0, atol=2e-4,
                                           msg=f"seed {k} grad {name}")
    # the seeds differ from each other (their own initialisations)
    assert not torch.equal(out["loss_critic"][0], out["loss_critic"][1])


def test_each_seed_draws_its_own_stream(group):
    """Inside the vmapped call seed k's random draws (the sampler's Gumbel noise, the shuffles) come from
    its own generator: the actions sampled for seed k equal a solo draw from that generator's state."""
    trainers, batches = group
    ens = SeedEnsemble([tr.policy for tr in trainers])
    td = torch.stack([b[:, 0].exclude("next") for b, _ in batches])
    gens = [torch.Generator().manual_seed(100 + k) for k in range(3)]
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        acted = ens.vmap(lambda m, x: m(x.clone()), td, generators=gens)
        for k, tr in enumerate(trainers):
            torch.manual_seed(100 + k)  # the global RNG in the state generator k started from
            solo = tr.policy(td[k].clone())
            for g in ("perception", "action"):
                assert torch.equal(acted[k][g, "action"], solo[g, "action"]), (k, g)
    # the same inputs under one shared generator state give different actions per seed (no shared draws)
    same = [torch.Generator().manual_seed(7) for _ in range(3)]
    with seed_uniform_check(same) as draws:
        pass
    assert not torch.equal(draws[0], draws[1])


class seed_uniform_check:
    """Draws ``uniform(64)`` for 3 seeds under vmap with generators of one state: equal draws; then with
    the generators advanced differently (the usual case), different ones."""

    def __init__(self, gens):
        self.gens = gens

    def __enter__(self):
        from mixture.modules.noise import seed_streams
        with seed_streams(self.gens):
            equal = torch.vmap(lambda x: uniform(64) + 0 * x, randomness="different")(torch.zeros(3))
        assert torch.equal(equal[0], equal[1])  # the draws are the generators', not vmap's own
        self.gens[1].manual_seed(8)
        with seed_streams(self.gens):
            return torch.vmap(lambda x: uniform(64) + 0 * x, randomness="different")(torch.zeros(3))

    def __exit__(self, *exc):
        return False


def test_clipping_is_per_seed():
    """A seed with a huge gradient is clipped alone; the others keep theirs (torch's clip_grad_norm_ on
    each seed's gradients is the reference)."""
    torch.manual_seed(0)
    members = [torch.nn.Linear(4, 3) for _ in range(3)]
    ens = SeedEnsemble(members)
    params = ens.parameters()
    grads = [torch.randn_like(p) for p in params]
    grads[0][1] *= 1000.0  # seed 1's weight gradient explodes
    for p, g in zip(params, grads):
        p.grad = g.clone()
    norms = ens.clip_grad_norms(params, 5.0)
    for k in range(3):
        ref = [g[k].clone() for g in grads]
        expect = torch.nn.utils.get_total_norm(ref)
        torch.nn.utils.clip_grad_norm_([torch.nn.Parameter(torch.zeros_like(r)) for r in ref], 5.0)
        tmp = [torch.nn.Parameter(torch.zeros_like(r)) for r in ref]
        for t, r in zip(tmp, ref):
            t.grad = r
        torch.nn.utils.clip_grad_norm_(tmp, 5.0)
        torch.testing.assert_close(norms[k], expect)
        for p, t in zip(params, tmp):
            torch.testing.assert_close(p.grad[k], t.grad)
    assert norms[1] > 100 and norms[0] < 10  # seed 0 was below the threshold...
    torch.testing.assert_close(params[0].grad[0], grads[0][0])  # ...and is untouched


def test_member_state_dicts_round_trip_and_the_optimizer_slices():
    torch.manual_seed(0)
    members = [torch.nn.Sequential(torch.nn.Linear(4, 3), torch.nn.LayerNorm(3)) for _ in range(2)]
    ens = SeedEnsemble(members)
    for k, m in enumerate(members):
        for name, v in m.state_dict().items():
            assert torch.equal(ens.member_state_dict(k)[name], v)
    ens.load_member_state_dict(0, members[1].state_dict())
    assert torch.equal(ens.member_state_dict(0)["0.weight"], members[1][0].weight)
    opt = torch.optim.Adam(ens.parameters(), lr=0.1)
    sum(p.sum() for p in ens.parameters()).backward()
    opt.step()
    sliced = [slice_optimizer_state(opt.state_dict(), k) for k in range(2)]
    assert sliced[0]["state"][0]["exp_avg"].shape == members[0][0].weight.shape
    back = stack_optimizer_states(sliced)
    for i, st in opt.state_dict()["state"].items():
        for n, v in st.items():
            assert torch.equal(back["state"][i][n], v)
