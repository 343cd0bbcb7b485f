"""The FireCommander game of the user study: people demonstrate team play (and messages), recorded as data.

* :mod:`.game` — the game (:class:`~.game.FireCommanderGame`, pygame-free) and its pygame view and loop;
* :mod:`.levels` — Easy / Moderate / Hard (Table 2) and a practice round;
* :mod:`.score` — the score of Section 3.5 over wall-clock time;
* :mod:`.messages` — the 26-message withComm menu;
* :mod:`.recording` — crash-safe JSON-lines recordings;
* :mod:`.convert` — recordings -> demonstration datasets (:func:`mixture.data.save_demos` format);
* :mod:`.replay` — step through a recorded game;
* :mod:`.autopilot` — synthetic participants (:class:`~.autopilot.FairPlayer`, :func:`~.autopilot.simulate`).

pygame (the ``ui`` extra) is imported only to draw.
"""

from .game import CONDITIONS, FireCommanderGame, ManualClock
from .levels import LEVELS, Level, get_level
from .messages import MESSAGES, NULL_MESSAGE, message_index, message_text
from .recording import Recording, RecordingError, read_recording
from .score import Score

__all__ = ["CONDITIONS", "FireCommanderGame", "LEVELS", "Level", "MESSAGES", "ManualClock", "NULL_MESSAGE",
           "Recording", "RecordingError", "Score", "get_level", "message_index", "message_text",
           "read_recording"]
