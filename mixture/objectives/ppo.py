"""PPO for heterogeneous agent groups, written from one policy forward pass (docs/original.md#ppotrainer).

Per agent i (all groups, any sizes):

* ``ratio = exp(log pi(a, m | history) - action_log_prob)`` (joint action + message log-prob);
* advantages standardised per agent within the minibatch, ``(A - mean) / (std + 1e-8)``;
* ``L_pi_i = -mean(min(ratio A, clip(ratio, 1 - 0.2, 1 + 0.2) A))``, ``L_V_i = mean((V_i - target_i)^2)``
  (no value clipping);
* ``loss_objective = sum_i L_pi_i``, ``loss_critic = critic_coeff * sum_i L_V_i`` (coefficient 1), optional
  ``loss_entropy = -entropy_coeff * sum_i mean(H_i)`` (default 0, i.e. absent, as in the original).

``compute_advantage(td)`` runs GAE with gamma 0.99, lambda 0.5 on the full ``[*E, T]`` collected batch
(time last) with TorchRL's ``generalized_advantage_estimate``, per agent reward ``("next", g, "reward")``;
``done`` is used as ``terminated`` by default (time limit as terminal, as the original;
``set_keys(terminated="terminated")`` bootstraps truncated episodes instead). The critic of ``s_{t+1}`` needs
the other agents' actions at ``t+1``: they are read from step ``t+1`` of the batch. Where they are unknown —
the last step of each row, and a step that ends its episode (step ``t+1`` then belongs to the next episode)
— the actions of step ``t`` stand in. Call it before cutting segments, and again each epoch to recompute
with the current critic. TorchRL's spelling works too: ``loss.make_value_estimator(ValueEstimators.GAE,
gamma=..., lmbda=...)`` sets the parameters and ``loss.value_estimator(td)`` runs ``compute_advantage``
(GAE is the only estimator: the critic reads every group and the other agents' next actions, which
TorchRL's single-key estimators cannot express).

Deliberately unlike TorchRL's ``ClipPPOLoss``: one recurrent policy forward serves every group (TorchRL's
loss runs the actor once per call on one action key); advantages are standardised per agent; there is no
value clipping. Coefficients use TorchRL's spellings ``critic_coeff`` / ``entropy_coeff`` (the old
``critic_coef`` / ``entropy_coef`` still work, with a ``DeprecationWarning``).

Keys read (per group ``g``, leaf names configurable with ``set_keys``): ``(g, "observation")``,
``(g, "action")`` [``(g, "message")``], ``(g, "action_log_prob")``, ``(g, "advantage")``,
``(g, "value_target")``, ``(g, "rhs")``, ``"is_init"``, optional ``("collector", "mask")``.
Written by ``compute_advantage``: ``(g, "advantage")``, ``(g, "value_target")``, ``(g, "state_value")``
``[*E, T, n_g, 1]``. The input of ``forward`` is not modified (the policy runs on a shallow copy).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule, ValueEstimators
from torchrl.objectives.value.functional import generalized_advantage_estimate

from mixture.errors import InputError
from mixture.modules.critic import CentralCritic
from mixture.modules.noise import in_vmap
from mixture.modules.policy import MixturePolicy
from mixture.objectives._utils import LossMaskKey, agent_mean, agent_standardize, read_mask, require


def _gae_out_of_place(gamma: float, lmbda: float, state_value: torch.Tensor, next_state_value: torch.Tensor,
                      reward: torch.Tensor, done: torch.Tensor, terminated: torch.Tensor):
    """``torchrl``'s ``generalized_advantage_estimate`` (time dim -2), the same arithmetic in the same order,
    without its in-place writes into a fresh buffer, which ``torch.vmap`` (a group of seeds) refuses."""
    not_done, not_terminated = (~done).int(), (~terminated).int()
    delta = reward + (gamma * not_terminated * next_state_value) - state_value
    discount = lmbda * gamma * not_done
    steps, prev = [], 0
    for t in reversed(range(delta.shape[-2])):
        prev = delta[..., t, :] + prev * discount[..., t, :]
        steps.append(prev)
    advantage = torch.stack(steps[::-1], dim=-2)
    return advantage, advantage + state_value


def deprecated_coeff(new: str, value: float | None, old: str, kwargs: dict, default: float) -> float:
    """``value`` of the TorchRL spelling ``new``, or of the deprecated ``old`` one popped from ``kwargs``."""
    if old in kwargs:
        warnings.warn(f"{old!r} is deprecated; use {new!r} (TorchRL's spelling)", DeprecationWarning,
                      stacklevel=3)
        if value is not None:
            raise TypeError(f"pass either {new!r} or the deprecated {old!r}, not both")
        value = kwargs.pop(old)
    return default if value is None else value


class _GroupGAE:
    """What ``PPOLoss.value_estimator`` returns: ``estimator(td)`` runs the loss's multi-group GAE."""

    value_type = ValueEstimators.GAE

    def __init__(self, loss: PPOLoss) -> None:
        self._loss = loss

    @property
    def gamma(self) -> float:
        return self._loss.gamma

    @property
    def lmbda(self) -> float:
        return self._loss.lmbda

    def __call__(self, tensordict: TensorDictBase, **kwargs) -> TensorDictBase:
        return self._loss.compute_advantage(tensordict)


