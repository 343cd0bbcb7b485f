"""Run metrics: ``metrics.csv`` (always; rewritten atomically after every row, so a kill never corrupts
it) and optionally a TorchRL logger (``tensorboard`` or ``wandb``; wandb works offline with
``WANDB_MODE=offline``)."""

from __future__ import annotations

import csv
import io
import math
import numbers
from pathlib import Path

from mixture.errors import InputError
from mixture.training.checkpoint import atomic_write_text

_BACKEND_PACKAGES = {"tensorboard": ("tensorboard", "pip install tensorboard"),
                     "wandb": ("wandb", "pip install 'mixture[wandb]'")}


def require_backend(backend: str) -> None:
    """Refuse, before any training, a logger whose package is not installed (TorchRL imports it lazily, at
    the first logged row)."""
    import importlib.util

    if backend in _BACKEND_PACKAGES:
        package, install = _BACKEND_PACKAGES[backend]
        if importlib.util.find_spec(package) is None:
            raise InputError(f"logger {backend!r} needs the {package!r} package: {install} (or --logger csv)")


class MetricsLog:
    """Rows of scalars keyed by ``iteration``.

    Args:
        path: the CSV file.
        backend: ``"csv"`` (nothing more), ``"tensorboard"`` or ``"wandb"`` (TorchRL loggers, imported
            lazily).
        config: saved as hyper-parameters in the backend.
        exp_name: experiment name for the backend.
    """

    def __init__(self, path: str | Path, backend: str = "csv", config=None, exp_name: str = "mixture"):
        self.path = Path(path)
        self.rows: list[dict] = []
        if self.path.exists():
            self.rows = read_metrics(self.path)
        self.backend_name = backend
        require_backend(backend)
        self.config = config
        self.exp_name = exp_name
        self._backend = None

    def _logger(self):
        if self.backend_name == "csv" or self._backend is not None:
            return self._backend
        from torchrl.record.loggers import get_logger

        kwargs, log_dir = {}, self.path.parent / self.backend_name
        if self.backend_name == "wandb":  # writes <run dir>/wandb/; WANDB_MODE=offline needs no network
            # one run per seed: a group's seeds share a process, where wandb.init would return the active run
            kwargs["wandb_kwargs"] = {"project": "mixture", "reinit": "create_new"}
            log_dir = self.path.parent
        self._backend = get_logger(self.backend_name, logger_name=str(log_dir), experiment_name=self.exp_name,
                                   **kwargs)
        if self.config is not None:
            import dataclasses
            try:
                self._backend.log_hparams({k: v for k, v in dataclasses.asdict(self.config).items()
                                           if isinstance(v, (int, float, str, bool))})
            except Exception:  # noqa: BLE001 - hyper-parameters are a convenience
                pass
        return self._backend

    def truncate(self, iteration: int) -> None:
        """Drop rows after ``iteration`` (a resumed run rewrites what the killed run logged past its last
        checkpoint)."""
        self.rows = [r for r in self.rows if r.get("iteration", 0) <= iteration]
        self._flush()

    def write(self, row: dict) -> None:
        """Append ``row`` (scalars: ints, floats, bools as 0/1, numpy scalars, one-element tensors; None is
        an empty cell) and rewrite the file."""
        row = {k: _scalar(k, v) for k, v in row.items() if v is not None}
        self.rows.append(row)
        self._flush()
        backend = self._logger()
        if backend is not None:
            # env frames; an offline method (bc-dc) collects none: its epochs (iterations) instead
            step = int(row.get("frames") or row.get("iteration", 0))
            for k, v in row.items():
                if isinstance(v, (int, float)) and math.isfinite(float(v)):
                    backend.log_scalar(k, float(v), step=step)

    def _flush(self) -> None:
        cols: list[str] = []
        for r in self.rows:
            cols += [k for k in r if k not in cols]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols)
        w.writeheader()
        for r in self.rows:
            w.writerow(r)
        atomic_write_text(buf.getvalue(), self.path)

    def close(self) -> None:
        if self._backend is not None and self.backend_name == "wandb":
            try:
                self._backend.experiment.finish()
            except Exception:  # noqa: BLE001
                pass


def _scalar(key: str, v) -> int | float:
    """``v`` as a Python int or float that :func:`read_metrics` reads back."""
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, (int, float)):
        return v
    if isinstance(v, numbers.Integral):
        return int(v)
    if isinstance(v, numbers.Real):
        return float(v)
    if hasattr(v, "numel") and v.numel() == 1:  # a one-element tensor
        return _scalar(key, v.item())
    raise TypeError(f"metrics: {key!r} = {v!r} is not a scalar number")


def read_metrics(path: str | Path) -> list[dict]:
    """Rows of ``metrics.csv`` as dicts of floats (empty cells omitted; ``iteration``/``frames`` ints)."""
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row = {}
            for k, v in r.items():
                if v in ("", None):
                    continue
                row[k] = int(float(v)) if k in ("iteration", "frames") else float(v)
            rows.append(row)
    return rows
