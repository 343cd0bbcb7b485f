"""TorchRL modules of MixTURE: recurrent per-class policy, communication, critic, MIM, discriminators.

Factories (what an algorithm configuration composes):

* ``make_policy(spec, width=64, comm="attention" | "concat" | "none")`` -> ``MixturePolicy``
* ``make_critic(spec, width=64)`` -> ``CentralCritic``
* ``make_discriminator(spec, kind="mixed" | "decentralized" | "centralized", width=64)`` -> ``Discriminator``
* ``make_mim_decoder(spec, hidden, kind="attention" | "mlp")``
* ``GAILReward(discriminator)``, ``RewardNormalizer(spec)``

``spec`` is an ``AgentGroups``, an ``mixture.envs.presets.EnvConfig`` or a preset name.
"""

from mixture.modules.actor import RecurrentEncoder
from mixture.modules.comm import AttentionComm, ConcatComm, NoComm, make_comm
from mixture.modules.critic import CentralCritic, make_critic
from mixture.modules.discriminator import Discriminator, GAILReward, gail_reward, make_discriminator
from mixture.modules.heads import CategoricalSampler, GroupHeads
from mixture.modules.mim import AttentionMimDecoder, MLPMimDecoder, make_mim_decoder
from mixture.modules.normalization import RewardNormalizer
from mixture.modules.policy import MixturePolicy, make_policy
from mixture.modules.shuffle import ClassGather
from mixture.modules.spec import AgentGroups

__all__ = [
    "AgentGroups",
    "AttentionComm",
    "AttentionMimDecoder",
    "CategoricalSampler",
    "CentralCritic",
    "ClassGather",
    "ConcatComm",
    "Discriminator",
    "GAILReward",
    "GroupHeads",
    "MLPMimDecoder",
    "MixturePolicy",
    "NoComm",
    "RecurrentEncoder",
    "RewardNormalizer",
    "gail_reward",
    "make_comm",
    "make_critic",
    "make_discriminator",
    "make_mim_decoder",
    "make_policy",
]