class PPOLoss(LossMaskKey, LossModule):
    """Clipped PPO + value loss over all groups from a single recurrent policy forward.

    Args:
        policy: a ``MixturePolicy``; critic: a ``CentralCritic``.
        clip_epsilon: 0.2. critic_coeff: 1.0. entropy_coeff: 0.0 (no entropy term unless > 0).
        gamma, lmbda: GAE parameters (0.99, 0.5 in every MixTURE script).
        normalize_advantage: per agent, per minibatch (True).
    """

    default_value_estimator = ValueEstimators.GAE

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
        critic_coeff: float | None = None,
        entropy_coeff: float | None = None,
        gamma: float = 0.99,
        lmbda: float = 0.5,
        normalize_advantage: bool = True,
        advantage_eps: float = 1e-8,
        **deprecated,
    ) -> None:
        critic_coeff = deprecated_coeff("critic_coeff", critic_coeff, "critic_coef", deprecated, 1.0)
        entropy_coeff = deprecated_coeff("entropy_coeff", entropy_coeff, "entropy_coef", deprecated, 0.0)
        if deprecated:
            raise TypeError(f"PPOLoss got unexpected keyword arguments {sorted(deprecated)}")
        super().__init__()
        self.policy, self.critic = policy, critic
        self.spec = policy.agent_groups
        self.clip_epsilon, self.critic_coeff, self.entropy_coeff = clip_epsilon, critic_coeff, entropy_coeff
        self.gamma, self.lmbda = gamma, lmbda
        self.normalize_advantage, self.advantage_eps = normalize_advantage, advantage_eps

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams) -> PPOLoss:
        """TorchRL's constructor of the value estimator: only ``ValueEstimators.GAE`` (the default; TorchRL's
        string aliases ``"gae"`` / ``"GAE"`` too), with ``gamma`` / ``lmbda`` hyper-parameters (``device`` and
        ``differentiable``, of TorchRL's ``default_value_kwargs``, are accepted and ignored: GAE here runs
        without gradient)."""
        value_type = self.default_value_estimator if value_type is None else value_type
        if isinstance(value_type, str) and value_type.lower() == ValueEstimators.GAE.name.lower():
            value_type = ValueEstimators.GAE
        if value_type != ValueEstimators.GAE:
            raise NotImplementedError(
                f"PPOLoss implements only ValueEstimators.GAE (multi-group GAE with a centralised critic); "
                f"got {value_type!r}")
        hyperparams.pop("device", None)
        hyperparams.pop("differentiable", None)
        unknown = sorted(set(hyperparams) - {"gamma", "lmbda"})
        if unknown:
            raise TypeError(f"make_value_estimator: unknown hyper-parameters {unknown}; allowed: gamma, "
                            "lmbda")
        self.gamma = hyperparams.get("gamma", self.gamma)
        self.lmbda = hyperparams.get("lmbda", self.lmbda)
        self.value_type = value_type
        self._value_estimator = _GroupGAE(self)
        return self

    @property
    def in_keys(self) -> list:
        """Every key ``forward`` reads (TorchRL's ``LossModule.in_keys``)."""
        k = self.tensor_keys
        keys = list(self.policy.in_keys)
        for g in self.spec.groups:
            leaves = [k.action, k.sample_log_prob, k.advantage]
            if self.spec.comm_size:
                leaves.append(k.message)
            if self.critic_coeff > 0:
                leaves.append(k.value_target)
            keys += [(g, leaf) for leaf in leaves]  # the critic reads these actions / messages too
        keys.append(k.mask)
        return [key for key in dict.fromkeys(keys) if key is not None]  # None: masking off

    @property
    def out_keys(self) -> list[str]:
        keys = ["loss_objective", "clip_fraction", "kl_approx"]
        if self.entropy_coeff > 0:
            keys.append("loss_entropy")
        if self.critic_coeff > 0:
            keys.append("loss_critic")
        return keys

    # ------------------------------------------------------------------ advantages
    @torch.no_grad()
    def compute_advantage(self, td: TensorDictBase) -> TensorDictBase:
        """GAE on a ``[*E, T]`` batch (time last); writes advantage / value_target / state_value."""
        if td.batch_dims < 1:
            raise InputError("compute_advantage needs a [*E, T] batch with time as the last dim")
        keys = self.tensor_keys
        cur = self._critic_input(td, "PPOLoss.compute_advantage")
        nxt = self._next_critic_input(td)
        # V(s_t) and V(s_{t+1}) in one critic call: the critic draws one within-class order per call, so two
        # calls would give delta_t's V(s_{t+1}) and step t+1's baseline different orders and the V terms of
        # GAE would not cancel (the original evaluates the rollout's values once)
        n = td.shape[0]
        both = self.critic(torch.cat([cur, nxt], 0))
        v, v_next = both[:n], both[n:]
        for g in self.spec.groups:
            value = v.get((g, self.critic.value_key))
            next_value = v_next.get((g, self.critic.value_key))
            reward = require(td, ("next", g, keys.reward), "PPOLoss.compute_advantage")
            done = self._flag(td, g, keys.done, value.shape)
            terminated = self._flag(td, g, keys.terminated, value.shape)
            t = lambda x: x.movedim(-3, -2)  # noqa: E731  [*E, T, n, 1] -> [*E, n, T, 1]
            gae = _gae_out_of_place if in_vmap() else generalized_advantage_estimate
            adv, target = gae(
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

    def _next_critic_input(self, td: TensorDictBase) -> TensorDictBase:
        """The critic's inputs at ``s_{t+1}`` of a ``[*E, T]`` batch: the next observations and ``a_{t+1}``
        (``a_t`` where it is unknown: the row's last step, and a step that ends its episode)."""
        keys = self.tensor_keys
        nxt = TensorDict(batch_size=td.batch_size, device=td.device)
        for g in self.spec.groups:
            nxt.set((g, "observation"), require(td, ("next", g, "observation"), "PPOLoss.compute_advantage"))
            shape = require(td, (g, keys.action), "PPOLoss.compute_advantage").shape + (1,)
            ends = self._flag(td, g, keys.done, shape).squeeze(-1)
            ends = torch.cat([ends[..., :-1, :], torch.ones_like(ends[..., -1:, :])], dim=-2)
            leaves = {"action": keys.action, "message": keys.message} if self.spec.comm_size else {
                "action": keys.action}
            for name, leaf in leaves.items():
                a = td.get((g, leaf))
                nxt.set((g, name), torch.where(ends, a, torch.cat([a[..., 1:, :], a[..., -1:, :]], dim=-2)))
        return nxt

    def _critic_input(self, td: TensorDictBase, what: str) -> TensorDictBase:
        """The critic's inputs under its own key names, read from the configured ``action`` / ``message``
        keys (so ``set_keys(action=...)`` reaches the critic too); a missing key is named with ``what``."""
        keys = self.tensor_keys
        out = TensorDict(batch_size=td.batch_size, device=td.device)
        for g in self.spec.groups:
            out.set((g, "observation"), require(td, (g, "observation"), what))
            out.set((g, "action"), require(td, (g, keys.action), what))
            if self.spec.comm_size:
                out.set((g, "message"), require(td, (g, keys.message), what))
        return out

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
            with_entropy=self.entropy_coeff > 0,
            action_key=keys.action,
            message_key=keys.message,
        )
        zero = next(iter(lps.values()))[0].new_zeros(())
        out = {"loss_objective": zero, "clip_fraction": zero, "kl_approx": zero}
        if self.entropy_coeff > 0:
            out["loss_entropy"] = zero
        values = None
        if self.critic_coeff > 0:
            out["loss_critic"] = zero
            values = self.critic(self._critic_input(td, "PPOLoss"))
        n_total = 0
        for g, (lp, ent) in lps.items():
            old = require(td, (g, keys.sample_log_prob), "PPOLoss").detach()
            adv = require(td, (g, keys.advantage), "PPOLoss").detach()
            adv = adv.squeeze(-1) if adv.dim() == lp.dim() + 1 else adv
            if adv.shape != lp.shape or old.shape != lp.shape:
                raise InputError(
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
                    out["loss_entropy"] - self.entropy_coeff * agent_mean(ent, mask, bd).sum()
                )
            if values is not None:
                target = require(td, (g, keys.value_target), "PPOLoss").detach()
                v = values.get((g, self.critic.value_key))
                if target.shape != v.shape:
                    raise InputError(
                        f"PPOLoss: group {g!r}: value {tuple(v.shape)} vs value_target {tuple(target.shape)}"
                    )
                out["loss_critic"] = (
                    out["loss_critic"] + self.critic_coeff * agent_mean((v - target) ** 2, mask, bd).sum()
                )
        out["clip_fraction"] = out["clip_fraction"] / n_total
        out["kl_approx"] = out["kl_approx"] / n_total
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``tensordict``: ``[B, T]`` segments (time last). Returns ``loss_objective``, ``loss_critic``
        [, ``loss_entropy``] and the diagnostics ``clip_fraction``, ``kl_approx`` (batch ``[]``)."""
        if tensordict.batch_dims < 2:
            raise InputError(f"PPOLoss needs [B, T] segments (time last); got batch "
                             f"{list(tensordict.batch_size)}")
        evaluated = self.policy.evaluate(tensordict.copy())
        return TensorDict(self.terms(tensordict, evaluated), batch_size=[])
