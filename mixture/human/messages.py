"""The withComm message menu (Section 3.6.2, Fig. 5): 26 messages, the env's ``comm_size=26`` with null.

Options 1–6 each need a quadrant 1–4 (24 messages), option 7 says the previous statement was incorrect and
option 8 is the null message ("nothing important"). Message index (the env's ``(g, "message")``):

* option ``o`` in 1..6 with quadrant ``q`` in 1..4 -> ``(o - 1) * 4 + (q - 1)`` (0..23);
* option 7 -> 24; option 8 -> 25 = :data:`NULL_MESSAGE` (all-zero with ``null_message=True``).

Any other key (in either stage of the menu) selects the null message, as the paper's instructions say.

The options cover the paper's anticipatory information sharing (telling teammates what I see / what I did /
where I go, unprompted) and deliberative information sharing (the team's next goal: what I need done where):

====== =============================================== ============================ ======================
option text (``{q}`` = quadrant)                          shares                       kind
====== =============================================== ============================ ======================
1      I see fire in quadrant {q}.                       what I see                   anticipatory
2      No fire in quadrant {q}: it is searched.          what I see                   anticipatory
3      I am heading to quadrant {q}.                     where I go                   both
4      I put out a fire in quadrant {q}.                 what I did                   anticipatory
5      Need a quadcopter to search quadrant {q}.         what I need                  deliberative
6      Need a ground robot to put out the fire in {q}.   what I need                  deliberative
7      Previous statement incorrect.                     correction                   –
8      Null; nothing important.                          nothing                      –
====== =============================================== ============================ ======================

Quadrants are numbered in reading order: 1 top-left, 2 top-right, 3 bottom-left, 4 bottom-right (the game
draws the numbers on the map). :func:`quadrant_of` maps a cell to its quadrant.
"""

from __future__ import annotations

from dataclasses import dataclass

from mixture.envs.presets import PAPER_COMM_SIZE
from mixture.errors import InputError

N_MESSAGES = PAPER_COMM_SIZE
N_QUADRANTS = 4
N_QUADRANT_OPTIONS = 6
INCORRECT_MESSAGE = 24
NULL_MESSAGE = 25
QUADRANT_NAMES = {1: "top-left", 2: "top-right", 3: "bottom-left", 4: "bottom-right"}


@dataclass(frozen=True)
class MenuOption:
    key: int  # the number key, 1..8
    text: str  # with "{q}" for options that need a quadrant
    shares: str
    kind: str


MENU: tuple[MenuOption, ...] = (
    MenuOption(1, "I see fire in quadrant {q}.", "what I see", "anticipatory"),
    MenuOption(2, "No fire in quadrant {q}: it is searched.", "what I see", "anticipatory"),
    MenuOption(3, "I am heading to quadrant {q}.", "where I go", "anticipatory / deliberative"),
    MenuOption(4, "I put out a fire in quadrant {q}.", "what I did", "anticipatory"),
    MenuOption(5, "Need a quadcopter to search quadrant {q}.", "what I need", "deliberative"),
    MenuOption(6, "Need a ground robot to put out the fire in quadrant {q}.", "what I need", "deliberative"),
    MenuOption(7, "Previous statement incorrect.", "correction", "-"),
    MenuOption(8, "Null; nothing important.", "nothing", "-"),
)


def message_index(option: int, quadrant: int | None = None) -> int:
    """Message index of menu ``option`` (1..8) and ``quadrant`` (1..4, options 1–6 only)."""
    if not isinstance(option, int) or not 1 <= option <= 8:
        raise InputError(f"menu option must be 1..8, got {option!r}")
    if option <= N_QUADRANT_OPTIONS:
        if not isinstance(quadrant, int) or not 1 <= quadrant <= N_QUADRANTS:
            raise InputError(f"option {option} needs a quadrant 1..4, got {quadrant!r}")
        return (option - 1) * N_QUADRANTS + (quadrant - 1)
    if quadrant is not None:
        raise InputError(f"option {option} takes no quadrant")
    return INCORRECT_MESSAGE if option == 7 else NULL_MESSAGE


def decode(index: int) -> tuple[int, int | None]:
    """``(option, quadrant or None)`` of a message index 0..25."""
    if not isinstance(index, int) or not 0 <= index < N_MESSAGES:
        raise InputError(f"message index must be 0..{N_MESSAGES - 1}, got {index!r}")
    if index < NULL_MESSAGE - 1:
        return index // N_QUADRANTS + 1, index % N_QUADRANTS + 1
    return (7, None) if index == INCORRECT_MESSAGE else (8, None)


def message_text(index: int) -> str:
    """The text of message ``index`` (e.g. ``message_text(0) == "I see fire in quadrant 1."``)."""
    option, quadrant = decode(index)
    text = MENU[option - 1].text
    return text.format(q=quadrant) if quadrant is not None else text


#: Every message text, by index 0..25.
MESSAGES: tuple[str, ...] = tuple(message_text(i) for i in range(N_MESSAGES))


def quadrant_of(x: int, y: int, n: int) -> int:
    """Quadrant 1..4 (reading order) of cell ``(x, y)`` on an ``n x n`` map."""
    right = x >= n / 2
    bottom = y >= n / 2
    return 1 + int(right) + 2 * int(bottom)


class MessageMenu:
    """The two-stage menu as a key-driven state machine.

    ``press(key)`` takes a key name (``"1"``..``"8"`` or anything else) and returns the chosen message index
    once the selection is complete, else ``None`` (waiting for the quadrant). Any key other than the valid
    numbers of the current stage selects :data:`NULL_MESSAGE`. ``keys`` lists the keys pressed.
    """

    def __init__(self):
        self.option: int | None = None
        self.keys: list[str] = []

    @property
    def stage(self) -> str:
        return "option" if self.option is None else "quadrant"

    def press(self, key: str) -> int | None:
        self.keys.append(key)
        digit = int(key) if key in {"1", "2", "3", "4", "5", "6", "7", "8"} else None
        if self.option is None:
            if digit is None:
                return NULL_MESSAGE
            if digit <= N_QUADRANT_OPTIONS:
                self.option = digit
                return None
            return message_index(digit)
        if digit is None or digit > N_QUADRANTS:
            return NULL_MESSAGE
        return message_index(self.option, digit)


#: Short forms of the options for the side panel's "Last messages" list (one line per robot).
SHORT: tuple[str, ...] = ("fire in quadrant {q}", "no fire in quadrant {q}", "heading to quadrant {q}",
                          "put out a fire in quadrant {q}", "need a quadcopter in quadrant {q}",
                          "need a ground robot in quadrant {q}", "previous statement incorrect", "nothing")


def message_short(index: int) -> str:
    """A short form of message ``index`` (``message_short(22) == "need a ground robot in quadrant 3"``)."""
    option, quadrant = decode(index)
    text = SHORT[option - 1]
    return text.format(q=quadrant) if quadrant is not None else text
