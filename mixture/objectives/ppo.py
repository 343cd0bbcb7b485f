"""PPO for heterogeneous agent groups, written from one policy forward pass (SPEC §7.1).

Per agent i (all groups, any sizes):

* ``ratio = exp(log pi(a, m | history) - action_log_prob)`` (joint action + message log-prob);
* advantages standardised per agent within the minibatch, ``(A - mean) / (std + 1e-8)``;
* ``L_pi_i = -mean(min(ratio A, clip(ratio, 1 - 0.2, 1 + 0.2) A))``, ``L_V_i = mean((V_i - target_i)^2)``
  (no value clipping);
* ``loss_objective = sum_i L_pi_i``, ``loss_critic = critic_coef * sum_i L_V_i`` (coefficient 1), optional
  ``loss_entropy = -entropy_coef * sum_i mean(H_i)`` (default 0, i.e. absent, as in the original).

``compute_advantage(td)`` (alias ``value_estimator``) runs GAE with gamma 0.99, lambda 0.5 on the full
``[*E, T]`` collected batch (time last) with TorchRL's ``generalized_advantage_estimate``, per agent
reward ``("next", g, "reward")``; ``done`` is used as ``terminated`` by default (time limit as terminal,
as the original; ``set_keys(terminated="terminated")`` bootstraps truncated episodes instead). The critic of
``s_{t+1}`` needs the other agents' actions at ``t+1``: they are read from step ``t+1`` of the batch; for the
last step of each row (unknown next actions) the actions of step ``t`` stand in. Call it
before cutting segments, and again each epoch to recompute with the current critic.

Keys read (per group ``g``, leaf names configurable with ``set_keys``): ``(g, "observation")``,
``(g, "action")`` [``(g, "message")``], ``(g, "action_log_prob")``, ``(g, "advantage")``,
``(g, "value_target")``, ``(g, "rhs")``, ``"is_init"``, optional ``("collector", "mask")``.
Written by ``compute_advantage``: ``(g, "advantage")``, ``(g, "value_target")``, ``(g, "state_value")``
``[*E, T, n_g, 1]``. The input of ``forward`` is not modified (the policy runs on a shallow copy).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule
from torchrl.objectives.value.functional import generalized_advantage_estimate

from mixture.modules.critic import CentralCritic
from mixture.modules.policy import MixturePolicy
from mixture.objectives._utils import agent_mean, agent_standardize, read_mask, require


class PPOLoss(LossModule):
    """Clipped PPO + value loss over all groups from a single recurrent policy forward.

    Args:
        policy: a ``MixturePolicy``; critic: a ``CentralCritic``.
        clip_epsilon: 0.2. critic_coef: 1.0. entropy_coef: 0.0 (no entropy term unless > 0).
        gamma, lmbda: GAE parameters (0.99, 0.5 in every MixTURE script).
        normalize_advantage: per agent, per minibatch (True).
    """

    @dataclass
    class _AcceptedKeys:
        action: str = "action"
        message: str = "message"
        sample_log_prob: str = "action_log_prob"
        value: str = "state_value"
        advantage: str = "advantage"
        value_target: str = "value_target"
        reward: str = "reward"
        done: str = "done"
        terminated: str = "done"
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        policy: MixturePolicy,
        critic: CentralCritic,
        *,
        clip_epsilon: float = 0.2,
        critic_coef: float = 1.0,
        entropy_coef: float = 0.0,
        gamma: float = 0.99,
        lmbda: float = 0.5,
        normalize_advantage: bool = True,
        advantage_eps: float = 1e-8,
    ) -> None:
        super().__init__()
        self.policy, self.critic = policy, critic
        self.spec = policy.agent_groups
        self.clip_epsilon, self.critic_coef, self.entropy_coef = clip_epsilon, critic_coef, entropy_coef
        self.gamma, self.lmbda = gamma, lmbda
        self.normalize_advantage, self.advantage_eps = normalize_advantage, advantage_eps

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    # ------------------------------------------------------------------ advantages
    @torch.no_grad()
    def compute_advantage(self, td: TensorDictBase) -> TensorDictBase:
        """GAE on a ``[*E, T]`` batch (time last); writes advantage / value_target / state_value."""
        if td.batch_dims < 1:
            raise ValueError("compute_advantage needs a [*E, T] batch with time as the last dim")
        keys = self.tensor_keys
        v = self.critic(td.select(*self.critic.in_keys, strict=False).copy())
        nxt = TensorDict(batch_size=td.batch_size, device=td.device)
        for g in self.spec.groups:
            nxt.set((g, "observation"), require(td, ("next", g, "observation"), "PPOLoss.compute_advantage"))
            for leaf in (keys.action, keys.message) if self.spec.comm_size else (keys.action,):
                a = td.get((g, leaf))
                nxt.set((g, leaf), torch.cat([a[..., 1:, :], a[..., -1:, :]], dim=-2))  # a_{t+1}; last: a_T
        v_next = self.critic(nxt)
        for g in self.spec.groups:
            value = v.get((g, self.critic.value_key))
            next_value = v_next.get((g, self.critic.value_key))
            reward = require(td, ("next", g, keys.reward), "PPOLoss.compute_advantage")
            done = self._flag(td, g, keys.done, value.shape)
            terminated = self._flag(td, g, keys.terminated, value.shape)
            t = lambda x: x.movedim(-3, -2)  # noqa: E731  [*E, T, n, 1] -> [*E, n, T, 1]
            adv, target = generalized_advantage_estimate(
                self.gamma,
                self.lmbda,
                t(value),
                t(next_value),
                t(reward.to(value.dtype)),
                t(done),
                t(terminated),
            )
            td.set((g, keys.advantage), adv.movedim(-2, -3))
            td.set((g, keys.value_target), target.movedim(-2, -3))
            td.set((g, keys.value), value)
        return td

    value_estimator = compute_advantage  # TorchRL spelling

    @staticmethod
    def _flag(td: TensorDictBase, g: str, leaf: str, shape) -> torch.Tensor:
        flag = td.get(("next", g, leaf), None)
        if flag is None:
            flag = require(td, ("next", leaf), "PPOLoss.compute_advantage")  # root [*E, T, 1]
            flag = flag.unsqueeze(-2)
        return flag.bool().expand(shape)

    # ------------------------------------------------------------------ losses
    def terms(self, td: TensorDictBase, evaluated: TensorDictBase) -> dict[str, torch.Tensor]:
        """PPO terms from a td whose logits were computed by ``policy.evaluate`` (``evaluated``)."""
        keys, bd = self.tensor_keys, td.batch_dims
        mask = read_mask(td, keys.mask)
        lps = self.policy.log_prob(
            evaluated,
            td,
            with_entropy=self.entropy_coef > 0,
            action_key=keys.action,
            message_key=keys.message,
        )
        zero = next(iter(lps.values()))[0].new_zeros(())
        out = {"loss_objective": zero, "clip_fraction": zero, "kl_approx": zero}
        if self.entropy_coef > 0:
            out["loss_entropy"] = zero
        values = None
        if self.critic_coef > 0:
            out["loss_critic"] = zero
            values = self.critic(td.select(*self.critic.in_keys, strict=False).copy())
        n_total = 0
        for g, (lp, ent) in lps.items():
            old = require(td, (g, keys.sample_log_prob), "PPOLoss").detach()
            adv = require(td, (g, keys.advantage), "PPOLoss").detach()
            adv = adv.squeeze(-1) if adv.dim() == lp.dim() + 1 else adv
            if adv.shape != lp.shape or old.shape != lp.shape:
                raise ValueError(
                    f"PPOLoss: group {g!r}: log-prob {tuple(lp.shape)}, stored log-prob "
                    f"{tuple(old.shape)} and advantage {tuple(adv.shape)} do not match"
                )
            if self.normalize_advantage:
                adv = agent_standardize(adv, mask, bd, self.advantage_eps)
            log_ratio = lp - old
            ratio = log_ratio.exp()
            surr = torch.minimum(ratio * adv, ratio.clamp(1 - self.clip_epsilon, 1 + self.clip_epsilon) * adv)
            out["loss_objective"] = out["loss_objective"] - agent_mean(surr, mask, bd).sum()
            with torch.no_grad():
                clipped = ((ratio - 1).abs() > self.clip_epsilon).to(lp.dtype)
                out["clip_fraction"] = out["clip_fraction"] + agent_mean(clipped, mask, bd).sum()
                out["kl_approx"] = out["kl_approx"] + agent_mean((ratio - 1) - log_ratio, mask, bd).sum()
            n_total += lp.shape[-1]
            if ent is not None:
                out["loss_entropy"] = (
                    out["loss_entropy"] - self.entropy_coef * agent_mean(ent, mask, bd).sum()
                )
            if values is not None:
                target = require(td, (g, keys.value_target), "PPOLoss").detach()
                v = values.get((g, self.critic.value_key))
                if target.shape != v.shape:
                    raise ValueError(
                        f"PPOLoss: group {g!r}: value {tuple(v.shape)} vs value_target {tuple(target.shape)}"
                    )
                out["loss_critic"] = (
                    out["loss_critic"] + self.critic_coef * agent_mean((v - target) ** 2, mask, bd).sum()
                )
        out["clip_fraction"] = out["clip_fraction"] / n_total
        out["kl_approx"] = out["kl_approx"] / n_total
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``tensordict``: ``[B, T]`` segments (time last). Returns ``loss_objective``, ``loss_critic``
        [, ``loss_entropy``] and the diagnostics ``clip_fraction``, ``kl_approx`` (batch ``[]``)."""
        if tensordict.batch_dims < 1:
            raise ValueError("PPOLoss needs [B, T] segments (time last), got a batch-less TensorDict")
        evaluated = self.policy.evaluate(tensordict.copy())
        return TensorDict(self.terms(tensordict, evaluated), batch_size=[])
