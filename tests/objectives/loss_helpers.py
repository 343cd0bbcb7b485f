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
