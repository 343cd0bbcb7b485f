"""``MixTURELoss``: GAIL/PPO + lambda_BC * BC + lambda_MIM * MIM in one ``LossModule`` (paper eq. 2/4).

``forward(td, expert=None)`` returns (batch ``[]``):

* ``loss_objective``, ``loss_critic`` [, ``loss_entropy``] — PPO on the policy segments ``td`` ``[B, T]``
  (rewards already written by ``GAILReward`` + ``RewardNormalizer`` and advantages by
  ``compute_advantage``);
* ``loss_bc`` — ``bc_coef *`` NLL of the expert segments;
* ``loss_mim`` — ``mim_coef *`` message reconstruction on the policy segments;
* ``loss_own_fire``, ``own_fire_accuracy`` — with ``own_fire_coef > 0`` (not the paper's; FireCommander):
  ``own_fire_coef *`` each action agent's prediction of whether its own cell burns, on the policy segments
  and (with BC) the expert segments (mixture.objectives.own_fire);
* ``loss_discriminator`` — eq. 1 on the same policy and expert samples, for the discriminator's **own**
  optimiser (``make_optimizers``); the discriminator's inputs are data, so its loss reaches no policy
  parameter and the other terms reach no discriminator parameter: summing every ``loss_*`` and calling
  ``backward`` once is correct as long as the two optimisers step their own parameters.

Schedule note: the original trains the discriminator once per iteration, in 128 + 128 transition
minibatches, *before* the PPO epochs (docs/original.md#discriminator-training, and row 7 of
docs/original.md#differences-and-bugs). Inside this loss it is updated at every PPO minibatch (3 epochs);
to follow the original schedule set ``discriminator_coef=0`` and run a ``DiscriminatorLoss`` on its own
loop.

Expert segments come from ``td["expert"]`` (same batch as ``td``) or the ``expert`` argument (any number
of segments, same T). A coefficient at 0 (or a missing decoder / discriminator / expert batch) removes
the term **and its computation**. When BC is on, the policy runs once on the policy and expert segments
concatenated along the batch (each row is an independent sequence, so this is exact).

Fixes relative to the original (docs/original.md#untrained-modules, #discriminator-learning-rate): every
module — attention, LayerNorm, MIM decoder, discriminator — is a submodule of this loss and gets gradients
in one step (``test_every_parameter_gets_a_gradient``); ``make_optimizers`` honours the discriminator
learning rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from mixture.errors import InputError
from mixture.modules.critic import CentralCritic
from mixture.modules.discriminator import Discriminator
from mixture.modules.policy import MixturePolicy
from mixture.objectives._utils import LossMaskKey, make_adam
from mixture.objectives.bc import BCLoss
from mixture.objectives.discriminator import DiscriminatorLoss
from mixture.objectives.mim import MIMLoss
from mixture.objectives.own_fire import OwnCellFireLoss
from mixture.objectives.ppo import PPOLoss


class MixTURELoss(LossMaskKey, LossModule):
    """Composite loss of MixTURE (and, with other coefficients / modules, of every baseline).

    Args:
        policy, critic: the ``MixturePolicy`` and ``CentralCritic``.
        discriminator: optional ``Discriminator`` (``loss_discriminator``).
        mim_decoder: optional MIM decoder (``loss_mim``).
        bc_coef: lambda_BC (10^-1 .. 10^-0.5 in the paper; 0 disables BC).
        mim_coef: lambda_MIM (0.1 easy, 0.01 medium/hard; 0 disables MIM). Default 0.01 with a decoder, 0
            without; > 0 without a decoder is refused (the term would silently be missing).
        discriminator_coef: weight of ``loss_discriminator`` (0 disables it here).
        clip_epsilon, critic_coeff, entropy_coeff, gamma, lmbda: PPO (0.2, 1, 0, 0.99, 0.5; TorchRL's
            spellings, ``critic_coef`` / ``entropy_coef`` are deprecated aliases).
        gp_coef: discriminator gradient penalty (0).
        own_fire_coef: weight of the own-cell fire prediction (0: no term, no head); its head is built
            after every other module, so a run without it initialises exactly as before.

    Each coefficient lives in one place: ``bc_coef`` / ``mim_coef`` read and set the sub-losses' ``coef``.
    """

    @dataclass
    class _AcceptedKeys(PPOLoss._AcceptedKeys):
        """PPO's keys (forwarded to the PPO term) plus the expert sub-TensorDict and the own-cell fire
        label (forwarded to the own-fire term)."""

        expert: NestedKey = "expert"
        label: str = "own_cell_fire"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        policy: MixturePolicy,
        critic: CentralCritic,
        discriminator: Discriminator | None = None,
        mim_decoder=None,
        *,
        bc_coef: float = 0.1,
        mim_coef: float | None = None,
        discriminator_coef: float = 1.0,
        clip_epsilon: float = 0.2,
        critic_coeff: float | None = None,
        entropy_coeff: float | None = None,
        gamma: float = 0.99,
        lmbda: float = 0.5,
        gp_coef: float = 0.0,
        own_fire_coef: float = 0.0,
        **deprecated,
    ) -> None:
        unknown = sorted(set(deprecated) - {"critic_coef", "entropy_coef"})  # the old spellings go to PPOLoss
        if unknown:
            raise TypeError(f"MixTURELoss got unexpected keyword arguments {unknown}")
        super().__init__()
        self.policy, self.critic = policy, critic
        self.ppo = PPOLoss(
            policy,
            critic,
            clip_epsilon=clip_epsilon,
            critic_coeff=critic_coeff,
            entropy_coeff=entropy_coeff,
            gamma=gamma,
            lmbda=lmbda,
            **deprecated,
        )
        self.bc = BCLoss(policy, bc_coef)
        if mim_coef is None:  # the default: 0.01 with a decoder, no MIM term without one
            mim_coef = 0.01 if mim_decoder is not None else 0.0
        if mim_coef and mim_decoder is None:
            raise InputError(f"mim_coef={mim_coef} needs a MIM decoder (MixTURELoss(..., mim_decoder=...)); "
                             "without one the MIM term would be dropped")
        self.mim = MIMLoss(policy, mim_decoder, mim_coef) if mim_decoder is not None else None
        self.disc = DiscriminatorLoss(discriminator, gp_coef=gp_coef) if discriminator is not None else None
        self.discriminator_coef = discriminator_coef
        self.own_fire = OwnCellFireLoss(policy, own_fire_coef) if own_fire_coef > 0 else None

    @property
    def bc_coef(self) -> float:
        """lambda_BC, stored once: ``self.bc.coef``."""
        return self.bc.coef

    @bc_coef.setter
    def bc_coef(self, value: float) -> None:
        self.bc.coef = value

    @property
    def mim_coef(self) -> float:
        """lambda_MIM, stored once: ``self.mim.coef`` (0 without a decoder)."""
        return 0.0 if self.mim is None else self.mim.coef

    @mim_coef.setter
    def mim_coef(self, value: float) -> None:
        if self.mim is None:
            if value:
                raise InputError("mim_coef > 0 needs a MIM decoder (MixTURELoss(..., mim_decoder=...))")
            return
        self.mim.coef = value

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        keys = {k: v for k, v in kwargs.items()}
        ppo_keys = {k: v for k, v in keys.items() if k in PPOLoss._AcceptedKeys.__dataclass_fields__}
        if ppo_keys:
            self.ppo.set_keys(**ppo_keys)
        for sub, names in (
            (self.bc, ("action", "message", "mask")),
            (self.mim, ("mask",)),
            (self.disc, ("mask", "action", "message")),  # the expert td is this loss's to read
            (self.own_fire, ("label", "mask")),
        ):
            if sub is not None:
                chosen = {k: v for k, v in keys.items() if k in names}
                if chosen:
                    sub.set_keys(**chosen)

    def _mask_subs(self) -> list:
        return [s for s in (self.ppo, self.bc, self.mim, self.disc, self.own_fire) if s is not None]

    @property
    def discriminator(self) -> Discriminator | None:
        return None if self.disc is None else self.disc.discriminator

    def compute_advantage(self, td: TensorDictBase) -> TensorDictBase:
        """GAE on the collected ``[*E, T]`` batch (see ``PPOLoss.compute_advantage``)."""
        return self.ppo.compute_advantage(td)

    def make_value_estimator(self, value_type=None, **hyperparams) -> MixTURELoss:
        """TorchRL's API, forwarded to the PPO term (``ValueEstimators.GAE`` only)."""
        self.ppo.make_value_estimator(value_type, **hyperparams)
        self.value_type = self.ppo.value_type
        self._value_estimator = self.ppo.value_estimator
        return self

    @property
    def in_keys(self) -> list:
        """Every key ``forward`` may read: the PPO term's (which include the observations and the configured
        actions / messages the discriminator reads) and the expert sub-td."""
        keys = [*self.ppo.in_keys, self.tensor_keys.expert]
        if self.own_fire is not None:
            keys.append((self.own_fire.group, self.tensor_keys.label))
        return keys

    @property
    def out_keys(self) -> list[str]:
        keys = list(self.ppo.out_keys)
        if self.bc_coef > 0:
            keys.append("loss_bc")
        if self.mim is not None and self.mim_coef > 0:
            keys.append("loss_mim")
        if self.own_fire is not None:
            keys += ["loss_own_fire", "own_fire_accuracy"]
        if self.disc is not None and self.discriminator_coef > 0:
            keys += ["loss_discriminator", "d_expert", "d_policy"]
            if self.disc.gp_coef > 0:
                keys.append("loss_gradient_penalty")
        return keys

    def discriminator_parameters(self) -> list[torch.nn.Parameter]:
        return [] if self.disc is None else list(self.disc.discriminator.parameters())

    def policy_parameters(self) -> list[torch.nn.Parameter]:
        """Every trainable parameter except the discriminator's (policy, comm, critic, MIM decoder)."""
        skip = {id(p) for p in self.discriminator_parameters()}
        return [p for p in self.parameters() if id(p) not in skip]  # parameters() yields each one once

    def make_optimizers(self, lr: float = 1e-3, discriminator_lr: float = 1e-3, **kwargs):
        """``(Adam(policy_parameters, lr, **kwargs), Adam(discriminator, discriminator_lr) or None)``, both
        honouring their lr (the original discriminators silently trained at 1e-3,
        docs/original.md#discriminator-learning-rate; 1e-3 is the default for that reason, the paper's
        Table 4 says 1e-5). ``kwargs`` (e.g. ``weight_decay``) go to the policy optimiser. The trainer
        builds its optimisers here."""
        pol = make_adam(self.policy_parameters(), lr=lr, **kwargs)
        dis = self.disc.make_optimizer(discriminator_lr) if self.disc else None
        return pol, dis

    def _evaluate(self, td: TensorDictBase, expert: TensorDictBase | None):
        """One policy forward over policy (+ expert) segments; returns the two evaluated tds."""
        if expert is None:
            return self.policy.evaluate(td.copy()), None
        if expert.batch_size[-1:] != td.batch_size[-1:] or expert.batch_dims != td.batch_dims:
            return self.policy.evaluate(td.copy()), self.policy.evaluate(expert.copy())
        keys = list(self.policy.in_keys)
        a = td.select(*keys, strict=False)
        b = expert.select(*keys, strict=False)
        for key in keys:  # demos usually have no stored state: zeros (and no reset flag: False)
            if (key in a.keys(True)) != (key in b.keys(True)):
                src, dst = (a, b) if key in a.keys(True) else (b, a)
                v = src.get(key)
                dst.set(key, v.new_zeros(*dst.batch_size, *v.shape[src.batch_dims :]))
        both = self.policy.evaluate(torch.cat([a, b], 0))
        n = td.batch_size[0]
        return both[:n], both[n:]

    def forward(self, tensordict: TensorDictBase, expert: TensorDictBase | None = None) -> TensorDictBase:
        """``tensordict``: policy segments ``[B, T]``; ``expert``: demo segments ``[B', T]`` (optional)."""
        if tensordict.batch_dims < 2:
            raise InputError(f"MixTURELoss needs [B, T] segments (time last); got batch "
                             f"{list(tensordict.batch_size)}")
        key = self.tensor_keys.expert
        nested = key in tensordict.keys(include_nested=True)  # ("data", "expert") as well as "expert"
        if expert is None and nested:
            expert = tensordict.get(key)
        policy_td = tensordict.exclude(key) if nested else tensordict
        use_bc = self.bc_coef > 0 and expert is not None
        use_disc = self.disc is not None and self.discriminator_coef > 0 and expert is not None
        evaluated, evaluated_expert = self._evaluate(policy_td, expert if use_bc else None)
        out = self.ppo.terms(policy_td, evaluated)
        if use_bc:
            out.update(self.bc.terms(expert, evaluated_expert))
        if self.mim is not None and self.mim_coef > 0:
            out.update(self.mim.terms(policy_td, evaluated))
        if self.own_fire is not None:
            out.update(self.own_fire.terms(policy_td, evaluated))
            if use_bc:  # the demonstrations carry the label too: the expert segments' term is added
                out["loss_own_fire"] = out["loss_own_fire"] + self.own_fire.terms(
                    expert, evaluated_expert)["loss_own_fire"]
        if use_disc:
            d = self.disc.terms(policy_td, expert)
            d["loss_discriminator"] = self.discriminator_coef * d["loss_discriminator"]
            out.update(d)
        return TensorDict(out, batch_size=[])
