"""Discriminator loss, paper eq. 1: expert -> 1, policy -> 0 (docs/original.md#discriminator-training).

``loss_discriminator = BCE(D(expert), 1) + BCE(D(policy), 0)`` with logits, each term the mean over all
samples and all agents (the per-agent predictions of every group are pooled before the mean, as the
original). Optional WGAN-GP style gradient penalty ``gp_coef * mean((||grad_x D(x_hat)|| - 1)^2)`` on
inputs interpolated between expert and policy samples (valid steps only: padded ones, mask False, are
left out), one interpolation weight per pair of samples.

The discriminator is feed-forward: any batch shape works (flat transitions or ``[B, T]`` segments).
Expert samples are read from ``tensordict["expert"]`` (same batch as the policy samples) or given as the
second argument ``loss(policy_td, expert_td)`` (any batch).

Learning rate — bug fix: the original's mixed and decentralised discriminators ignored their ``lr``
(1e-5 in every script) and trained at Adam's default 1e-3 (docs/original.md#discriminator-learning-rate).
``make_optimizer(lr)`` builds an Adam over the discriminator parameters with the ``lr`` given (default 1e-3,
what the paper's numbers actually used; ``lr=1e-5`` is Table 4's value).

Keys read: the discriminator's in_keys at the root of both tds, optional ``("collector", "mask")``.
Outputs: ``loss_discriminator`` [, ``loss_gradient_penalty``], diagnostics ``d_expert``, ``d_policy``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch.nn import functional as F
from torchrl.objectives import LossModule

from mixture.modules.discriminator import Discriminator
from mixture.modules.noise import uniform
from mixture.modules.spec import MissingKeyError
from mixture.objectives._utils import LossMaskKey, make_adam, read_mask, require


def _pooled(logits: dict[str, torch.Tensor], mask: torch.Tensor | None):
    """Concatenate every agent's logit into ``[M]`` (and the matching validity weights)."""
    flat, weights = [], []
    for z in logits.values():
        z = z.squeeze(-1)  # [*B, n]
        flat.append(z.reshape(-1))
        if mask is not None:
            weights.append(mask.unsqueeze(-1).expand_as(z).reshape(-1).to(z.dtype))
    z = torch.cat(flat)
    w = torch.cat(weights) if mask is not None else None
    return z, w


def _bce(z: torch.Tensor, target: float, w: torch.Tensor | None) -> torch.Tensor:
    loss = F.binary_cross_entropy_with_logits(z, torch.full_like(z, target), reduction="none")
    return loss.mean() if w is None else (loss * w).sum() / w.sum().clamp_min(1.0)


def _mean(x: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
    return x.mean() if w is None else (x * w).sum() / w.sum().clamp_min(1.0)


class DiscriminatorLoss(LossMaskKey, LossModule):
    """GAIL discriminator loss (eq. 1) with an optional gradient penalty; trained with its own optimiser."""

    @dataclass
    class _AcceptedKeys:
        expert: NestedKey = "expert"
        mask: NestedKey = ("collector", "mask")
        action: str = "action"
        message: str = "message"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, discriminator: Discriminator, *, gp_coef: float = 0.0) -> None:
        super().__init__()
        self.discriminator, self.gp_coef = discriminator, gp_coef

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def make_optimizer(self, lr: float = 1e-3, **kwargs) -> torch.optim.Adam:
        """Adam over the discriminator parameters, honouring ``lr`` (the original did not:
        docs/original.md#discriminator-learning-rate). The default 1e-3 is what the original's discriminators
        actually trained at (``TrainConfig`` agrees); the paper's Table 4 value is ``lr=1e-5``."""
        return make_adam(self.discriminator.parameters(), lr=lr, **kwargs)

    def _inputs(self, td: TensorDictBase) -> TensorDictBase:
        """``td`` with the configured ``action`` / ``message`` leaves under the discriminator's names."""
        k = self.tensor_keys
        if (k.action, k.message) == ("action", "message"):
            return td
        spec = self.discriminator.spec
        out = TensorDict(batch_size=td.batch_size, device=td.device)
        who = type(self).__name__
        for g in spec.groups:
            out.set((g, "observation"), require(td, (g, "observation"), who))
            out.set((g, "action"), require(td, (g, k.action), who))
            if spec.comm_size:
                out.set((g, "message"), require(td, (g, k.message), who))
        return out

    @property
    def in_keys(self) -> list:
        """Every key ``forward`` reads: each group's observation, action (and message), the mask, and the
        expert sub-TensorDict (the same leaves) unless it is passed as an argument."""
        k, spec = self.tensor_keys, self.discriminator.spec
        keys = []
        for g in spec.groups:
            keys += [(g, "observation"), (g, k.action)] + ([(g, k.message)] if spec.comm_size else [])
        return keys + [k.mask, k.expert] if k.mask is not None else keys + [k.expert]

    @property
    def out_keys(self) -> list[str]:
        keys = ["loss_discriminator", "d_expert", "d_policy"]
        return keys + (["loss_gradient_penalty"] if self.gp_coef > 0 else [])

    def terms(self, policy: TensorDictBase, expert: TensorDictBase) -> dict[str, torch.Tensor]:
        d = self.discriminator
        f_pol, f_exp = d.features(self._inputs(policy)), d.features(self._inputs(expert))
        z_pol, w_pol = _pooled(d.logits(f_pol), read_mask(policy, self.tensor_keys.mask))
        z_exp, w_exp = _pooled(d.logits(f_exp), read_mask(expert, self.tensor_keys.mask))
        loss = _bce(z_exp, 1.0, w_exp) + _bce(z_pol, 0.0, w_pol)
        out = {
            "loss_discriminator": loss,
            "d_expert": _mean(torch.sigmoid(z_exp.detach()), w_exp),  # over valid steps, as the loss
            "d_policy": _mean(torch.sigmoid(z_pol.detach()), w_pol),
        }
        if self.gp_coef > 0:
            m_exp, m_pol = read_mask(expert, self.tensor_keys.mask), read_mask(policy, self.tensor_keys.mask)
            out["loss_gradient_penalty"] = self.gp_coef * self._gradient_penalty(f_exp, f_pol, m_exp, m_pol)
        return out

    @staticmethod
    def _valid_first(f: torch.Tensor, mask: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Features ``[*B, n, F]`` as rows ``[R, n, F]``, the valid ones first (a stable gather, no boolean
        indexing: a seed group's vmap runs it too), and the rows' validity ``[R]``."""
        rows = f.reshape(-1, *f.shape[-2:]).detach()
        if mask is None:
            return rows, torch.ones(rows.shape[0], dtype=torch.bool, device=rows.device)
        valid = mask.reshape(-1)
        order = torch.argsort((~valid).to(torch.uint8), stable=True)
        return rows[order], valid[order]

    def _gradient_penalty(
        self, f_exp: dict[str, torch.Tensor], f_pol: dict[str, torch.Tensor],
        m_exp: torch.Tensor | None = None, m_pol: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``mean((||grad D(x_hat)|| - 1)^2)`` over interpolates of valid expert and policy rows: padded
        steps (mask False) pair with nothing, so their garbage features never enter the penalty."""
        mixed, weight, eps = {}, None, None
        for k in f_exp:
            a, va = self._valid_first(f_exp[k], m_exp)
            b, vb = self._valid_first(f_pol[k], m_pol)
            m = min(a.shape[0], b.shape[0])
            if eps is None:  # one weight per (expert, policy) pair of samples, shared by its classes
                eps = uniform(m, 1, 1, dtype=a.dtype, device=a.device)
            mixed[k] = (eps * a[:m] + (1 - eps) * b[:m]).requires_grad_(True)
            weight = (va[:m] & vb[:m]).to(a.dtype)  # the same rows for every class
        d = self.discriminator
        if d.kind == "centralized":  # one logit per sample (logits() broadcasts it to every agent)
            total = d.nets["_joint"](mixed["_joint"]).sum()
        else:
            total = sum(v.sum() for v in d.logits(mixed).values())
        grads = torch.autograd.grad(total, list(mixed.values()), create_graph=True)
        sq = torch.cat([((gr.norm(dim=-1) - 1) ** 2 * weight[:, None]).reshape(-1) for gr in grads])
        count = sum(weight.sum() * gr.shape[-2] for gr in grads)
        return sq.sum() / count.clamp_min(1)

    def forward(self, tensordict: TensorDictBase, expert: TensorDictBase | None = None) -> TensorDictBase:
        if expert is None:
            expert = tensordict.get(self.tensor_keys.expert, None)
            if expert is None:
                raise MissingKeyError(
                    f"DiscriminatorLoss: no expert data: pass loss(policy_td, expert_td) or put "
                    f"the demos under {self.tensor_keys.expert!r}"
                )
        policy = (
            tensordict.exclude(self.tensor_keys.expert)
            if self.tensor_keys.expert in tensordict.keys()
            else tensordict
        )
        return TensorDict(self.terms(policy, expert), batch_size=[])
