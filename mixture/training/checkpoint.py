"""Atomic checkpoints: a crash mid-write never leaves a half-written file where a good one was."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

from mixture._files import current_umask
from mixture.errors import InputError


def atomic_save(obj, path: str | os.PathLike) -> None:
    """``torch.save(obj)`` into a temp file beside ``path``, fsync it, then ``os.replace`` it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes it 0600: ordinary permissions
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(text: str, path: str | os.PathLike) -> None:
    """Write ``text`` to ``path`` atomically (temp file + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes it 0600: ordinary permissions
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Load a checkpoint written by :func:`atomic_save` (CPU tensors)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    return torch.load(path, map_location="cpu", weights_only=False)


def check_out_dir(out: Path, seeds: list[int] | None, resume: bool, *, same_seeds: bool = True) -> None:
    """Refuse an ``--out`` whose files a run of this kind would overwrite: a run (solo or group) without
    ``--resume``, a group's directory for a solo run, a solo run's for a group, a group of other seeds, or a
    member directory ``OUT/seed_<k>`` whose checkpoint is a solo run's, for a group that has no checkpoint
    yet. ``seeds``: a group's seeds, ``None`` for a solo run. ``Trainer.run`` checks the kinds only
    (``resume=True, same_seeds=False``): the Python API may start a run afresh over its own kind's files, and
    a study trains a new group of seeds in the directory of a finished one."""
    group_ckpt = out / "checkpoints" / "group.pt"
    again = f"{out} already holds a run; pass --resume to continue it or choose another --out"
    if seeds is None:
        if group_ckpt.exists() or any(out.glob("seed_*/config.json")):
            raise InputError(f"{out} holds a group of seeds (mixture train --seeds ...): a solo run there "
                             "would overwrite its summary.json and hide its seeds; resume the group with its "
                             "--seeds or choose another --out")
        if (out / "checkpoints" / "last.pt").exists() and not resume:
            raise InputError(again)
        return
    if (out / "config.json").exists() or (out / "checkpoints" / "last.pt").exists():
        raise InputError(f"{out} holds a solo run: a group of seeds there would overwrite its summary.json; "
                         f"choose another --out")
    if group_ckpt.exists():
        if not same_seeds:
            return
        try:
            held = [int(s) for s in load_checkpoint(group_ckpt)["seeds"]]
        except Exception:  # unreadable: the trainer's resume says so
            held = list(seeds)
        if held != list(seeds):
            raise InputError(f"{out} holds a group of seeds {held}, not {list(seeds)}: resume it with "
                             f"--seeds {' '.join(map(str, held))}, or choose another --out")
        if not resume:
            raise InputError(again)
        return
    for s in seeds:
        member = out / f"seed_{s}" / "checkpoints" / "last.pt"
        if member.exists() and "group" not in load_checkpoint(member):
            raise InputError(f"{member.parent.parent} holds a solo run (its checkpoints/last.pt) and {out} "
                             "has no group checkpoint to resume: a new group would overwrite it; choose "
                             "another --out")
