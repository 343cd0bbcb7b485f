"""Demonstration datasets: generate (vectorised), save (atomic memmap + metadata), load (validated).

A demo set is a flat TensorDict over transitions, ``batch_size=[T]``: episodes are whole, time-major and
concatenated, with the env's rollout keys (docs/layout.md):

==========================================  =========================  ==============================
key                                         shape / dtype              notes
==========================================  =========================  ==============================
``(g, "observation")``                      ``[T, n_g, obs_dim_g]`` f32 incl. incoming messages (comm)
``(g, "action")``                           ``[T, n_g]`` int64          the expert's env action
``(g, "message")``                          ``[T, n_g]`` int64          only with ``comm_size``
``(g, "done" / "terminated" / "truncated")``  ``[T, n_g, 1]`` bool        as the env writes them
``"done"``, ``"terminated"``, ``"truncated"``  ``[T, 1]`` bool
``"episode_len"``, ``"won"``, … (env extras)  ``[T, 1]``
``("next", g, "observation" / "reward" / done flags)``, ``("next", <root flags and extras>)``
``"is_init"``                               ``[T, 1]`` bool             True on the first step of an episode
``("collector", "traj_ids")``               ``[T]`` int64               episode id ``0 … n_episodes-1``
==========================================  =========================  ==============================

The global ``"state"`` planes (and ``("next", "state")``) are dropped unless ``keep_state=True``: no
consumer of demonstrations reads them and they are as large as the observations.

On disk (``save_demos``) a dataset is a directory::

    PATH/mixture_demos.json   metadata: format, versions, preset, env config, expert, seed, comm size,
                              counts, key layout, per-file sha256 + size, and a checksum of all of it
    PATH/data/...             ``TensorDict.memmap`` of the TensorDict (one .memmap file per leaf)
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import inspect
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase

import mixture
from mixture._files import current_umask
from mixture.envs.presets import EnvConfig, resolve
from mixture.errors import InputError

from .kmeans_comm import N_FRAMES, add_comm

FORMAT = "mixture-demos"
FORMAT_VERSION = 1
META_FILE = "mixture_demos.json"
DATA_DIR = "data"
#: Episode id of every transition (the key TorchRL collectors use for trajectory ids).
EPISODE_KEY = ("collector", "traj_ids")
#: Attribute under which a demo TensorDict carries its provenance metadata (see :func:`demo_metadata`).
META_ATTR = "mixture_meta"
#: Env-config fields ``load_demos`` compares, in the order it reports mismatches.
CONFIG_FIELDS = ("family", "teams", "map_size", "vision", "n_targets", "max_steps",
                 "fire_propagation_period", "comm_size", "null_message", "own_cell_fire")
#: A field missing from older metadata (written before the field existed) reads as its EnvConfig default.
_FIELD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(EnvConfig)
                   if f.default is not dataclasses.MISSING}

__all__ = ["EPISODE_KEY", "FORMAT_VERSION", "DatasetError", "check_layout", "demo_metadata",
           "episode_lengths", "generate_demos", "load_demos", "save_demos"]


class DatasetError(InputError):
    """A demo set that cannot be used: corrupted, truncated, or recorded for another env."""


# ------------------------------------------------------------------------------------------ helpers
def _key_str(key) -> str:
    return "/".join(key) if isinstance(key, tuple) else str(key)


def demo_metadata(td: TensorDictBase) -> dict | None:
    """The provenance metadata a demo TensorDict carries (set by ``generate_demos`` / ``load_demos``)."""
    return td.__dict__.get(META_ATTR)


def _attach(td: TensorDictBase, meta: dict) -> TensorDictBase:
    td.__dict__[META_ATTR] = meta
    return td


def episode_lengths(td: TensorDictBase) -> torch.Tensor:
    """Lengths ``[n_episodes]`` of the episodes of a flat demo set (from ``("collector", "traj_ids")``)."""
    ids = td.get(EPISODE_KEY).reshape(-1)
    if ids.numel() == 0:
        return torch.zeros(0, dtype=torch.int64)
    _, counts = torch.unique_consecutive(ids, return_counts=True)
    return counts


def _layout(td: TensorDictBase) -> dict[str, dict]:
    """``{key: {"shape": per-transition shape, "dtype": str}}`` of every leaf."""
    out = {}
    for key in sorted(td.keys(True, True), key=_key_str):
        v = td.get(key)
        out[_key_str(key)] = {"shape": list(v.shape[1:]), "dtype": str(v.dtype).replace("torch.", "")}
    return out


def _cfg_dict(cfg: EnvConfig | dict) -> dict:
    d = cfg.as_dict() if isinstance(cfg, EnvConfig) else dict(cfg)
    return json.loads(json.dumps(d))  # canonical JSON types (tuples -> lists)


# ----------------------------------------------------------------------------------------- policies
class RandomPolicy:
    """Uniform random env actions ``(g, "action") [num_envs, n_g]`` from its own ``torch.Generator``."""

    name = "random"

    def __init__(self, cfg: EnvConfig, num_envs: int, seed: int = 0):
        self.cfg, self.num_envs = cfg, num_envs
        self.gen = torch.Generator().manual_seed(int(seed))

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        for g in self.cfg.groups:
            td.set((g, "action"), torch.randint(self.cfg.n_actions(g), (self.num_envs, self.cfg.teams[g]),
                                                generator=self.gen))
        return td


def _make_policy(env, cfg: EnvConfig, policy, expert_variant, seed: int, num_envs: int):
    """Returns ``(callable policy, expert name, variant)``. The default is the scripted expert; random
    actions only when asked for (``policy="random"``), never as a silent fallback."""
    if policy is None:
        policy = "expert"
    if policy == "random":
        return RandomPolicy(cfg, num_envs, seed), "random", None
    if policy == "expert":
        from mixture.experts import make_expert

        params = inspect.signature(make_expert).parameters
        kwargs = {}
        if "seed" in params:
            kwargs["seed"] = seed
        if expert_variant is not None:
            if "variant" not in params:
                raise InputError("this mixture.experts.make_expert takes no 'variant'")
            kwargs["variant"] = expert_variant
        pol = make_expert(env, **kwargs)
        name = getattr(pol, "name", None) or f"{cfg.family}-heuristic"
        variant = expert_variant if expert_variant is not None else getattr(pol, "variant", None)
        return pol, str(name), variant
    if callable(policy):
        return policy, getattr(policy, "name", type(policy).__name__), expert_variant
    raise InputError(f"policy must be 'expert', 'random' or a callable, got {policy!r}")


def _default_num_envs(timesteps: int, cfg: EnvConfig) -> int:
    # ~4 episodes of at most max_steps per env keeps the straggler tail small; cap for memory and speed
    return int(max(1, min(256, math.ceil(timesteps / max(1, cfg.max_steps)))))


# ------------------------------------------------------------------------------------------ generate
def _select(eps: list[list[tuple[int, int]]], target: int):
    """Round-robin selection (episode 0 of every env, then episode 1, …) until ``target`` transitions.

    Selecting by episode index (not by finishing time) keeps the kept episode lengths unbiased: which
    episodes are kept does not depend on how long they are. Returns ``(list of (env, start, length), None)``
    or ``(None, env)`` with the env whose next episode is still running.
    """
    sel, total, k = [], 0, 0
    while True:
        for e, lst in enumerate(eps):
            if len(lst) <= k:
                return None, e
            start, length = lst[k]
            sel.append((e, start, length))
            total += length
            if total >= target:
                return sel, None
        k += 1


def generate_demos(preset: str, timesteps: int = 10_000, seed: int = 0, comm_size: int | None = None, *,
                   num_envs: int | None = None, expert_variant: str | None = None, policy=None,
                   null_message: bool = False, keep_state: bool = False, progress: bool = False,
                   max_env_steps: int | None = None, **overrides) -> TensorDict:
    """Demonstrations of ``preset``: whole episodes until at least ``timesteps`` transitions
    (docs/original.md#demonstration-sets).

    Runs ``num_envs`` envs at once (``mixture.envs.make(preset, num_envs, seed, **overrides)``, without
    comm) under ``policy`` (default ``"expert"``: ``mixture.experts.make_expert(env)``; or ``"random"``
    (uniform random actions) / any TensorDict callable writing ``(g, "action")``),
    auto-resetting finished envs. Episodes are kept round-robin over envs (episode 0 of every env, then
    episode 1, …) until the kept ones reach ``timesteps`` transitions, and concatenated in that order.

    With ``comm_size`` (26 in the paper), K-means messages are added
    (:func:`mixture.data.kmeans_comm.add_comm`, seeded with ``seed``): ``(g, "message")`` and observations
    in the comm layout of ``make(preset, comm_size=comm_size, null_message=null_message, **overrides)``.

    Returns the flat TensorDict described in the module docstring; its metadata (``demo_metadata(td)``)
    records preset, env config, expert name/variant, seed and comm size for :func:`save_demos`.
    """
    from mixture.envs import make

    if int(timesteps) < 1:
        raise InputError(f"timesteps must be >= 1, got {timesteps!r}")
    timesteps = int(timesteps)
    base_cfg = resolve(preset, **overrides)  # validates preset and overrides
    if base_cfg.comm_size:
        raise InputError("pass comm_size to generate_demos, not as an override: the expert acts on the "
                         "plain env and the messages come from the K-means heuristic")
    final_cfg = resolve(preset, comm_size=comm_size, null_message=null_message, **overrides)
    if num_envs is None:
        num_envs = _default_num_envs(timesteps, base_cfg)
    num_envs = int(num_envs)
    env = make(preset, num_envs=num_envs, seed=seed, **overrides)
    pol, expert_name, variant = _make_policy(env, base_cfg, policy, expert_variant, seed, num_envs)
    if max_env_steps is None:  # safety net: every episode ends within max_steps
        max_env_steps = (math.ceil(timesteps / num_envs) + 2) * base_cfg.max_steps + 10

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=timesteps, unit="step", desc=f"demos {preset}")
    drop = set() if keep_state else {"state", ("next", "state")}
    allowed = {k for k in env.fake_tensordict().keys(True, True) if k not in drop}
    frames: list[TensorDictBase] = []
    eps: list[list[tuple[int, int]]] = [[] for _ in range(num_envs)]
    starts = [0] * num_envs
    blocked, sel = 0, None
    with torch.no_grad():
        td = env.reset()
        for t in range(max_env_steps):
            td = pol(td)
            out, td = env.step_and_maybe_reset(td)
            frames.append(out.exclude(*drop) if drop else out)
            done = out.get(("next", "done")).reshape(num_envs)
            if bool(done.any()):
                for e in done.nonzero().flatten().tolist():
                    eps[e].append((starts[e], t + 1 - starts[e]))
                    starts[e] = t + 1
                if bool(done[blocked]):
                    sel, blocked = _select(eps, timesteps)
                    if sel is not None:
                        break
                if bar is not None:
                    n_done = sum(length for lst in eps for _, length in lst)
                    bar.update(min(timesteps, n_done) - bar.n)
        else:
            raise RuntimeError(f"generate_demos: {max_env_steps} env steps did not give {timesteps} "
                               "transitions of whole episodes (do episodes end?)")
    if bar is not None:
        bar.update(timesteps - bar.n)
        bar.close()
    env.close()

    data = torch.stack(frames, dim=1)  # [num_envs, T_run]
    rows = torch.cat([torch.full((n,), e, dtype=torch.int64) for e, _, n in sel])
    cols = torch.cat([torch.arange(s, s + n, dtype=torch.int64) for _, s, n in sel])
    lengths = torch.tensor([n for _, _, n in sel], dtype=torch.int64)
    flat = data[rows, cols].clone()  # [T] over kept transitions
    flat = _clean(flat, allowed)
    ids = torch.repeat_interleave(torch.arange(len(sel), dtype=torch.int64), lengths)
    flat.set(EPISODE_KEY, ids)
    is_init = torch.zeros(ids.shape[0], 1, dtype=torch.bool)
    is_init[torch.cumsum(lengths, 0) - lengths] = True
    flat.set("is_init", is_init)
    if ("next", "is_init") in flat.keys(True):
        flat.set(("next", "is_init"), torch.zeros_like(is_init))
    if comm_size:
        flat = add_comm(flat, base_cfg, comm_size, null_message=null_message, seed=seed)
    meta = {
        "preset": preset,
        "overrides": {k: v for k, v in overrides.items()},
        "env_config": _cfg_dict(final_cfg),
        "expert": {"name": expert_name, "variant": variant},
        "seed": int(seed),
        "comm_size": comm_size,
        "null_message": bool(null_message),
        "comm_heuristic": ({"method": "kmeans", "n_clusters": comm_size - 1 if null_message else comm_size,
                            "frames": N_FRAMES, "seed": int(seed)} if comm_size else None),
        "timesteps_requested": timesteps,
        "num_envs": num_envs,
    }
    return _attach(flat, meta)


def _clean(td: TensorDictBase, allowed: set) -> TensorDictBase:
    """Keep only the env's rollout keys (``allowed``); drop what a policy wrote besides (logits, memory)."""
    drop = [key for key in td.keys(True, True) if key not in allowed]
    return td.exclude(*drop) if drop else td


# ---------------------------------------------------------------------------------------------- save
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _file_table(data_dir: Path) -> dict[str, dict]:
    out = {}
    for p in sorted(data_dir.rglob("*")):
        if p.is_file():
            out[p.relative_to(data_dir).as_posix()] = {"size": p.stat().st_size, "sha256": _sha256(p)}
    return out


def _meta_checksum(meta: dict) -> str:
    body = {k: v for k, v in meta.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _fsync_tree(root: Path) -> None:
    for dirpath, _, filenames in os.walk(root):
        for name in filenames:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        _fsync_dir(Path(dirpath))


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # some filesystems refuse fsync on directories
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _check_demo_td(td: TensorDictBase) -> torch.Tensor:
    if td.batch_dims != 1:
        raise InputError(f"a demo set is flat over transitions (batch [T]); got batch {tuple(td.batch_size)}")
    for key in (EPISODE_KEY, "is_init"):
        if key not in td.keys(True):
            raise InputError(f"a demo set needs the key {key!r}")
    lengths = episode_lengths(td)
    ids = td.get(EPISODE_KEY).reshape(-1)
    if ids.numel() and torch.unique(ids).numel() != lengths.numel():
        raise InputError("episodes of a demo set must be contiguous (each episode id in one run)")
    return lengths


def _write_data(td: TensorDictBase, data_dir: Path) -> None:
    td.memmap(data_dir, copy_existing=True)


def check_demo_target(path: str | os.PathLike, *, overwrite: bool = False) -> None:
    """Raise ``FileExistsError`` if :func:`save_demos` would refuse to write a demo set to ``path``.

    Refused: an existing ``path`` without ``overwrite``, and, with it, an existing file or non-empty
    directory that is not a mixture demo set (no ``mixture_demos.json``). Callers that spend minutes
    generating a set check here first."""
    path = Path(path)
    if path.exists():
        if not overwrite:
            raise FileExistsError(f"{path} exists (pass overwrite=True to replace it)")
        if not (path / META_FILE).is_file() and (not path.is_dir() or any(path.iterdir())):
            raise FileExistsError(f"{path} exists and is not a mixture demo set; refusing to replace it")


def save_demos(td: TensorDictBase, path: str | os.PathLike, *, meta: dict | None = None,
               overwrite: bool = False) -> Path:
    """Write a demo set to the directory ``path`` atomically; returns ``path``.

    The data go to ``path/data`` (``TensorDict.memmap``), the metadata to ``path/mixture_demos.json``:
    the provenance (``meta``, default ``demo_metadata(td)``: preset, env config, expert, seed, comm size)
    plus format and package versions, episode / transition counts, the key layout, the size and sha256 of
    every file and a checksum of the metadata itself. Everything is written into a temporary directory
    next to ``path``, fsynced, then renamed to ``path``: an interrupted write leaves no dataset at
    ``path`` (or, with ``overwrite=True``, the previous one or none), never a partial one.
    """
    path = Path(path)
    lengths = _check_demo_td(td)
    meta = dict(meta if meta is not None else (demo_metadata(td) or {}))
    for field in ("preset", "env_config"):
        if field not in meta:
            raise InputError(f"save_demos: metadata field {field!r} missing (pass meta=, or save a TensorDict"
                             " from generate_demos / load_demos)")
    check_demo_target(path, overwrite=overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes it 0700; a dataset gets ordinary permissions
        _write_data(td, tmp / DATA_DIR)
        n = int(td.shape[0])
        lf = lengths.to(torch.float64)
        meta.update({
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "package_version": mixture.__version__,
            "torch_version": torch.__version__.split("+")[0],
            "num_episodes": int(lengths.numel()),
            "num_transitions": n,
            "episode_length_mean": float(lf.mean()) if lf.numel() else 0.0,
            "episode_length_std": float(lf.std(unbiased=False)) if lf.numel() else 0.0,
            "layout": _layout(td),
            "files": _file_table(tmp / DATA_DIR),
        })
        meta = json.loads(json.dumps(meta))
        meta["checksum"] = _meta_checksum(meta)
        with open(tmp / META_FILE, "w") as f:
            json.dump(meta, f, indent=1, sort_keys=True)
        _fsync_tree(tmp)
        _commit(tmp, path, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _commit(tmp: Path, path: Path, overwrite: bool) -> None:
    """Rename the finished ``tmp`` to ``path`` (with ``overwrite``, moving an existing ``path`` aside first).

    Without ``overwrite`` the rename itself refuses a set that appeared at ``path`` while this one was written
    (a concurrent writer of the same cache entry): ``FileExistsError``, and that set stays."""
    if not overwrite:
        try:
            os.rename(tmp, path)
        except OSError as err:
            if err.errno in (errno.EEXIST, errno.ENOTEMPTY):
                raise FileExistsError(f"{path} appeared while this set was written (another writer); "
                                      "kept it (pass overwrite=True to replace it)") from err
            raise
        _fsync_dir(path.parent)
        return
    old = None
    if path.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
        os.rmdir(old)
        os.rename(path, old)
    try:
        os.rename(tmp, path)
    except BaseException:
        if old is not None:
            os.rename(old, path)
        raise
    _fsync_dir(path.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# ---------------------------------------------------------------------------------------------- load
def _read_meta(path: Path) -> dict:
    if not path.exists():
        raise FileNotFoundError(f"no demo set at {path}")
    mfile = path / META_FILE
    if not mfile.is_file():
        raise DatasetError(f"{path} is not a mixture demo set: {META_FILE} is missing")
    try:
        meta = json.loads(mfile.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"demo set {path}: {META_FILE} is corrupted ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DatasetError(f"demo set {path}: {META_FILE} is not mixture demo metadata")
    if meta.get("checksum") != _meta_checksum(meta):
        raise DatasetError(f"demo set {path}: {META_FILE} was modified or corrupted (metadata checksum "
                           "mismatch)")
    version = meta.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise DatasetError(f"demo set {path}: format version {version!r} is not supported by this mixture "
                           f"{mixture.__version__} (reads up to {FORMAT_VERSION})")
    return meta


def _check_files(path: Path, meta: dict, verify: bool) -> None:
    data_dir = path / DATA_DIR
    for rel, info in meta["files"].items():
        p = data_dir / rel
        if not p.is_file():
            raise DatasetError(f"demo set {path}: file {DATA_DIR}/{rel} is missing")
        size = p.stat().st_size
        if size != info["size"]:
            raise DatasetError(f"demo set {path}: file {DATA_DIR}/{rel} is truncated or altered "
                               f"({size} bytes, expected {info['size']})")
        if verify and _sha256(p) != info["sha256"]:
            raise DatasetError(f"demo set {path}: file {DATA_DIR}/{rel} is corrupted (sha256 mismatch)")


def _env_config(env) -> tuple[EnvConfig | None, object]:
    if env is None:
        return None, None
    if isinstance(env, EnvConfig):
        return env, None
    if isinstance(env, str):
        return resolve(env), None
    seen, cfg = env, None
    for _ in range(8):  # a mixture env, possibly inside a TransformedEnv / wrapper
        cfg = getattr(seen, "config", None)
        if isinstance(cfg, EnvConfig):
            break
        nxt = getattr(seen, "base_env", None) or getattr(seen, "env", None)
        if nxt is None or nxt is seen:
            break
        seen = nxt
    if not isinstance(cfg, EnvConfig):
        raise TypeError("load_demos(env=...) takes an env with a .config EnvConfig, an EnvConfig or a "
                        f"preset name; got {type(env).__name__}")
    return cfg, env


def _infer_preset(cfg: EnvConfig) -> str | None:
    """The preset whose config ``cfg`` is, comm options aside (``None`` for a modified preset)."""
    from mixture.envs.presets import PRESETS

    plain = dataclasses.replace(cfg, comm_size=None, null_message=False)
    names = [name for name, c in PRESETS.items() if c == plain]
    return names[0] if len(names) == 1 else None


def check_compatible(meta: dict, td: TensorDictBase | None, env, *, ignore=(), where: str = "") -> None:
    """Raise :class:`DatasetError` listing every way a dataset does not fit ``env``.

    Compares the preset family and every env-config field (``teams``, ``map_size``, ``vision``,
    ``n_targets``, ``max_steps``, ``fire_propagation_period``, ``comm_size``, ``null_message``,
    ``own_cell_fire``) minus ``ignore``, and the observation layout: ``(g, "observation")`` width against
    ``cfg.obs_dim(g)`` and the env's observation spec. ``own_cell_fire_label`` is not compared: it adds
    a training label to the env's output, not to what a policy observes, and a demo set need not carry it.
    """
    ignore = _check_ignore(ignore)
    cfg, env_obj = _env_config(env)
    if cfg is None:
        return
    mine = _cfg_dict(cfg)
    theirs = meta["env_config"]
    problems, ignorable = [], []
    env_preset = env if isinstance(env, str) else getattr(env_obj, "preset", None) or _infer_preset(cfg)
    if env_preset is not None and env_preset != meta.get("preset") and "preset" not in ignore:
        problems.append(f"preset: dataset {meta.get('preset')!r}, env {env_preset!r}")
        ignorable.append("preset")
    for field in CONFIG_FIELDS:
        if field in ignore:
            continue
        default = _FIELD_DEFAULTS.get(field)
        recorded, wanted = theirs.get(field, default), mine.get(field, default)
        if recorded != wanted:
            name = "team" if field == "teams" else field
            if field == "family":
                name = f"preset family (dataset preset {meta.get('preset')!r})"
            problems.append(f"{name}: dataset {recorded!r}, env {wanted!r}")
            ignorable.append(field)
    layout = meta.get("layout", {})
    for g in cfg.groups:
        want = cfg.obs_dim(g)
        got = layout.get(f"{g}/observation", {}).get("shape")
        if got is None:
            problems.append(f"observation layout: dataset has no group {g!r} (groups "
                            f"{sorted(theirs.get('teams', {}))}), env {list(cfg.groups)}")
            continue
        if got[-1] != want:
            problems.append(f"observation layout of {g!r}: dataset obs_dim {got[-1]}, env obs_dim {want}")
        if env_obj is not None:
            with contextlib.suppress(KeyError, AttributeError):
                spec = env_obj.observation_spec[g, "observation"].shape[-1]
                if spec != got[-1] and spec != want:
                    problems.append(f"observation layout of {g!r}: dataset obs_dim {got[-1]}, env spec "
                                    f"obs_dim {spec}")
    if problems:
        hint = (f" (load_demos(..., ignore={tuple(ignorable)!r}) skips the config checks; the observation "
                "layout is always checked)" if ignorable else "")
        raise DatasetError(f"demo set {where}was recorded for another env: " + "; ".join(problems) + hint)


IGNORABLE = ("preset", *CONFIG_FIELDS)


def _check_ignore(ignore) -> tuple[str, ...]:
    """``ignore`` of :func:`check_compatible` as a tuple of known names (a bare string is one name)."""
    names = (ignore,) if isinstance(ignore, str) else tuple(ignore)
    unknown = [n for n in names if n not in IGNORABLE]
    if unknown:
        raise InputError(f"ignore: unknown field(s) {', '.join(map(repr, unknown))}; allowed: "
                         f"{', '.join(IGNORABLE)}")
    return names


def check_layout(td: TensorDictBase, env, where: str = "") -> None:
    """Raise :class:`DatasetError` when a flat demo TensorDict ``[N]`` does not fit ``env`` (a preset name,
    an :class:`EnvConfig` or a batched env): every group's ``observation`` ``[N, n_g, obs_dim_g]``,
    ``action`` ``[N, n_g]`` in ``[0, n_actions_g)`` and, with messages, ``message`` in ``[0, comm_size)``.

    What :func:`check_compatible` can check from metadata, this checks from the data itself: the trainer
    calls it for a TensorDict that carries no metadata (built by hand, or a ``clone()``, which drops it).
    """
    cfg, _ = _env_config(env)
    if cfg is None:
        return
    problems = []
    if td.batch_dims != 1:
        problems.append(f"batch: a flat [N] set of transitions, got batch size {tuple(td.batch_size)}")
    for g in cfg.groups:
        n = cfg.teams[g]
        obs, act = td.get((g, "observation"), None), td.get((g, "action"), None)
        if obs is None or act is None:
            problems.append(f"group {g!r}: needs {g}/observation and {g}/action (groups in the data: "
                            f"{sorted(k for k in td.keys() if isinstance(td.get(k), TensorDictBase))})")
            continue
        if tuple(obs.shape[td.batch_dims:]) != (n, cfg.obs_dim(g)):
            problems.append(f"{g}/observation: per transition {list(obs.shape[td.batch_dims:])}, env "
                            f"[{n}, {cfg.obs_dim(g)}]")
        checks = [("action", act, cfg.n_actions(g))]
        if cfg.comm_size:
            msg = td.get((g, "message"), None)
            if msg is None:
                problems.append(f"{g}/message: missing, the env has comm_size {cfg.comm_size}")
            else:
                checks.append(("message", msg, cfg.comm_size))
        for name, v, high in checks:
            if tuple(v.shape[td.batch_dims:]) != (n,):
                problems.append(f"{g}/{name}: per transition {list(v.shape[td.batch_dims:])}, env [{n}]")
            elif v.is_floating_point() or (v.numel() and (int(v.min()) < 0 or int(v.max()) >= high)):
                problems.append(f"{g}/{name}: integers in [0, {high}) expected")
    if problems:
        raise DatasetError(f"demo set {where}does not fit the env: " + "; ".join(problems))


def load_demos(path: str | os.PathLike, env=None, *, verify: bool = True, ignore=()) -> TensorDict:
    """Load a demo set written by :func:`save_demos` (memory-mapped, read lazily, copy-on-write: an in-place
    edit of the loaded tensors stays in this process and never reaches the files or another process's map).

    Refuses (``DatasetError``, a ``ValueError``) a dataset whose metadata was edited, whose files are
    missing, truncated or (``verify=True``: sha256 of every file) corrupted, whose stored keys or shapes
    disagree with the metadata, or, when ``env`` is given (a batched env, its ``EnvConfig`` or a preset
    name), one recorded for another preset family, team, observation layout, comm size or any other env
    parameter (minus the config fields named in ``ignore``, e.g. ``ignore=("max_steps",)``). The message
    names each field with the dataset's and the env's values.
    """
    path = Path(path)
    meta = _read_meta(path)
    _check_files(path, meta, verify)
    try:
        td = TensorDict.load_memmap(path / DATA_DIR, mode="r")  # copy-on-write: edits never reach the files
    except Exception as err:  # corrupted tensordict meta.json, shape / file mismatch, …
        raise DatasetError(f"demo set {path}: cannot read the data ({type(err).__name__}: {err})") from None
    if td.batch_dims != 1 or td.shape[0] != meta["num_transitions"]:
        raise DatasetError(f"demo set {path}: {tuple(td.shape)} transitions stored, metadata says "
                           f"{meta['num_transitions']}")
    layout = _layout(td)
    if layout != meta["layout"]:
        diff = sorted(k for k in set(layout) | set(meta["layout"]) if layout.get(k) != meta["layout"].get(k))
        raise DatasetError(f"demo set {path}: stored keys differ from the metadata layout: {', '.join(diff)}")
    check_compatible(meta, td, env, ignore=ignore, where=f"{path} ")
    return _attach(td, meta)


def config_of(meta_or_td) -> EnvConfig:
    """The :class:`EnvConfig` a dataset was recorded with (from its metadata or a loaded TensorDict)."""
    meta = meta_or_td if isinstance(meta_or_td, dict) else demo_metadata(meta_or_td)
    d = dict(meta["env_config"])
    names = {f.name for f in dataclasses.fields(EnvConfig)}
    return EnvConfig(**{k: v for k, v in d.items() if k in names})


def demo_env(path: str | os.PathLike) -> tuple[str | None, dict]:
    """``(preset, comm overrides)`` of the env a demo set at ``path`` was recorded for, from its (checksummed)
    metadata, without reading the data.

    The overrides are ``{"comm_size": M, "null_message": bool}`` for a set with messages (e.g. converted
    withComm recordings, or expert demos with K-means messages) and ``{}`` without; ``preset`` is the
    metadata's ``preset`` (``None`` when it names none). Raises :class:`DatasetError` for a damaged set.
    """
    meta = _read_meta(Path(path))
    env_config = meta.get("env_config") or {}
    over: dict = {}
    if env_config.get("comm_size"):
        over = {"comm_size": int(env_config["comm_size"]),
                "null_message": bool(env_config.get("null_message"))}
    return meta.get("preset"), over
