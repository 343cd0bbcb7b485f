"""Make modules output known constants so losses can be computed by hand."""

from __future__ import annotations

import torch


def constant_heads(policy, biases: dict[str, list[float]]) -> None:
    """Zero the head weights: logits = bias, whatever the input."""
    with torch.no_grad():
        for g, b in biases.items():
            head = policy.heads.heads[g]
            head.weight.zero_()
            head.bias.copy_(torch.tensor(b))


def constant_critic(critic, values: dict[str, float]) -> None:
    with torch.no_grad():
        for g, v in values.items():
            last = critic.nets[g][-1]
            last.weight.zero_()
            last.bias.fill_(v)


def log_softmax(b: list[float]) -> list[float]:
    import math

    z = math.log(sum(math.exp(x) for x in b))
    return [x - z for x in b]


def ppo_by_hand(td, spec, bias: dict[str, list[float]], values: dict[str, float] | None = None,
                clip: float = 0.2, eps: float = 1e-8) -> tuple[float, float]:
    """Plain-Python PPO under constant heads (logits = ``bias``) and a constant critic (``values``):
    ``(objective, critic loss)``, each the sum over agents of the per-agent means."""
    import math

    objective = critic = 0.0
    for g, n in spec.teams.items():
        logp = log_softmax(bias[g])
        for i in range(n):
            a = td[g, "action"][..., i].flatten().tolist()
            old = td[g, "action_log_prob"][..., i].flatten().tolist()
            adv = td[g, "advantage"][..., i, 0].flatten().tolist()
            m = sum(adv) / len(adv)
            std = math.sqrt(sum((x - m) ** 2 for x in adv) / (len(adv) - 1))
            adv = [(x - m) / (std + eps) for x in adv]
            surr = []
            for ak, ok, A in zip(a, old, adv):
                r = math.exp(logp[ak] - ok)
                surr.append(min(r * A, min(max(r, 1 - clip), 1 + clip) * A))
            objective -= sum(surr) / len(surr)
            if values is not None:
                tgt = td[g, "value_target"][..., i, 0].flatten().tolist()
                critic += sum((values[g] - t) ** 2 for t in tgt) / len(tgt)
    return objective, critic
