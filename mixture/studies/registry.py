"""Studies as registry entries, like algorithms: a study is a grid of presets x arms x seeds at a budget and
a profile, with the claims its report judges (docs/results.md).

An **arm** is an algorithm of :mod:`mixture.algorithms` plus ``TrainConfig`` overrides (Fig. 7's
decentralized arm: ``Arm("decentralized-no-bc", "mixture", {"bc": "none", "discriminator":
"decentralized"})``). Arms with the same name in two studies are the same runs: they must then have the
same algorithm and overrides, and a shared ``--out`` trains them once (Fig. 8's ``mixture`` arm is Fig. 6's).

A user's study is a small TOML file with the same fields (:func:`load_study`)::

    name = "my-study"
    presets = ["fc-5x5"]
    seeds = [0, 1, 2]
    profile = "paper"          # or "fast" (mixture train --fast)
    # profiles = { "fc-5x5" = "fast" }   # optional: a preset's own profile (the others: profile)
    frames = 327680            # optional: the budget (default: the difficulty's, as mixture train)
    [[arms]]
    name = "mixture"
    algo = "mixture"
    [[arms]]
    name = "no-mim"
    algo = "mixture"
    overrides = { mim_coef = 0.0 }
    [[claims]]
    kind = "beats-all"
    arm = "mixture"
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mixture.algorithms import list_algorithms
from mixture.errors import InputError

PROFILES = ("paper", "fast")
GROUPING = ("auto", "always", "never")
#: What a claim asserts about ``arm`` against each arm of ``against`` (lower steps-to-finish is better):
#:   beats-all: its final IQM is lower than every other's (the 95 % CI of the difference excludes 0);
#:   competitive: it is at most ``margin`` (a fraction of the other's IQM) worse than every other;
#:   sample-efficiency: it reaches 1.1x its own final IQM in fewer frames (never reaching it: the budget).
CLAIM_KINDS = ("beats-all", "competitive", "sample-efficiency")
#: ``TrainConfig`` fields a study or an arm may not set: the runner sets them per trial.
RESERVED = ("env", "algo", "seed", "out", "logger")


@dataclass(frozen=True)
class Arm:
    """One arm: ``algo`` with ``overrides`` (``TrainConfig`` fields), shown as ``label``."""

    name: str
    algo: str
    overrides: dict = field(default_factory=dict)
    label: str = ""

    @property
    def title(self) -> str:
        return self.label or self.name


@dataclass(frozen=True)
class Claim:
    """A claim of the paper, judged per preset from the final (or per-seed frames-to-level) IQMs' CIs.

    Attributes:
        kind: one of :data:`CLAIM_KINDS`.
        arm: the arm the claim is about.
        against: the arms it is compared with (default: every other arm of the study).
        presets: where it is judged (default: every preset of the study).
        margin: ``competitive``'s tolerance, a fraction of the other arm's IQM.
        text: the claim in the paper's words.
    """

    kind: str
    arm: str
    against: tuple[str, ...] = ()
    presets: tuple[str, ...] = ()
    margin: float = 0.1
    text: str = ""


@dataclass(frozen=True)
class Study:
    """A grid: every preset x arm x seed, each run as ``mixture train`` would run it.

    Attributes:
        name: registry key (and the name of its record under ``OUT/studies/``).
        presets: env presets (``mixture envs``).
        arms: :class:`Arm` s.
        seeds: default seeds (``mixture study run --seeds`` overrides).
        frames: the budget in env frames per run (``None``: the difficulty's, as ``mixture train``).
        profile: ``paper`` (the ``mixture train`` defaults) or ``fast`` (``mixture train --fast``).
        profiles: a preset's own profile where it differs from ``profile`` (``{"fc-10x10": "paper"}``).
            ``mixture study run`` records the profile each preset ran at here, so that a study run at
            ``fast`` on the 5x5 presets and at ``paper`` on fc-10x10 is reported as both.
        overrides: ``TrainConfig`` fields for every arm (an arm's own win).
        threads: torch threads (and Ray CPUs) per run; a group of seeds is one task with this many CPUs.
        group: train a (preset, arm)'s seeds as one vectorised group: ``auto`` where it is faster (width
            64: the 5x5 presets, docs/performance.md, "Seeds in parallel"), ``always`` or ``never``.
        claims: :class:`Claim` s the report judges.
        figure: which figure of the paper the report draws it as (``fig6`` pools easy/medium/hard).
        description: one line.
    """

    name: str
    presets: tuple[str, ...]
    arms: tuple[Arm, ...]
    seeds: tuple[int, ...] = (0, 1, 2)
    frames: int | None = None
    profile: str = "paper"
    profiles: dict = field(default_factory=dict)
    overrides: dict = field(default_factory=dict)
    threads: int = 1
    group: str = "auto"
    claims: tuple[Claim, ...] = ()
    figure: str = ""
    description: str = ""

    def profile_of(self, preset: str) -> str:
        """The profile ``preset`` runs at: its entry of ``profiles``, else ``profile``."""
        return self.profiles.get(preset, self.profile)

    def arm(self, name: str) -> Arm:
        for a in self.arms:
            if a.name == name:
                return a
        arms = ", ".join(a.name for a in self.arms)
        raise InputError(f"study {self.name!r} has no arm {name!r}; arms: {arms}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


# ---------------------------------------------------------------------------------------------- entries
_SIZES = {"easy": "5x5", "medium": "10x10", "hard": "20x20"}
_FAMILIES = ("pp", "pcp", "fc")
#: Fig. 6's methods (supplement Sec. 5.1; docs/original.md#methods).
FIG6_ARMS = (
    Arm("mixture", "mixture", label="MixTURE"),
    Arm("nc-ma-gail", "nc-ma-gail", label="NC MA-GAIL"),
    Arm("ma-gail", "ma-gail", label="MA-GAIL"),
    Arm("marl", "marl", label="MARL"),
    Arm("bc-dc", "bc-dc", label="BC+DC"),
)
_NO_BC = Arm("mixture-no-bc", "mixture", {"bc": "none"}, "mixed (no BC)")


def _fig6(difficulty: str) -> Study:
    presets = tuple(f"{f}-{_SIZES[difficulty]}" for f in _FAMILIES)
    return Study(
        f"fig6-{difficulty}", presets, FIG6_ARMS, figure="fig6",
        claims=(Claim("beats-all", "mixture", text="MixTURE outperforms all baselines at convergence"),
                Claim("sample-efficiency", "mixture", text="MixTURE has a lower sample complexity")),
        description=f"Fig. 6, {difficulty}: MixTURE vs NC MA-GAIL, MA-GAIL, MARL and BC+DC on the "
                    f"{_SIZES[difficulty]} presets")


_EASY = tuple(f"{f}-5x5" for f in _FAMILIES)

STUDIES: dict[str, Study] = {
    **{f"fig6-{d}": _fig6(d) for d in ("easy", "medium", "hard")},
    "fig7": Study(
        "fig7", _EASY,
        (dataclasses.replace(_NO_BC, label="mixed"),
         Arm("decentralized-no-bc", "mixture", {"bc": "none", "discriminator": "decentralized"},
             "decentralized"),
         Arm("centralized-no-bc", "mixture", {"bc": "none", "discriminator": "centralized"}, "centralized")),
        figure="fig7",
        claims=(Claim("competitive", "mixture-no-bc",
                      text="the mixed discriminator is competitive with or better than the decentralized and "
                           "centralized ones"),),
        description="Fig. 7: mixed vs decentralized vs centralized discriminator, lambda_BC = 0"),
    "fig8": Study(
        "fig8", _EASY,
        (Arm("mixture", "mixture", label="MIM"),
         Arm("mixture-no-mim", "mixture", {"mim_coef": 0.0}, "no MIM")),
        figure="fig8",
        claims=(Claim("sample-efficiency", "mixture", presets=("fc-5x5",),
                      text="MIM improves sample efficiency on FC"),
                Claim("competitive", "mixture", presets=("pp-5x5", "pcp-5x5"),
                      text="MIM does not hurt PP and PCP")),
        description="Fig. 8: MIM on vs off"),
    "fig9": Study(
        "fig9", (*_EASY, "fc-10x10"),
        (Arm("mixture", "mixture", label="online BC"),
         Arm("mixture-bc-pretrain", "mixture", {"bc": "offline"}, "BC pretraining"),
         dataclasses.replace(_NO_BC, label="no BC")),
        figure="fig9",
        claims=(Claim("beats-all", "mixture", text="online BC has the best final performance"),),
        description="Fig. 9: online BC vs BC pretraining vs no BC"),
}


def list_studies() -> list[str]:
    return list(STUDIES)


def get_study(name_or_file: str | Path) -> Study:
    """A registry entry by name, or a study file (``.toml`` / ``.json``)."""
    text = str(name_or_file)
    if text in STUDIES:
        return STUDIES[text]
    path = Path(text)
    if path.suffix in (".toml", ".json") or path.exists():
        return load_study(path)
    raise InputError(f"unknown study {text!r}; allowed: {', '.join(STUDIES)}, or a .toml / .json study file")


# ---------------------------------------------------------------------------------------------- files
_STUDY_FIELDS = {f.name for f in dataclasses.fields(Study)}
_ARM_FIELDS = {f.name for f in dataclasses.fields(Arm)}
_CLAIM_FIELDS = {f.name for f in dataclasses.fields(Claim)}


def _toml_loads(text: str) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    return tomllib.loads(text)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (TOML or JSON with :class:`Study`'s fields)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"study file {path} does not exist")
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix == ".json" else _toml_loads(text)
    except Exception as err:  # tomllib.TOMLDecodeError / json.JSONDecodeError
        raise InputError(f"study file {path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'}: "
                         f"{err}") from None
    return study_from_dict(data, where=str(path))


def _unknown(kind: str, data: dict, allowed: set, where: str) -> None:
    bad = sorted(set(data) - allowed)
    if bad:
        raise InputError(f"{where}: unknown {kind} field{'s' if len(bad) > 1 else ''} {', '.join(bad)}; "
                         f"allowed: {', '.join(sorted(allowed))}")


def _tables(data: dict, key: str, fields: set, required: tuple[str, str], where: str) -> list[dict]:
    """``data[key]`` checked as a list of tables with only ``fields`` and the two ``required`` ones."""
    items = data.get(key, [])
    for i, item in enumerate(items if isinstance(items, list) else [None]):
        if not isinstance(item, dict):
            raise InputError(f"{where}: {key} must be a list of tables with fields "
                             f"{', '.join(sorted(fields))}")
        _unknown(f"{key}[{i}]", item, fields, where)
        if any(r not in item for r in required):
            raise InputError(f"{where}: {key}[{i}] needs {required[0]} and {required[1]}")
    return items


def study_from_dict(data: dict, where: str = "study") -> Study:
    """A validated :class:`Study` from plain data (a parsed file or ``Study.to_dict()``)."""
    if not isinstance(data, dict):
        raise InputError(f"{where}: a study is a table of fields; allowed: "
                         f"{', '.join(sorted(_STUDY_FIELDS))}")
    _unknown("study", data, _STUDY_FIELDS, where)
    for req in ("name", "presets", "arms"):
        if req not in data:
            raise InputError(f"{where}: missing field {req!r} (a study needs name, presets and arms)")
    arms = [Arm(a["name"], a["algo"], dict(a.get("overrides", {})), a.get("label", ""))
            for a in _tables(data, "arms", _ARM_FIELDS, ("name", "algo"), where)]
    claims = [Claim(c["kind"], c["arm"], tuple(c.get("against", ())), tuple(c.get("presets", ())),
                    float(c.get("margin", 0.1)), c.get("text", ""))
              for c in _tables(data, "claims", _CLAIM_FIELDS, ("kind", "arm"), where)]
    kw = {k: v for k, v in data.items() if k not in ("arms", "claims")}
    for k in ("presets", "seeds"):
        if k in kw:
            if not isinstance(kw[k], (list, tuple)):
                raise InputError(f"{where}: {k} must be a list; got {kw[k]!r}")
            kw[k] = tuple(kw[k])
    study = Study(**kw, arms=tuple(arms), claims=tuple(claims))
    validate_study(study, where)
    return study


def validate_study(s: Study, where: str | None = None) -> None:
    """Raise :class:`InputError` naming the first bad field of ``s`` and its allowed values."""
    from mixture.envs.presets import list_presets
    from mixture.training.config import TrainConfig

    where = where or f"study {s.name!r}"
    if not isinstance(s.name, str) or not s.name or "/" in s.name:
        raise InputError(f"{where}: name must be a non-empty string without '/'; got {s.name!r}")
    presets = list_presets()
    if not s.presets:
        raise InputError(f"{where}: presets must name at least one preset")
    for p in s.presets:
        if p not in presets:
            raise InputError(f"{where}: unknown preset {p!r} in presets; allowed: {', '.join(presets)}")
    if not s.arms:
        raise InputError(f"{where}: arms must hold at least one arm")
    names = [a.name for a in s.arms]
    if len(set(names)) != len(names):
        raise InputError(f"{where}: arm names must be distinct; got {names}")
    for a in s.arms:
        if not isinstance(a.name, str) or not a.name or "/" in a.name:
            raise InputError(f"{where}: an arm name must be a non-empty string without '/'; got {a.name!r}")
        if a.algo not in list_algorithms():
            raise InputError(f"{where}: arm {a.name!r}: unknown algo {a.algo!r}; allowed: "
                             f"{', '.join(list_algorithms())}")
    if not s.seeds or any(isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in s.seeds) or (
            len(set(s.seeds)) != len(s.seeds)):
        raise InputError(f"{where}: seeds must be distinct non-negative integers, at least one; got "
                         f"{list(s.seeds)}")
    if s.frames is not None and (isinstance(s.frames, bool) or not isinstance(s.frames, int) or s.frames < 1):
        raise InputError(f"{where}: frames must be a positive integer or absent; got {s.frames!r}")
    if s.profile not in PROFILES:
        raise InputError(f"{where}: profile must be one of {', '.join(PROFILES)}; got {s.profile!r}")
    if not isinstance(s.profiles, dict):
        raise InputError(f"{where}: profiles must be a table of preset = profile; got {s.profiles!r}")
    for preset, prof in s.profiles.items():
        if preset not in s.presets:
            raise InputError(f"{where}: profiles names preset {preset!r}, not one of the study's presets; "
                             f"presets: {', '.join(s.presets)}")
        if prof not in PROFILES:
            raise InputError(f"{where}: profiles[{preset!r}] must be one of {', '.join(PROFILES)}; "
                             f"got {prof!r}")
    if s.group not in GROUPING:
        raise InputError(f"{where}: group must be one of {', '.join(GROUPING)}; got {s.group!r}")
    if isinstance(s.threads, bool) or not isinstance(s.threads, int) or s.threads < 1:
        raise InputError(f"{where}: threads must be a positive integer; got {s.threads!r}")
    fields = {f.name for f in dataclasses.fields(TrainConfig)} - set(RESERVED)
    owners = [("overrides", s.overrides)] + [(f"arm {a.name!r} overrides", a.overrides) for a in s.arms]
    for owner, ov in owners:
        if not isinstance(ov, dict):
            raise InputError(f"{where}: {owner} must be a table of TrainConfig fields")
        for k in ov:
            if k not in fields:
                raise InputError(f"{where}: {owner}: unknown or reserved field {k!r}; allowed: "
                                 f"{', '.join(sorted(fields))}")
    for c in s.claims:
        if c.kind not in CLAIM_KINDS:
            raise InputError(f"{where}: claim kind must be one of {', '.join(CLAIM_KINDS)}; got {c.kind!r}")
        for name in (c.arm, *c.against):
            if name not in names:
                raise InputError(f"{where}: claim ({c.kind}) names arm {name!r}; arms: {', '.join(names)}")
        if c.arm in c.against or len(set(c.against)) < len(c.against):
            raise InputError(f"{where}: claim ({c.kind}) on arm {c.arm!r}: against must name other arms, "
                             f"each once; got {list(c.against)}")
        for p in c.presets:
            if p not in s.presets:
                raise InputError(f"{where}: claim ({c.kind}) names preset {p!r}; presets: "
                                 f"{', '.join(s.presets)}")
        if not 0 <= c.margin < 1:
            raise InputError(f"{where}: claim margin must be in [0, 1); got {c.margin!r}")
    # every (preset, arm) must make a valid config (a bad override value is refused here, not in a task)
    from mixture.studies.runner import trial_config

    for p in s.presets:
        for a in s.arms:
            try:
                trial_config(s, p, a, s.seeds[0], Path("."))
            except InputError as err:
                raise InputError(f"{where}: preset {p!r}, arm {a.name!r}: {err}") from None
