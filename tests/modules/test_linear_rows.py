"""``Linear`` on views (mixture.modules.rows) and GroupHeads, which reads them: one 2-D matmul each."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch.profiler import profile

from mixture.modules.heads import GroupHeads
from mixture.modules.rows import linear_rows
from mixture.modules.spec import AgentGroups
from mixture.training.ensemble import SeedEnsemble

SPEC = AgentGroups(teams={"perception": 2, "action": 1}, obs_dims={"perception": 5, "action": 5},
                   n_actions={"perception": 5, "action": 6})


def _views(batch: tuple[int, ...], features: int = 16) -> TensorDict:
    """``(g, "comm_embedding")`` ``[*B, n_g, F]`` as non-contiguous slices of one ``[*B, 3, F]`` tensor."""
    joint = torch.randn(*batch, 3, features)
    return TensorDict({"perception": {"comm_embedding": joint[..., :2, :]},
                       "action": {"comm_embedding": joint[..., 2:, :]}}, batch_size=batch)


def _products(prof) -> list[tuple[str, int | None]]:
    """(op, leading size of its first input) of every matrix product the profiler saw."""
    return [(e.key, e.input_shapes[0][0] if e.input_shapes and e.input_shapes[0] else None)
            for e in prof.key_averages(group_by_input_shape=True)
            if e.key in ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")]


def test_linear_rows_in_a_seed_group_is_one_product_of_s_matrices() -> None:
    """``linear_rows`` on a non-contiguous ``[8, 16, 2, 16]`` view per seed, inside a group's vmap: forward
    and backward are ``bmm`` over the S seeds only, and the values are each seed's own ``Linear``."""
    S = 3
    layers = [torch.nn.Linear(16, 5) for _ in range(S)]
    group = SeedEnsemble([torch.nn.ModuleDict({"lin": layer}) for layer in layers])
    x = torch.randn(S, 8, 16, 3, 16)[..., 1:, :]  # each seed's [8, 16, 2, 16] is a view
    with profile(record_shapes=True) as prof:
        out = group.vmap(lambda m, t: linear_rows(m["lin"], t), x)
        out.sum().backward()
    products = _products(prof)
    assert products and all(n == S for key, n in products if key in ("aten::bmm", "aten::baddbmm")), products
    for k, layer in enumerate(layers):
        want = torch.einsum("btnf,of->btno", x[k], layer.weight.detach()) + layer.bias.detach()
        torch.testing.assert_close(out[k].detach(), want, rtol=1e-5, atol=1e-6)


def test_heads_on_views_match_the_per_row_linear() -> None:
    torch.manual_seed(0)
    heads = GroupHeads(SPEC, 16)
    td = _views((4, 3))
    out = heads(td.clone())
    for g in SPEC.groups:
        x, layer = td[g, "comm_embedding"], heads.heads[g]
        want = torch.einsum("btnf,af->btna", x, layer.weight) + layer.bias  # a second formula
        torch.testing.assert_close(out[g, "logits"], want, rtol=1e-5, atol=1e-6)


def test_heads_in_a_seed_group_call_one_matrix_product_per_class() -> None:
    """Inside a seed group's vmap (stacked weights), a ``Linear`` on a non-contiguous ``[*B, n, F]`` view
    does not fold it into one matrix: it expands the weight and runs ``prod(B) * n * S`` products of
    ``[1, F] @ [F, A]`` (``bmm`` with that many matrices). The heads flatten first, so each class is one
    ``bmm`` with ``S`` matrices of ``[prod(B) * n, F] @ [F, A]``, forward and backward."""
    S, batch = 3, (8, 16)
    group = SeedEnsemble([GroupHeads(SPEC, 16) for _ in range(S)])
    td = _views((S, *batch))  # each seed's [*B, n_g, F] a view into its [*B, 3, F]
    with profile(record_shapes=True) as prof:
        out = group.vmap(lambda m, t: m(t), td)
        sum(out[g, "logits"].sum() for g in SPEC.groups).backward()
    products = _products(prof)
    assert products and all(n == S for key, n in products if key in ("aten::bmm", "aten::baddbmm")), products
