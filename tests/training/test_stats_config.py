import json

import numpy as np
import pytest
from scipy.stats import trim_mean

from mixture.algorithms import list_algorithms
from mixture.errors import InputError
from mixture.training.checkpoint import atomic_save, load_checkpoint
from mixture.training.config import TrainConfig, make_config
from mixture.training.stats import bootstrap_iqm, iqm


def test_iqm_matches_scipy_trim_mean():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4, 7, 10, 33):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25))
    assert iqm([1, 2, 3, 100]) == pytest.approx(2.5)


def test_bootstrap_band_collapses_for_one_trial_and_brackets_the_iqm():
    run = np.array([[5.0, 4.0, 3.0]])
    lo, mid, hi = bootstrap_iqm(run)
    assert np.allclose(lo, run[0]) and np.allclose(mid, run[0]) and np.allclose(hi, run[0])
    rng = np.random.default_rng(1)
    runs = rng.normal(10, 2, size=(8, 5))
    lo, mid, hi = bootstrap_iqm(runs)
    assert (lo <= mid).all() and (mid <= hi).all() and (hi - lo > 0).all()
    with_nan = runs.copy()
    with_nan[0, 2] = np.nan
    lo2, mid2, hi2 = bootstrap_iqm(with_nan)
    assert np.isfinite(mid2).all()


def test_per_difficulty_defaults():
    easy = make_config("fc-5x5", "mixture")
    assert (easy.width, easy.segments_per_minibatch, easy.mim_coef, easy.iterations) == (64, 8, 0.1, 500)
    assert easy.discriminator == "mixed" and easy.comm == "attention" and easy.bc == "online"
    med = make_config("pcp-10x10", "mixture")
    assert (med.width, med.segments_per_minibatch, med.mim_coef, med.iterations) == (256, 32, 0.01, 200)
    assert med.lr == pytest.approx(10**-3.5) and med.bc_coef == pytest.approx(10**-0.5)
    nc = make_config("pp-5x5", "nc-ma-gail")
    assert nc.discriminator == "decentralized" and nc.comm == "none" and nc.bc == "none"
    assert nc.lr == pytest.approx(1e-4) and nc.mim_coef == 0.0
    assert make_config("pp-10x10", "nc-ma-gail").bc == "online"
    assert make_config("fc-human-easy", "mixture").weight_decay == 1e-5
    assert make_config("fc-5x5", "mixture").discriminator_lr == 1e-3


@pytest.mark.parametrize("algo", list_algorithms())
def test_every_algorithm_has_a_config_on_every_difficulty(algo):
    for env in ("pp-5x5", "pcp-10x10", "fc-20x20", "fc-human-moderate"):
        cfg = make_config(env, algo)
        assert TrainConfig.from_json(cfg.to_json()) == cfg


@pytest.mark.parametrize("kw, match", [
    ({"algo": "ppo"}, "unknown algorithm 'ppo'; allowed: mixture"),
    ({"env": "fc-7x7"}, "unknown preset 'fc-7x7'"),
    ({"comm": "radio"}, "comm must be one of attention, concat, none"),
    ({"discriminator": "global"}, "discriminator must be one of mixed"),
    ({"lr": -1.0}, "lr must be a non-negative number"),
    ({"num_envs": 0}, "num_envs must be a positive integer"),
    ({"num_envs": 60}, "frames_per_batch .* multiple of num_envs"),
    ({"bogus": 1}, "unknown config field 'bogus'"),
    ({"env_overrides": {"n_fire": 2}}, "unknown override 'n_fire'"),
    ({"bc_segment_len": 0}, "bc_segment_len must be a positive integer or None"),
])
def test_config_errors_name_the_field(kw, match):
    args = {"env": "fc-5x5", "algo": "mixture"} | kw
    with pytest.raises(ValueError, match=match):
        make_config(args.pop("env"), args.pop("algo"), **args)


def test_atomic_save_keeps_the_old_file_when_the_write_fails(tmp_path):
    path = tmp_path / "ck.pt"
    atomic_save({"a": 1}, path)

    class Boom:
        def __reduce__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        atomic_save({"a": Boom()}, path)
    assert load_checkpoint(path) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["ck.pt"]


def _fake_run(d, env, algo, values):
    """A run directory with ``config.json`` and an evaluation every 100 frames of ``values``."""
    from mixture.training.metrics import MetricsLog

    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"env": env, "algo": algo}))
    log = MetricsLog(d / "metrics.csv")
    for i, v in enumerate(values):
        log.write({"iteration": i, "frames": 100 * i, "episode_len_mean": v})
        log.write({"iteration": i, "frames": 100 * i + 50, "loss_bc": 1.0})  # a row without evaluation
    log.close()
    return d


def test_plot_pools_runs_by_env_and_label(tmp_path):
    """``mixture plot [LABEL=]DIR ...``: runs of one env and algorithm share a line unless labels part them;
    each line carries the runs' own evaluations."""
    from mixture.cli import main
    from mixture.cli.train import labelled_run_dirs
    from mixture.training.plot import _curves

    a = _fake_run(tmp_path / "a", "fc-20x20", "mixture", [80.0, 60.0, 50.0])
    b = _fake_run(tmp_path / "b", "fc-20x20", "mixture", [80.0, 70.0, 75.0])
    c = _fake_run(tmp_path / "c", "pp-5x5", "bc-dc", [20.0, 10.0])
    pooled = _curves([a, b, c])
    assert sorted(pooled) == [("fc-20x20", "mixture"), ("pp-5x5", "bc-dc")]
    assert [v for _, v in pooled[("fc-20x20", "mixture")]] == [[80.0, 60.0, 50.0], [80.0, 70.0, 75.0]]
    assert pooled[("pp-5x5", "bc-dc")][0][0] == [0, 100]

    dirs, labels = labelled_run_dirs([f"200k demos={a}", f"10k={b}", str(c)])
    assert dirs == [a, b, c] and labels == ["200k demos", "10k", None]
    parted = _curves(dirs, labels)
    assert sorted(parted) == [("fc-20x20", "10k"), ("fc-20x20", "200k demos"), ("pp-5x5", "bc-dc")]
    assert [v for _, v in parted[("fc-20x20", "200k demos")]] == [[80.0, 60.0, 50.0]]

    odd = tmp_path / "x=y"  # an existing path holding "=" is a directory, not a label
    _fake_run(odd, "pp-5x5", "mixture", [30.0])
    assert labelled_run_dirs([str(odd)]) == ([odd], [None])
    with pytest.raises(InputError, match="empty label"):
        labelled_run_dirs([f"={a}"])
    assert main(["plot", f"200k={a}", f"10k={b}", "--out", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 0
