"""S seeds of one model trained together: parameters stacked on a leading seed dimension, calls vmapped.

A group of ``S`` independent runs (``mixture train --seeds 0 1 2``) pays eager PyTorch's per-call cost once
for all seeds: the members' parameters and buffers are stacked into one ``TensorDictParams`` of batch size
``[S]`` (``TensorDict.from_modules``) and every forward is one ``torch.vmap`` over that stack and over
``[S, ...]`` inputs, so each layer is one ``bmm`` for the group instead of ``S`` ``mm``. Nothing is shared
between seeds:

* parameters, buffers, gradients and the Adam moments are per seed (Adam is elementwise, so one Adam over a
  stacked tensor is ``S`` independent Adams);
* :meth:`SeedEnsemble.clip_grad_norms` clips each seed's gradient by its own norm, as
  ``torch.nn.utils.clip_grad_norm_`` clips a solo run's (one seed's norm never scales another's);
* random draws inside :meth:`SeedEnsemble.vmap` come from each seed's own generator
  (mixture.modules.noise), so seed ``k`` of a group draws what its solo run draws.

What stays a Python loop over seeds is what is per seed by nature and cheap: samplers, generators, reward
normalisers, checkpoint files.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict
from torch import nn
from torch.func import functional_call

from mixture.modules.noise import seed_streams


class _Caller(nn.Module):
    """``forward(fn, *args) = fn(template, *args)``: ``functional_call`` can run any method of it."""

    def __init__(self, template: nn.Module):
        super().__init__()
        self.m = template

    def forward(self, fn, *args):
        return fn(self.m, *args)


class SeedEnsemble:
    """``S`` same-architecture copies of ``members[0]`` with stacked parameters.

    Args:
        members: the ``S`` modules (e.g. each seed's ``MixTURELoss``, initialised as its solo run would
            be); their values are copied into the stack, the modules themselves are not used again.

    Attributes:
        params: ``TensorDictParams`` ``[S]``: every parameter (leaf ``nn.Parameter``, ``[S, *shape]``) and
            buffer of the members, keyed by module path.
        template: a copy of ``members[0]`` the stacked values are swapped into for each call.
    """

    def __init__(self, members: Sequence[nn.Module]):
        if not members:
            raise ValueError("SeedEnsemble needs at least one member")
        self.size = len(members)
        self.params = TensorDict.from_modules(*members, as_module=True)
        self.template = copy.deepcopy(members[0])
        self._names = [name for name, _ in self.template.named_parameters()]
        self._caller = _Caller(self.template)
        # the stacked tensors by module path ("m." + the template's names), the same objects as in ``params``
        # The stack holds a module shared by several losses (the policy in PPO, BC and MIM) once per path;
        # the template's own names (its first path) are the ones used: by calls, optimisers and checks.
        t = self.template
        unique = [n for n, _ in t.named_parameters()] + [n for n, _ in t.named_buffers()]
        self._flat = {"m." + n: self.params.get(tuple(n.split("."))) for n in unique}

    # ------------------------------------------------------------------ calls
    def vmap(self, fn: Callable, *args, in_dims=0, generators: Sequence[torch.Generator] | None = None):
        """``fn(module, *args_k)`` for every seed ``k`` in one vmapped call; outputs stacked ``[S, ...]``.

        ``args`` are batched on dim 0 (``in_dims`` as ``torch.vmap``'s, one per arg). With ``generators``
        (one per seed) the modules' random draws come from them (mixture.modules.noise)."""
        caller = self._caller

        def call(p, *a):
            # functional_call swaps the per-seed tensors in and out (~4x cheaper than TensorDict.to_module);
            # the names are one per tensor already, and tying would swap a shared module's tensor once per
            # alias and restore a vmapped one
            return functional_call(caller, p, (fn, *a), tie_weights=False)

        dims = (0, *(in_dims if isinstance(in_dims, tuple) else (in_dims,) * len(args)))
        mapped = torch.vmap(call, in_dims=dims, randomness="different")
        if generators is None:
            return mapped(self._flat, *args)
        if len(generators) != self.size:
            raise ValueError(f"generators: {len(generators)} for a group of {self.size} seeds")
        with seed_streams(generators):
            return mapped(self._flat, *args)

    def tensors(self) -> dict[str, torch.Tensor]:
        """The stacked parameters and buffers ``[S, ...]`` by the template's (deduplicated) names."""
        return {n[2:]: v for n, v in self._flat.items()}

    # ------------------------------------------------------------------ parameters
    def parameters(self, names: Sequence[str] | None = None) -> list[nn.Parameter]:
        """The stacked parameters ``[S, *shape]`` of ``names`` (module paths as in ``named_parameters``;
        default all), in that order (so an optimiser's state lines up with a solo run's)."""
        names = self._names if names is None else names
        return [self.params.get(tuple(n.split("."))) for n in names]

    @torch.no_grad()
    def clip_grad_norms(self, params: Sequence[torch.Tensor], max_norm: float | None) -> torch.Tensor:
        """Per-seed total gradient norms ``[S]`` of ``params`` (stacked); with ``max_norm``, each seed's
        gradients are scaled by ``min(1, max_norm / (norm + 1e-6))`` of its own norm, exactly as
        ``torch.nn.utils.clip_grad_norm_`` does for one run."""
        grads = [p.grad for p in params if p.grad is not None]
        if not grads:
            return torch.zeros(self.size)
        norms = torch.stack([g.reshape(self.size, -1).norm(dim=1) for g in grads], 1).norm(dim=1)
        if max_norm is not None:
            coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
            for g in grads:
                g.mul_(coef.view(-1, *([1] * (g.dim() - 1))))
        return norms

    # ------------------------------------------------------------------ one seed's view
    def member_state_dict(self, k: int) -> dict:
        """Seed ``k``'s ``state_dict()`` in the members' own format (what a solo run saves)."""
        with self.params[k].to_module(self.template):
            return {name: v.detach().clone() for name, v in self.template.state_dict().items()}

    @torch.no_grad()
    def load_member_state_dict(self, k: int, state: dict) -> None:
        """Set seed ``k``'s parameters and buffers from a solo-format ``state_dict``."""
        self.template.load_state_dict(state)
        self.params[k].update_(TensorDict.from_module(self.template))


def parameter_names(module: nn.Module, params: Sequence[nn.Parameter]) -> list[str]:
    """The names in ``module`` of ``params`` (e.g. ``loss.policy_parameters()``), in their order."""
    by_id = {id(p): n for n, p in module.named_parameters()}
    return [by_id[id(p)] for p in params]


def slice_optimizer_state(state: dict, k: int) -> dict:
    """Seed ``k``'s part of the ``state_dict()`` of an optimiser over stacked parameters (a solo run's
    optimiser ``state_dict``; per-parameter tensors with a leading seed dimension are sliced, scalars
    such as Adam's ``step`` are shared)."""
    out = {"param_groups": copy.deepcopy(state["param_groups"]), "state": {}}
    for i, st in state["state"].items():
        out["state"][i] = {n: v[k].clone() if torch.is_tensor(v) and v.dim() > 0 else
                           (v.clone() if torch.is_tensor(v) else v) for n, v in st.items()}
    return out


def stack_optimizer_states(states: Sequence[dict]) -> dict:
    """The inverse of :func:`slice_optimizer_state`: solo ``state_dict``s of the ``S`` seeds, stacked."""
    out = {"param_groups": copy.deepcopy(states[0]["param_groups"]), "state": {}}
    for i, st in states[0]["state"].items():
        out["state"][i] = {n: torch.stack([s["state"][i][n] for s in states]) if torch.is_tensor(v) and
                           v.dim() > 0 else v for n, v in st.items()}
    return out
