"""The recurrent multi-agent policy: encoder + GRU per class -> communication -> heads -> sampler.

``make_policy(spec, width=64, comm="attention")`` returns a ``MixturePolicy``, a ``TensorDictSequential``
that a TorchRL ``Collector`` / ``env.rollout`` can run step by step. Build its primer with
``policy.make_tensordict_primer()`` (append it to the env, together with ``InitTracker``).

Keys read: ``(g, "observation")``, ``(g, "rhs")``, ``"is_init"``.
Keys written: ``(g, "embedding")`` (GRU output ``h_i``), ``(g, "comm_embedding")``, ``(g, "logits")``
[``(g, "message_logits")``], ``(g, "action")`` [``(g, "message")``], ``(g, "action_log_prob")``,
``("next", g, "rhs")``.

With ``comm_memory=True`` (not the paper's; docs/training.md, "Memory of the channel") a second per-class
``Linear + ReLU -> GRU`` after the channel integrates what each agent received over time: its
``(g, "comm_embedding")`` becomes that GRU's output, with its own state ``(g, "comm_rhs")``. In the paper's
policy the channel comes after the GRU, so an agent cannot remember what it was told: what a receiver
needs from a past message must stay in the sender's own GRU and be sent again.

Inside a ``LossModule`` (recurrent mode) ``policy.evaluate(td)`` recomputes the logits over ``[B, T]``
segments without sampling; ``policy.log_prob(td)`` gives the stored actions' joint log-probabilities.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.envs import TensorDictPrimer

from mixture.errors import InputError
from mixture.modules.actor import RecurrentEncoder
from mixture.modules.comm import make_comm
from mixture.modules.heads import CategoricalSampler, GroupHeads, joint_log_prob
from mixture.modules.spec import AgentGroups


class MixturePolicy(TensorDictSequential):
    """``TensorDictSequential(RecurrentEncoder, comm, [memory,] GroupHeads, CategoricalSampler)``."""

    _owns_tensordict_primers = True  # get_primers_from_module: use our primer, do not collect children twice

    def __init__(
        self,
        spec: AgentGroups,
        encoder: RecurrentEncoder,
        comm,
        heads: GroupHeads,
        sampler: CategoricalSampler,
        memory: RecurrentEncoder | None = None,
    ) -> None:
        super().__init__(encoder, comm, *([memory] if memory is not None else []), heads, sampler)
        # Not ``spec``: TorchRL collectors read a module's ``spec`` as its output spec.
        self.agent_groups = spec
        self.has_memory = memory is not None

    @property
    def encoder(self) -> RecurrentEncoder:
        return self.module[0]

    @property
    def comm(self):
        return self.module[1]

    @property
    def memory(self) -> RecurrentEncoder | None:
        """The channel's memory (``comm_memory=True``), else ``None``."""
        return self.module[2] if self.has_memory else None

    @property
    def heads(self) -> GroupHeads:
        return self.module[-2]

    @property
    def feature_dim(self) -> int:
        """Width of ``(g, "comm_embedding")``, what the heads read."""
        return self.memory.hidden if self.has_memory else self.comm.out_features

    @property
    def state_keys(self) -> list:
        """The recurrent state entries ``(g, "rhs")`` [and ``(g, "comm_rhs")``] a step reads."""
        mods = [self.encoder] + ([self.memory] if self.has_memory else [])
        return [(g, m.state_key) for m in mods for g in self.agent_groups.groups]

    @property
    def hidden(self) -> int:
        return self.encoder.hidden

    def evaluate(self, td: TensorDictBase) -> TensorDictBase:
        """Run encoder, comm and heads (no sampling) in place; returns ``td``."""
        for m in list(self.module)[:-1]:
            td = m(td)
        return td

    def log_prob(
        self,
        td: TensorDictBase,
        actions: TensorDictBase | None = None,
        *,
        with_entropy: bool = False,
        action_key: str = "action",
        message_key: str = "message",
    ) -> dict[str, tuple[torch.Tensor, torch.Tensor | None]]:
        """``{g: (log_prob [*B, n_g], entropy or None)}`` of the actions stored in ``actions`` (default
        ``td``) under the logits of ``td`` (written by ``evaluate``)."""
        return {
            g: joint_log_prob(
                td,
                self.agent_groups,
                g,
                actions=actions,
                action_key=action_key,
                message_key=message_key,
                with_entropy=with_entropy,
                what=type(self).__name__,
            )
            for g in self.agent_groups.groups
        }

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """One primer for every recurrent state of the policy (``(g, "rhs")`` [, ``(g, "comm_rhs")``])."""
        spec = self.encoder.state_spec()
        if self.has_memory:
            spec.update(self.memory.state_spec())
        return TensorDictPrimer(spec, expand_specs=True, reset_key="_reset")


def make_policy(
    spec,
    width: int = 64,
    comm: str = "attention",
    *,
    num_heads: int = 2,
    shuffle: bool = True,
    message_head: bool | None = None,
    validate: bool = True,
    comm_memory: bool = False,
) -> MixturePolicy:
    """Build the per-class recurrent policy.

    Args:
        spec: ``AgentGroups``, an ``EnvConfig`` or a preset name.
        width: encoder / GRU / attention width (64 for 5x5, 256 for 10x10 and 20x20;
            docs/original.md#per-difficulty-settings).
        comm: ``"attention"`` (MixTURE medium/hard, BC+DC), ``"concat"`` (MixTURE easy) or ``"none"``
            (MARL / MA-GAIL baselines).
        num_heads: attention heads (2).
        shuffle: within-class permutation in the concatenation channel
            (docs/original.md#within-class-shuffling).
        message_head: add the discrete message head; default: iff ``spec.comm_size``.
        validate: check input keys, shapes and finiteness (clear errors).
        comm_memory: a per-class ``Linear + ReLU -> GRU(width)`` after the channel (module docstring; not
            the paper's). Needs a channel (``comm != "none"``).
    """
    spec = AgentGroups.coerce(spec)
    if message_head is False and spec.comm_size:
        spec = AgentGroups(spec.teams, spec.obs_dims, spec.n_actions, None)
    elif message_head and not spec.comm_size:
        raise InputError("message_head=True needs spec.comm_size (the env's message count)")
    kwargs = (
        {"num_heads": num_heads} if comm == "attention" else {"shuffle": shuffle} if comm == "concat" else {}
    )
    if comm_memory and comm == "none":
        raise InputError("comm_memory needs a channel: comm is 'none'; choose 'attention' or 'concat'")
    encoder = RecurrentEncoder(spec, width, validate=validate)
    channel = make_comm(comm, spec, width, **kwargs)
    memory = None
    if comm_memory:
        memory = RecurrentEncoder(
            spec, width, validate=validate, in_key="comm_embedding", out_key="comm_embedding",
            state_key="comm_rhs", in_dims={g: channel.out_features for g in spec.groups},
        )
    heads = GroupHeads(spec, memory.hidden if memory is not None else channel.out_features)
    return MixturePolicy(spec, encoder, channel, heads, CategoricalSampler(spec), memory)
