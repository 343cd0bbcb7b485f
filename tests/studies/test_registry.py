"""The study registry (every entry, BenchMARL-style) and study files: the paper's arms, and bad fields refused
with their names and the allowed values."""

import dataclasses

import pytest

from mixture.errors import InputError
from mixture.studies import STUDIES, get_study, load_study, select, trial_config
from mixture.studies.runner import identity, trial_profile


@pytest.mark.parametrize("name", list(STUDIES))
def test_every_registered_study_builds_a_config_for_every_run(name, tmp_path):
    study = STUDIES[name]
    for preset in study.presets:
        for arm in study.arms:
            cfg = trial_config(study, preset, arm, study.seeds[0], tmp_path)
            assert (cfg.env, cfg.algo) == (preset, arm.algo)
    assert study.claims, "every paper study judges a claim"


@pytest.mark.parametrize("difficulty,size", [("easy", "5x5"), ("medium", "10x10"), ("hard", "20x20")])
def test_fig6_is_mixture_against_the_four_baselines(difficulty, size):
    s = STUDIES[f"fig6-{difficulty}"]
    assert s.presets == (f"pp-{size}", f"pcp-{size}", f"fc-{size}")
    assert {a.algo for a in s.arms} == {"mixture", "nc-ma-gail", "ma-gail", "marl", "bc-dc"}
    assert all(not a.overrides for a in s.arms)  # the paper's hyper-parameters: mixture train's defaults


def _resolved(study, preset, arm, tmp_path):
    return trial_config(study, preset, study.arm(arm), 0, tmp_path)


def test_ablation_arms_change_exactly_what_the_paper_ablates(tmp_path):
    base = _resolved(STUDIES["fig6-easy"], "fc-5x5", "mixture", tmp_path)
    fig7 = STUDIES["fig7"]
    discs = {_resolved(fig7, "fc-5x5", a.name, tmp_path).discriminator for a in fig7.arms}
    assert discs == {"mixed", "decentralized", "centralized"}
    for a in fig7.arms:
        c = _resolved(fig7, "fc-5x5", a.name, tmp_path)
        assert c.bc == "none"  # lambda_BC = 0
        diff = {k for k, v in identity(c).items() if identity(base)[k] != v}
        assert diff <= {"bc", "discriminator"}, diff
    fig8 = STUDIES["fig8"]
    on, off = (_resolved(fig8, "pp-5x5", a, tmp_path) for a in ("mixture", "mixture-no-mim"))
    assert on.mim_coef == 0.1 and off.mim_coef == 0.0
    assert {k for k in identity(on) if identity(on)[k] != identity(off)[k]} == {"mim_coef"}
    fig9 = STUDIES["fig9"]
    bcs = [_resolved(fig9, "fc-10x10", a.name, tmp_path) for a in fig9.arms]
    assert [(c.bc, c.bc_pretrain_epochs) for c in bcs] == [("online", 0), ("offline", 50), ("none", 0)]


def test_an_arm_name_means_the_same_runs_in_every_study():
    seen = {}
    for s in STUDIES.values():
        for a in s.arms:
            key = (a.algo, tuple(sorted(a.overrides.items())))
            assert seen.setdefault(a.name, key) == key, f"arm {a.name!r} differs between studies"


def test_fast_profile_and_frames_apply_like_mixture_train(tmp_path):
    from mixture.cli import build_parser
    from mixture.cli.train import config_from_args

    s = select(STUDIES["fig6-easy"], profile="fast")
    cfg = _resolved(s, "pcp-5x5", "mixture", tmp_path)
    argv = ["train", "--env", "pcp-5x5", "--algo", "mixture", "--fast", "--threads", "1"]
    args = build_parser().parse_args(argv)
    cli_cfg, _ = config_from_args(args)
    assert identity(cfg) == identity(cli_cfg)
    assert (cfg.num_envs, cfg.frames_per_batch, cfg.ppo_epochs) == (256, 16384, 1)  # the fast profile
    # bc-dc trains offline (BC epochs over the demos): the fast profile, a batching of env frames, keeps out
    assert identity(_resolved(s, "fc-5x5", "bc-dc", tmp_path)) == identity(
        _resolved(STUDIES["fig6-easy"], "fc-5x5", "bc-dc", tmp_path))
    small = select(STUDIES["fig6-easy"], frames=8192)
    assert _resolved(small, "pp-5x5", "mixture", tmp_path).frames == 8192


@pytest.mark.parametrize("study,arm", [("fig6-easy", "marl"), ("fig6-easy", "ma-gail"),
                                       ("fig7", "centralized-no-bc"), ("fig9", "mixture-no-bc"),
                                       ("fig9", "mixture-bc-pretrain")])
def test_fast_study_keeps_the_paper_profile_where_fast_is_not_validated(tmp_path, study, arm):
    # --fast under-trains methods that learn from their reward alone (no online BC): a fast study runs them
    # exactly as the paper-profile study does, and says so
    fast, paper = select(STUDIES[study], profile="fast"), select(STUDIES[study], profile="paper")
    cfg = _resolved(fast, "fc-5x5", arm, tmp_path)
    assert identity(cfg) == identity(_resolved(paper, "fc-5x5", arm, tmp_path))
    assert (cfg.num_envs, cfg.frames_per_batch, cfg.ppo_epochs) == (64, 4096, 3)
    assert trial_profile(fast, "fc-5x5", fast.arm(arm)) == "paper"
    if study != "fig7":  # fig7 has no online-BC arm; elsewhere MixTURE keeps --fast
        assert trial_profile(fast, "fc-5x5", fast.arm("mixture")) == "fast"


def test_train_fast_warns_where_it_is_not_validated(capsys, monkeypatch, tmp_path):
    from mixture.cli import build_parser
    from mixture.cli.train import cmd_train

    class Stop(Exception):
        pass

    def stop(*a, **k):
        raise Stop

    monkeypatch.setattr("mixture.training.trainer.Trainer", stop)
    for bc, warned in (("none", True), ("online", False)):
        args = build_parser().parse_args(["train", "--env", "fc-5x5", "--algo", "mixture", "--bc", bc,
                                          "--fast", "--out", str(tmp_path / bc)])
        with pytest.raises(Stop):
            cmd_train(args)
        err = capsys.readouterr().err
        assert ("--fast is validated only for methods with online BC" in err) is warned, err


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = """
name = "mine"
presets = ["fc-5x5"]
seeds = [0, 1]
profile = "fast"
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


def test_a_study_file_loads(tmp_path):
    s = load_study(_write(tmp_path, GOOD))
    assert (s.name, s.presets, s.seeds, s.profile) == ("mine", ("fc-5x5",), (0, 1), "fast")
    assert s.arm("no-mim").overrides == {"mim_coef": 0.0}
    assert get_study(str(tmp_path / "s.toml")) == s
    json_path = _write(tmp_path, s.to_json(), "s.json")
    assert load_study(json_path) == s


@pytest.mark.parametrize("change,expected", [
    (("seeds = [0, 1]", "seeds = [0, 1]\ncolour = 3"), ["unknown study field colour", "allowed:", "presets"]),
    (('presets = ["fc-5x5"]', 'presets = ["fc-6x6"]'), ["unknown preset 'fc-6x6'", "allowed:", "fc-5x5"]),
    (('algo = "mixture"\n[[arms]]', 'algo = "gail"\n[[arms]]'),
     ["unknown algo 'gail'", "allowed:", "ma-gail"]),
    (("mim_coef = 0.0", "mim = 0.0"), ["unknown or reserved field 'mim'", "allowed:", "mim_coef"]),
    (("mim_coef = 0.0", "seed = 3"), ["unknown or reserved field 'seed'"]),
    (("mim_coef = 0.0", "lr = -1.0"), ["arm 'no-mim'", "lr must be a non-negative number"]),
    (("mim_coef = 0.0", 'bc = "sometimes"'), ["bc must be one of online, offline, none"]),
    (('profile = "fast"', 'profile = "quick"'), ["profile must be one of paper, fast"]),
    (('profile = "fast"', 'profile = "fast"\nprofiles = { "pp-5x5" = "paper" }'),
     ["profiles names preset 'pp-5x5'", "presets: fc-5x5"]),
    (('profile = "fast"', 'profile = "fast"\nprofiles = { "fc-5x5" = "quick" }'),
     ["profiles['fc-5x5'] must be one of paper, fast"]),
    (('kind = "beats-all"', 'kind = "wins"'), ["claim kind must be one of beats-all, competitive"]),
    (('arm = "mixture"\n', 'arm = "ours"\n'), ["names arm 'ours'", "arms: mixture, no-mim"]),
    (("seeds = [0, 1]", "seeds = [0, 0]"), ["seeds must be distinct"]),
    (('name = "no-mim"', 'name = "mixture"'), ["arm names must be distinct"]),
    (('name = "no-mim"', 'label = "x"'), ["arms[1] needs name and algo"]),
    (("seeds = [0, 1]", "seeds = [0, 1"), ["not valid TOML"]),
])
def test_a_bad_study_file_names_the_field_and_the_allowed_values(tmp_path, change, expected):
    old, new = change
    assert old in GOOD
    with pytest.raises(InputError) as err:
        load_study(_write(tmp_path, GOOD.replace(old, new, 1)))
    for part in expected:
        assert part in str(err.value), str(err.value)


def test_unknown_study_and_selection_errors(tmp_path):
    with pytest.raises(InputError, match="unknown study 'fig10'; allowed: fig6-easy"):
        get_study("fig10")
    with pytest.raises(FileNotFoundError):
        get_study(str(tmp_path / "missing.toml"))
    with pytest.raises(InputError, match="has no preset 'pp-10x10'"):
        select(STUDIES["fig7"], presets=["pp-10x10"])
    with pytest.raises(InputError, match="has no arm 'mim'"):
        select(STUDIES["fig8"], arms=["mim"])
    kept = select(STUDIES["fig8"], arms=["mixture-no-mim"])
    assert [a.name for a in kept.arms] == ["mixture-no-mim"] and not kept.claims
    fig8 = STUDIES["fig8"]
    assert dataclasses.replace(kept, arms=fig8.arms, claims=fig8.claims) == fig8
    # fig8's claims name their presets (sample efficiency on fc-5x5; competitive on pp-5x5, pcp-5x5): a
    # selection keeps a claim's selected presets and drops a claim left with none
    fc = select(fig8, presets=["fc-5x5"])
    assert [(c.kind, c.presets) for c in fc.claims] == [("sample-efficiency", ("fc-5x5",))]
    pp = select(fig8, presets=["pp-5x5", "fc-5x5"])
    assert [(c.kind, c.presets) for c in pp.claims] == [("sample-efficiency", ("fc-5x5",)),
                                                        ("competitive", ("pp-5x5",))]


def test_cli_list_and_show(capsys, tmp_path):
    from mixture.cli import main

    assert main(["study", "list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in STUDIES)
    assert main(["study", "show", "fig7", "--seeds", "0", "1", "--out", str(tmp_path)]) == 0
    shown = capsys.readouterr().out
    assert "discriminator=centralized" in shown and "bc=none" in shown
    assert "0 of 18 runs done" in shown and "pp-5x5/decentralized-no-bc seeds 0,1 (new, group)" in shown
    assert main(["study", "show", "fig7", "--arms", "mixed"]) == 2  # a typo: one line on stderr, status 2
    assert "has no arm 'mixed'" in capsys.readouterr().err


def test_the_example_study_file_is_valid():
    from pathlib import Path

    s = load_study(Path(__file__).parents[2] / "examples" / "study.toml")
    assert s.arm("mim-1").overrides == {"mim_coef": 1.0} and len(s.claims) == 2
