"""Recordings that lose nothing: one JSON object per line, appended, flushed and fsynced as it happens.

A recording (``*.jsonl``) holds, in order:

* one ``{"type": "header", ...}`` line written when the round starts: format and version, participant id,
  level, condition, seed, env preset, team and map, the level's spread period and score rate, the turn order,
  ``started_at`` (local ISO time) and the initial state;
* ``{"type": "spread", ...}`` lines, each written the moment the fire spreads (game time ``t`` in seconds
  since the start, ``n_spreads`` so far, burning cells, score);
* ``{"type": "turn", ...}`` lines, each written when a robot's turn completes: ``turn`` (0, 1, …),
  ``round``, ``agent`` (env order: quadcopters first), ``group``, ``action`` (env id: 0 up, 1 right, 2 down,
  3 left, 4 stay, 5 extinguish), ``key``, with withComm ``message`` (0..25) and ``message_keys``;
  ``t_prompt``/``t_message``/``t_action`` (game seconds), ``n_spreads`` (spreads applied before the action),
  score events, ``score`` and the ``state`` after the turn;
* a final ``{"type": "end", ...}`` line: ``outcome`` (``win``, ``loss`` or ``quit``), ``t_end``,
  ``final_score``, counts, ``ended_at`` and the final state.

Every line is written with ``flush`` + ``os.fsync``, so a killed or crashed game keeps every completed turn
(at worst the line being written is cut; :func:`read_recording` drops an unterminated last line).

A state is ``{"x": [...], "y": [...], "burning": [cells], "known": [cells], "fronts": [[x, y, alive]...],
"num_extinguished": n}`` with cells ``y * N + x`` (row-major, as the env).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from mixture.errors import InputError

from .levels import CONDITIONS, LEVELS

FORMAT = "mixture-human-recording"
FORMAT_VERSION = 1
SUFFIX = ".jsonl"


class RecordingError(InputError):
    """A file that is not a readable recording."""


class RecordingWriter:
    """Append-only JSON-lines writer; every :meth:`write` is on disk (flush + fsync) when it returns."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "x", encoding="utf-8")  # never overwrite a recording
        self._fsync_dir()

    def _fsync_dir(self) -> None:
        try:
            fd = os.open(self.path.parent, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)

    def write(self, record: dict) -> None:
        if self._f.closed:
            raise RecordingError(f"recording {self.path} is closed")
        line = json.dumps(record, separators=(",", ":"), allow_nan=False)
        self._f.write(line + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed


def recording_name(participant: str, level: str, condition: str, seed: int, stamp: str) -> str:
    """``<participant>_<level>_<condition>_<stamp>_seed<seed>.jsonl`` (unsafe characters replaced)."""
    safe = re.sub(r"[^A-Za-z0-9.-]+", "-", str(participant)).strip("-") or "anon"
    return f"{safe}_{level}_{condition}_{stamp}_seed{seed}{SUFFIX}"


@dataclass
class Recording:
    """A parsed recording. ``end`` is ``None`` for a game that was killed before it finished."""

    path: Path | None
    header: dict
    turns: list[dict] = field(default_factory=list)
    spreads: list[dict] = field(default_factory=list)
    end: dict | None = None
    truncated_tail: bool = False  # an unterminated last line was dropped

    @property
    def complete(self) -> bool:
        return self.end is not None

    @property
    def outcome(self) -> str:
        return self.end["outcome"] if self.end else "incomplete"

    @property
    def condition(self) -> str:
        return self.header["condition"]

    @property
    def level(self) -> str:
        return self.header["level"]

    @property
    def n_agents(self) -> int:
        return len(self.header["agents"])


#: The fields of each record that the replay and the conversion read, with their JSON types.
REQUIRED_FIELDS = {
    "header": {"format_version": int, "level": str, "condition": str, "preset": str, "seed": int,
               "agents": list, "initial_state": dict},
    "turn": {"turn": int, "agent": int, "action": int, "n_spreads": int, "state": dict},
    "end": {"outcome": str, "n_spreads": int, "final_state": dict},
}
_STATE_FIELDS = ("initial_state", "state", "final_state")


def _check_fields(path: Path, no: int, kind: str, obj: dict) -> None:
    """Refuse a record that lacks a field the replay reads, or holds one of another type."""
    for name, typ in REQUIRED_FIELDS[kind].items():
        v = obj.get(name)
        if v is None or isinstance(v, bool) or not isinstance(v, typ):
            got = "missing" if name not in obj else f"{v!r}"
            raise RecordingError(f"{path}: line {no} ({kind} record): field {name!r} must be a JSON "
                                 f"{typ.__name__}; got {got}")
        if name in _STATE_FIELDS and not isinstance(v.get("known"), list):
            raise RecordingError(f"{path}: line {no} ({kind} record): field {name!r} lacks its 'known' "
                                 f"cells")
    if kind == "header":
        if obj["level"] not in LEVELS or obj["condition"] not in CONDITIONS:
            raise RecordingError(f"{path}: line {no} (header): level {obj['level']!r} / condition "
                                 f"{obj['condition']!r}; allowed: levels {', '.join(LEVELS)}, conditions "
                                 f"{', '.join(CONDITIONS)}")
    if "message" in obj and (isinstance(obj["message"], bool) or not isinstance(obj["message"], int)):
        raise RecordingError(f"{path}: line {no} (turn record): field 'message' must be an integer; got "
                             f"{obj['message']!r}")


def read_recording(path: str | os.PathLike) -> Recording:
    """Parse a recording. Tolerates a cut last line (the game died while writing it); refuses anything else
    that is malformed (:class:`RecordingError` naming the file and line)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    tail = lines.pop()  # after the last newline: b"" for a clean file, else a cut line
    rec: Recording | None = None
    for no, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise RecordingError(f"{path}: line {no} is not JSON ({err})") from None
        kind = obj.get("type") if isinstance(obj, dict) else None
        if rec is None:
            if kind != "header" or obj.get("format") != FORMAT:
                raise RecordingError(f"{path} is not a {FORMAT} file (first line is not its header)")
            _check_fields(path, no, "header", obj)
            if obj["format_version"] > FORMAT_VERSION:
                raise RecordingError(f"{path}: format version {obj.get('format_version')} is newer than "
                                     f"this mixture reads ({FORMAT_VERSION})")
            rec = Recording(path, obj)
            continue
        if rec.end is not None:
            raise RecordingError(f"{path}: line {no} follows the end record")
        if kind in REQUIRED_FIELDS:
            _check_fields(path, no, kind, obj)
        if kind == "turn":
            if obj.get("turn") != len(rec.turns):
                raise RecordingError(f"{path}: line {no} is turn {obj.get('turn')}, expected "
                                     f"{len(rec.turns)}")
            rec.turns.append(obj)
        elif kind == "spread":
            rec.spreads.append(obj)
        elif kind == "end":
            rec.end = obj
        else:
            raise RecordingError(f"{path}: line {no} has unknown record type {kind!r}")
    if rec is None:
        raise RecordingError(f"{path} is empty or holds no complete header line")
    rec.truncated_tail = bool(tail.strip())
    return rec


def find_recordings(paths) -> list[Path]:
    """Every ``*.jsonl`` under the given files / directories, sorted by path."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob(f"*{SUFFIX}") if q.is_file()))
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"no recording or directory at {p}")
    return sorted(dict.fromkeys(out))
