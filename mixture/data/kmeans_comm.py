"""The communication heuristic of the synthetic demonstrations (docs/original.md#k-means-messages,
supplement §4.4).

Per agent class, K-means (26 clusters by default) on the 2-frame stack ``[o_t, o_{t-1}]`` of the flat env
observations (zeros for ``o_{t-1}`` at an episode start) of all agents of that class; an agent's message at
step ``t`` is the index of its nearest centre. The messages are then *imitated* like actions: they are
written into a dataset as ``(g, "message")`` and the receivers' observations are rewritten to carry the
incoming messages exactly as the env's comm option presents them (docs/layout.md): one block per sender,
senders in sorted ``other_<class>_<k>`` order, one-hot, one-step delay, message 0 at an episode start
(all zeros with a null message).

K-means is greedy k-means++ seeding followed by Lloyd iterations, in float64 torch with a
``torch.Generator`` (scikit-learn's algorithm, without the dependency), so the labels are a deterministic
function of the data and the seed.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from mixture.envs.presets import PAPER_COMM_SIZE, EnvConfig
from mixture.errors import InputError

#: Frames stacked per message (the paper's k = 2).
N_FRAMES = 2

__all__ = [
    "N_FRAMES",
    "add_comm",
    "encode_messages",
    "frame_stack",
    "kmeans",
    "kmeans_messages",
    "message_observation",
    "receiver_senders",
]


# ---------------------------------------------------------------------------------------------- K-means
def _sqdist(x: torch.Tensor, c: torch.Tensor, x_sq: torch.Tensor | None = None) -> torch.Tensor:
    """Squared euclidean distances ``[n, k]`` between rows of ``x [n, d]`` and ``c [k, d]``."""
    if x_sq is None:
        x_sq = (x * x).sum(1, keepdim=True)
    d = x_sq - 2.0 * (x @ c.T) + (c * c).sum(1)
    return d.clamp_min_(0.0)


def _kmeans_pp(x: torch.Tensor, k: int, gen: torch.Generator, x_sq: torch.Tensor) -> torch.Tensor:
    """Greedy k-means++ seeding (``2 + ln k`` candidates per centre, the best potential wins)."""
    n = x.shape[0]
    n_trials = 2 + int(math.log(k))
    centers = x.new_empty(k, x.shape[1])
    first = int(torch.randint(n, (1,), generator=gen))
    centers[0] = x[first]
    closest = _sqdist(x, centers[:1], x_sq).squeeze(1)
    for c in range(1, k):
        pot = closest.sum()
        if pot <= 0:  # fewer distinct points than clusters: any point will do
            idx = torch.randint(n, (n_trials,), generator=gen)
        else:
            r = torch.rand(n_trials, generator=gen, dtype=x.dtype) * pot
            idx = torch.searchsorted(closest.cumsum(0), r).clamp_(max=n - 1)
        cand = _sqdist(x, x[idx], x_sq).T  # [trials, n]
        new_closest = torch.minimum(closest.unsqueeze(0), cand)
        best = int(new_closest.sum(1).argmin())
        centers[c] = x[idx[best]]
        closest = new_closest[best]
    return centers


def kmeans(x: torch.Tensor, k: int = PAPER_COMM_SIZE, *, seed: int = 0, n_init: int = 1, max_iter: int = 300,
           tol: float = 1e-4) -> tuple[torch.Tensor, torch.Tensor, float]:
    """K-means of the rows of ``x [n, d]`` into ``k`` clusters.

    Greedy k-means++ seeding then Lloyd iterations until the centres move less than ``tol`` times the
    mean per-feature variance (scikit-learn's criterion); empty clusters are moved to the points farthest
    from their centres. The best of ``n_init`` runs (lowest inertia) is kept. Everything runs in float64
    with a ``torch.Generator(seed)``: the same data and seed give the same labels.

    Returns ``(centers [k, d] float64, labels [n] int64, inertia)``.
    """
    if x.ndim != 2 or x.shape[0] == 0:
        raise InputError(f"kmeans needs a non-empty [n, d] tensor, got shape {tuple(x.shape)}")
    if k < 1:
        raise InputError(f"kmeans needs k >= 1, got {k}")
    x = x.detach().to(torch.float64).contiguous()
    n = x.shape[0]
    x_sq = (x * x).sum(1, keepdim=True)
    thresh = tol * float(x.var(0, unbiased=False).mean()) if n > 1 else 0.0
    gen = torch.Generator().manual_seed(int(seed))
    best = None
    for _ in range(max(1, n_init)):
        centers = _kmeans_pp(x, k, gen, x_sq)
        for _it in range(max_iter):
            dist = _sqdist(x, centers, x_sq)
            labels = dist.argmin(1)
            counts = torch.bincount(labels, minlength=k)
            new = torch.zeros_like(centers).index_add_(0, labels, x)
            empty = counts == 0
            new[~empty] /= counts[~empty].unsqueeze(1).to(x.dtype)
            if bool(empty.any()):  # relocate empty clusters to the farthest points (keep if none left)
                far = dist.gather(1, labels.unsqueeze(1)).squeeze(1).argsort(descending=True, stable=True)
                slots = empty.nonzero().squeeze(1)
                m = min(slots.numel(), n)
                new[slots[:m]] = x[far[:m]]
                new[slots[m:]] = centers[slots[m:]]
            shift = float(((new - centers) ** 2).sum())
            centers = new
            if shift <= thresh:
                break
        dist = _sqdist(x, centers, x_sq)
        labels = dist.argmin(1)
        inertia = float(dist.gather(1, labels.unsqueeze(1)).sum())
        if best is None or inertia < best[2]:
            best = (centers, labels, inertia)
    return best


# ------------------------------------------------------------------------------------ frame stacking
def frame_stack(obs: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
    """``[o_t, o_{t-1}]`` over a flat, time-major sequence of whole episodes.

    ``obs``: ``[T, n, d]``; ``is_init``: ``[T]`` or ``[T, 1]`` bool, True at episode starts, where
    ``o_{t-1}`` is zeros. Returns ``[T, n, 2d]``.
    """
    is_init = is_init.reshape(obs.shape[0]).bool()
    prev = torch.zeros_like(obs)
    prev[1:] = obs[:-1]
    prev[is_init] = 0
    return torch.cat([obs, prev], dim=-1)


def _env_obs(cfg: EnvConfig, group: str, obs: torch.Tensor) -> torch.Tensor:
    """The flat env observation (``[pos, vision]``, without incoming messages) of ``obs`` ``[T, n_g, D]``.

    ``D`` must be ``cfg.env_obs_dim(group)``, plus ``n_agents - 1`` incoming messages of one width if the set
    has comm already: a set recorded under another config (vision, teams, own-cell fire) is refused, not cut
    to the wrong features."""
    env, n, others = cfg.env_obs_dim(group), cfg.teams[group], cfg.n_agents - 1
    width = obs.shape[-1]
    extra = width - env
    if obs.dim() < 2 or obs.shape[-2] != n or extra < 0 or (extra and (not others or extra % others)):
        raise InputError(
            f"({group!r}, 'observation') has shape {tuple(obs.shape)}, which no observation of this env "
            f"config has: expected [T, {n}, {env}] (the env part: {cfg.family} "
            f"{cfg.map_size}x{cfg.map_size}, teams {cfg.teams}, vision {cfg.vision}), or [T, {n}, {env} + "
            f"{others} x message width] with comm; were the demos recorded for another preset or override?")
    return obs[..., width - env:]


def kmeans_messages(demos: TensorDictBase, cfg: EnvConfig, comm_size: int = PAPER_COMM_SIZE, *, seed: int = 0,
                    null_message: bool = False, **kmeans_kwargs) -> dict[str, torch.Tensor]:
    """K-means messages of a flat demo set (docs/original.md#k-means-messages).

    Reads ``(g, "observation") [T, n_g, obs_dim]`` (the env part, i.e. its last ``cfg.env_obs_dim(g)``
    entries, so a dataset that already has comm works too) and ``"is_init" [T, 1]``. Per group, fits
    K-means with ``comm_size`` clusters (``comm_size - 1`` with ``null_message``: the last index is the
    null message, never sent by the heuristic) on the frame stacks of all agents of the group, with
    seed ``seed + group index``. Returns ``{g: messages [T, n_g] int64}``.
    """
    if demos.batch_dims != 1:
        raise InputError(f"kmeans_messages needs a flat [T] demo set, got batch {tuple(demos.batch_size)}")
    k = comm_size - 1 if null_message else comm_size
    is_init = demos["is_init"]
    out = {}
    for gi, g in enumerate(cfg.groups):
        obs = _env_obs(cfg, g, demos[g, "observation"]).to(torch.float64)
        stack = frame_stack(obs, is_init)  # [T, n_g, 2d]
        _, labels, _ = kmeans(stack.reshape(-1, stack.shape[-1]), k, seed=seed + gi, **kmeans_kwargs)
        out[g] = labels.reshape(stack.shape[:2]).to(torch.int64)
    return out


# ------------------------------------------------------------------------- the env's comm observation
def receiver_senders(cfg: EnvConfig) -> dict[str, torch.Tensor]:
    """Sender order of every receiver: ``{g: [n_g, n_agents - 1] int64}`` of global agent indices.

    Global index = position in ``concat(agents of cfg.groups, in env order)``. For a receiver, the senders
    are every other agent, named ``other_<class>_<k>`` (``k`` counts the senders of that class in env order,
    skipping the receiver), sorted by that name (docs/layout.md, docs/original.md#message-channel).
    """
    agents = [(g, i) for g in cfg.groups for i in range(cfg.teams[g])]
    out = {}
    for g in cfg.groups:
        rows = []
        for i in range(cfg.teams[g]):
            named = []
            counts: dict[str, int] = {}
            for gidx, (gs, js) in enumerate(agents):
                if (gs, js) == (g, i):
                    continue
                kk = counts.get(gs, 0)
                counts[gs] = kk + 1
                named.append((f"other_{gs}_{kk}", gidx))
            named.sort(key=lambda t: t[0])
            rows.append([gidx for _, gidx in named])
        out[g] = torch.tensor(rows, dtype=torch.int64).reshape(cfg.teams[g], cfg.n_agents - 1)
    return out


def encode_messages(msg: torch.Tensor, comm_size: int, null_message: bool = False) -> torch.Tensor:
    """One-hot of message indices ``[...]`` -> ``[..., M]``; with ``null_message`` ``[..., M-1]`` and the
    last index (null) encodes as all zeros."""
    oh = torch.nn.functional.one_hot(msg.long(), comm_size).to(torch.float32)
    return oh[..., : comm_size - 1] if null_message else oh


def message_observation(messages: dict[str, torch.Tensor], cfg: EnvConfig, comm_size: int,
                        null_message: bool = False) -> dict[str, torch.Tensor]:
    """The incoming-message part of every receiver's observation for the given sent messages.

    ``messages``: ``{g: [*B, n_g] int64}`` (what each agent sent); returns
    ``{g: [*B, n_g, (n_agents - 1) * message_dim] float32}``, the block the env's comm option puts at the
    start of ``(g, "observation")`` one step later.
    """
    allmsg = torch.cat([messages[g] for g in cfg.groups], dim=-1)  # [*B, n_agents]
    out = {}
    for g, senders in receiver_senders(cfg).items():
        got = allmsg[..., senders]  # [*B, n_g, n_agents - 1]
        enc = encode_messages(got, comm_size, null_message)
        out[g] = enc.reshape(*got.shape[:-1], -1)
    return out


def add_comm(demos: TensorDictBase, cfg: EnvConfig, comm_size: int = PAPER_COMM_SIZE, *,
             null_message: bool = False, seed: int = 0, messages: dict[str, torch.Tensor] | None = None,
             **kmeans_kwargs) -> TensorDictBase:
    """A copy of a flat demo set with K-means messages (or the given ``messages``) added.

    Writes ``(g, "message") [T, n_g] int64`` and rewrites ``(g, "observation")`` and
    ``("next", g, "observation")`` to ``[incoming messages, env obs]``: the observation at ``t`` carries
    the messages sent at ``t - 1`` (message 0, or null = zeros with ``null_message``, at an episode
    start), the next observation at ``t`` those sent at ``t``. ``cfg`` is the env config the demos were
    recorded with (its ``comm_size`` is ignored: the env part of the observations is kept).
    """
    if messages is None:
        messages = kmeans_messages(demos, cfg, comm_size, seed=seed, null_message=null_message,
                                   **kmeans_kwargs)
    out = demos.clone()
    T = demos.shape[0]
    is_init = demos["is_init"].reshape(T).bool()
    first = comm_size - 1 if null_message else 0
    prev = {}
    for g in cfg.groups:
        m = messages[g].to(torch.int64)
        if m.shape != (T, cfg.teams[g]):
            raise InputError(f"messages of group {g!r} must have shape {(T, cfg.teams[g])}, "
                             f"got {tuple(m.shape)}")
        if int(m.min()) < 0 or int(m.max()) >= comm_size:
            raise InputError(f"messages of group {g!r} must lie in [0, {comm_size}), "
                             f"got [{int(m.min())}, {int(m.max())}]")
        p = torch.full_like(m, first)
        p[1:] = m[:-1]
        p[is_init] = first
        prev[g] = p
        out.set((g, "message"), m)
    now_in = message_observation(prev, cfg, comm_size, null_message)
    next_in = message_observation(messages, cfg, comm_size, null_message)
    for g in cfg.groups:
        env_o = _env_obs(cfg, g, demos[g, "observation"])
        out.set((g, "observation"), torch.cat([now_in[g], env_o], -1))
        if ("next", g, "observation") in demos.keys(True):
            env_n = _env_obs(cfg, g, demos["next", g, "observation"])
            out.set(("next", g, "observation"), torch.cat([next_in[g], env_n], -1))
    return out
