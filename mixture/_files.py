"""File helpers shared by the dataset writer (mixture.data) and the checkpoints (mixture.training)."""

from __future__ import annotations

import os


def current_umask() -> int:
    """The process's umask (``os.umask`` can only be read by setting it; it is put back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
