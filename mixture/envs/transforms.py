"""TorchRL transforms that adapt the envs to clients written for other layouts.

* :class:`JointMessageAction` folds the message channel (``(g, "message")``, with ``comm_size``) into the
  group's action: one ``Categorical(n_actions * comm_size)`` ``(g, "action")`` per group, for code that
  expects exactly one action entry per group (TorchRL's multi-agent examples, BenchMARL).
* A flat ``"state"`` for MLP critics needs no class of ours: TorchRL's
  ``FlattenObservation(-3, -1, in_keys=["state"], out_keys=["state_flat"])`` adds ``"state_flat"``
  ``[*B, (n_groups + 1) * N * N]`` (channel-major, ``c * N * N + y * N + x``) and keeps the image.

>>> from torchrl.envs import Compose, FlattenObservation, TransformedEnv
>>> from mixture.envs import JointMessageAction, make
>>> env = TransformedEnv(make("fc-5x5", num_envs=64, comm_size=26),
...                      Compose(JointMessageAction(), FlattenObservation(-3, -1, ["state"], ["state_flat"])))
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs.transforms import Transform

from mixture.errors import InputError


class JointMessageAction(Transform):
    """Fold each group's message into its action: ``joint = action * comm_size + message``.

    The transformed env's ``(g, "action")`` is one ``Categorical(n_actions_g * comm_size)`` of shape
    ``[*B, n_g]`` and ``(g, "message")`` leaves the action spec; on the way into the base env
    (``inv``) the joint index is split back, ``action = joint // comm_size`` and
    ``message = joint % comm_size``. The data a collector stores keeps the joint ``(g, "action")`` only.

    Trade-off: a client sees one discrete head per agent, but a large one (5 × 26 = 130 or 6 × 26 = 156
    values with the paper's 26 messages) whose logits do not factor into "what to do" and "what to say": a
    plain softmax over it learns and explores every (action, message) pair separately (~25x the action
    logits), and the losses that treat the message apart (MixTURE's MIM, BC on the moves alone) need its
    marginals. The library's own policies keep the two heads (``(g, "action")`` and ``(g, "message")``).

    Args:
        groups: the groups to fold (default: every group whose action spec has a ``"message"`` entry).
    """

    def __init__(self, groups: list[str] | None = None):
        super().__init__(in_keys=[], out_keys=[])
        self._groups = None if groups is None else list(groups)
        self._sizes: dict[str, tuple[int, int]] | None = None  # group -> (n_actions, comm_size)
        self._shapes: dict[str, tuple[int, ...]] = {}  # group -> the base env's action shape [*B, n_g]

    def _message_sizes(self, action_spec: Composite) -> dict[str, tuple[int, int]]:
        """``{group: (n_actions, comm_size)}`` of the groups to fold, from the untransformed full action
        spec."""
        found = {g: (action_spec[g, "action"].n, action_spec[g, "message"].n) for g in action_spec.keys()
                 if isinstance(action_spec[g], Composite) and "message" in action_spec[g].keys()}
        if not found:
            raise InputError("JointMessageAction needs an env with the message channel (make(..., "
                             "comm_size=26)); no group of its action spec has a 'message' entry")
        if self._groups is None:
            return found
        unknown = [g for g in self._groups if g not in found]
        if unknown:
            raise InputError(f"JointMessageAction(groups=...): {unknown} have no 'message' action; allowed "
                             f"groups: {', '.join(found)}")
        return {g: found[g] for g in self._groups}

    def _sizes_from_parent(self) -> dict[str, tuple[int, int]]:
        if self._sizes is None:
            if self.parent is None:
                raise RuntimeError("JointMessageAction must be appended to an env before it is used")
            spec = self.parent.full_action_spec
            self._sizes = self._message_sizes(spec)
            self._shapes = {g: tuple(spec[g, "action"].shape) for g in self._sizes}  # [*B, n_g]
        return self._sizes

    def set_container(self, container) -> None:
        self._sizes = None
        super().set_container(container)

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        input_spec = input_spec.clone()
        full = input_spec["full_action_spec"]
        sizes = self._message_sizes(full)
        for g, (n_act, M) in sizes.items():
            act = full[g, "action"]
            full[g, "action"] = Categorical(n_act * M, shape=act.shape, device=act.device, dtype=act.dtype)
            del full[g]["message"]
        return input_spec

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        for g, (n_act, M) in self._sizes_from_parent().items():
            joint = tensordict.get((g, "action"), None)
            if joint is None:
                raise KeyError(f"missing action {(g, 'action')!r} (the joint action-message index of group "
                               f"{g!r})")
            want = self._shapes[g]
            if tuple(joint.shape) != want:
                raise InputError(f"{(g, 'action')!r} has shape {list(joint.shape)}; expected {list(want)} "
                                 f"(num_envs, n_agents) of int64 joint indices in [0, {n_act * M - 1}] "
                                 f"(action * {M} + message; one-hot joint actions are not accepted)")
            if joint.dtype.is_floating_point or joint.dtype == torch.bool:
                raise InputError(f"{(g, 'action')!r} has dtype {joint.dtype}; expected int64 joint indices "
                                 f"in [0, {n_act * M - 1}]")
            if joint.numel() and (int(joint.min()) < 0 or int(joint.max()) >= n_act * M):
                raise InputError(f"{(g, 'action')!r} holds {int(joint.min())}..{int(joint.max())}; allowed "
                                 f"joint values are 0..{n_act * M - 1} (action * {M} + message, {n_act} "
                                 f"actions, {M} messages)")
            tensordict.set((g, "message"), joint % M)
            tensordict.set((g, "action"), joint // M)
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset
