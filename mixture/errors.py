"""The library's error for bad input.

:class:`InputError` (a ``ValueError``) is raised wherever the library validates what a user gave it — a
preset or algorithm name, a config field, a dataset recorded for another env, an action of the wrong shape
or range — with a message that names the field and the allowed values. The command line prints these as
one line and exits with status 2; any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input: the message names the field and the allowed values."""
