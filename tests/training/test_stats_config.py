import json
from pathlib import Path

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
    # values of the wrong kind, from the Python API or a study file (argparse guards the CLI's flags)
    ({"lr": float("inf")}, r"lr must be a non-negative number \(finite, not a bool\); got inf"),
    ({"lr": True}, r"lr must be a non-negative number \(finite, not a bool\); got True"),
    ({"entropy_coef": float("nan")}, "entropy_coef must be a non-negative number"),
    ({"max_grad_norm": float("nan")}, "max_grad_norm must be a positive finite number or None"),
    ({"max_grad_norm": "5"}, "max_grad_norm must be a positive finite number or None; got '5'"),
    ({"frames": True}, "frames must be a positive integer; got True"),
    ({"seed": 1.5}, "seed must be a non-negative integer; got 1.5"),
    ({"seed": "a"}, "seed must be a non-negative integer"),
    ({"greedy_eval": "no"}, "greedy_eval must be true or false; got 'no'"),
    ({"normalize_reward": "false"}, "normalize_reward must be true or false"),
    ({"env_overrides": None}, "env_overrides must be a dict"),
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


def test_plot_aligns_runs_by_frames_parts_env_overrides_and_draws_offline_methods_flat(tmp_path, monkeypatch):
    """Runs pooled as seeds meet at equal frames (not equal row numbers), keep their tails, a run with env
    overrides is another task (its own panel), and BC+DC (no env frames) is a horizontal line."""
    import matplotlib.axes

    from mixture.training.metrics import MetricsLog
    from mixture.training.plot import plot_runs

    def run(name, frames, values, env="fc-5x5", algo="mixture", **over):
        d = tmp_path / name
        d.mkdir()
        (d / "config.json").write_text(json.dumps({"env": env, "algo": algo, "env_overrides": over}))
        log = MetricsLog(d / "metrics.csv")
        for i, (f, v) in enumerate(zip(frames, values)):
            log.write({"iteration": i, "frames": f, "episode_len_mean": v})
        log.close()
        return d

    a = run("a", [0, 100, 200, 300], [80.0, 60.0, 50.0, 40.0])
    b = run("b", [0, 200], [80.0, 30.0])  # another evaluation grid (e.g. --fast), shorter
    c = run("c", [0, 100], [200.0, 150.0], max_steps=200)
    d = run("d", [0, 0, 0], [70.0, 60.0, 55.0], algo="bc-dc")
    lines, hlines = [], []
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, x, y, label=None, **k: lines.append((list(x), list(y), label)))
    real = matplotlib.axes.Axes.axhline
    monkeypatch.setattr(matplotlib.axes.Axes, "axhline",
                        lambda self, y, *args, label=None, **k: (hlines.append((y, label)),
                                                                 real(self, y, *args, label=label, **k))[1])
    plot_runs([a, b, c, d], tmp_path / "p.png")
    by_label = {label: (x, y) for x, y, label in lines}
    x, y = by_label["mixture (2 seeds)"]
    # frame 200: both runs (IQM of 2 = mean of 50 and 30); 100 and 300: run a alone
    assert x == [0, 100, 200, 300] and y == pytest.approx([80.0, 60.0, 40.0, 40.0])
    assert by_label["mixture (1 seed)"] == ([0, 100], [200.0, 150.0])  # the max_steps=200 run, apart
    assert (55.0, "bc-dc (1 seed), final (offline)") in hlines


def test_eval_pools_only_runs_of_one_task_and_method(tmp_path, monkeypatch, capsys):
    """``mixture eval A B C``: one IQM line per (task, algorithm), never one across different tasks."""
    import types

    import mixture.training.evaluation as evaluation
    import mixture.training.trainer as trainer
    from mixture.cli import main
    from mixture.training.config import make_config

    runs = {"a": (make_config("fc-5x5", "mixture"), 38.0), "b": (make_config("fc-5x5", "mixture"), 36.0),
            "c": (make_config("pp-5x5", "marl"), 9.0), "d": (make_config("pp-5x5", "marl"), 11.0)}
    for name in runs:
        (tmp_path / name).mkdir()
    policy = types.SimpleNamespace(make_tensordict_primer=lambda: None)
    monkeypatch.setattr(trainer, "load_run",
                        lambda d, which: (runs[Path(d).name][0], policy, {"iteration": 1, "frames": 1}))
    monkeypatch.setattr(evaluation, "make_policy_env", lambda *a, **k: None)
    results = iter(runs[n][1] for n in runs)
    monkeypatch.setattr(evaluation, "evaluate", lambda *a, **k: {"episode_len_mean": next(results)})
    assert main(["eval", *(str(tmp_path / n) for n in runs)]) == 0
    pooled = [json.loads(line) for line in capsys.readouterr().out.splitlines() if '"runs"' in line]
    assert [(p["env"], p["algo"], p["runs"], p["episode_len_iqm"]) for p in pooled] == [
        ("fc-5x5", "mixture", 2, 37.0), ("pp-5x5", "marl", 2, 10.0)]


def test_metrics_rows_keep_every_scalar_and_read_back(tmp_path):
    """A bool (as 0/1), a numpy scalar and a one-element tensor are written and read back as numbers; a
    non-scalar is refused naming its key; the file gets ordinary permissions (not mkstemp's 0600)."""
    import os

    import torch

    from mixture.training.metrics import MetricsLog, read_metrics

    log = MetricsLog(tmp_path / "m.csv")
    log.write({"iteration": 1, "frames": 4096, "best": True, "loss": np.float32(1.5), "t": torch.tensor(2.0),
               "n": np.int64(3), "missing": None})
    with pytest.raises(TypeError, match="'note' = 'x' is not a scalar"):
        log.write({"iteration": 2, "note": "x"})
    assert read_metrics(tmp_path / "m.csv") == [{"iteration": 1, "frames": 4096, "best": 1.0, "loss": 1.5,
                                                  "t": 2.0, "n": 3.0}]
    umask = os.umask(0o022)
    os.umask(umask)
    assert (tmp_path / "m.csv").stat().st_mode & 0o777 == 0o666 & ~umask


def test_mim_needs_a_channel():
    """MixTURE without a channel has no messages to reconstruct: its MIM coefficient defaults to 0, and
    asking for one is refused (the run's config said MIM 0.1 while no MIM term ran)."""
    from mixture.errors import InputError
    from mixture.training.config import make_config

    assert make_config("pp-5x5", "mixture", comm="none").mim_coef == 0.0
    assert make_config("pp-5x5", "mixture").mim_coef == 0.1
    with pytest.raises(InputError, match=r"mim_coef \(0.1\) > 0 .* needs comm attention or concat"):
        make_config("pp-5x5", "ma-gail", mim_coef=0.1)


def test_backend_steps_are_frames_or_an_offline_methods_iterations(tmp_path):
    """tensorboard / wandb points are at the row's env frames; an offline method (bc-dc) has 0 frames in
    every row, so its points go at the iteration (they all landed at step 0)."""
    from mixture.training.metrics import MetricsLog

    logged = []

    class Backend:
        def log_scalar(self, k, v, step):
            logged.append((k, step))

    log = MetricsLog(tmp_path / "m.csv")
    log._backend = Backend()
    log.write({"iteration": 3, "frames": 0, "loss_bc": 1.0})
    log.write({"iteration": 4, "frames": 4096, "loss_bc": 0.5})
    assert ("loss_bc", 3) in logged and ("loss_bc", 4096) in logged


def test_plot_and_eval_refuse_a_run_given_twice_and_plot_checks_its_out_first(tmp_path, capsys):
    """``runs/x runs/x/`` would count one run as two seeds (a falsely tight CI); an ``--out`` matplotlib
    cannot write is refused before any work (it crashed after it, and ``--out name`` wrote name.png)."""
    from mixture.cli import main
    from mixture.training.plot import plot_runs

    a = _fake_run(tmp_path / "a", "fc-20x20", "mixture", [80.0, 60.0, 50.0])
    with pytest.raises(InputError, match="is given twice"):
        plot_runs([a, tmp_path / "a" / "."], tmp_path / "p.png")
    assert main(["eval", str(a), f"{a}/", "--episodes", "2"]) == 2
    assert "is given twice" in capsys.readouterr().err
    for bad in ("p.txt", "curves"):
        assert main(["plot", str(a), "--out", str(tmp_path / bad)]) == 2
        assert "needs an image extension, e.g. curve.png; allowed: " in capsys.readouterr().err
        assert not (tmp_path / bad).exists() and not (tmp_path / f"{bad}.png").exists()
    assert main(["train", "--env", "pp-5x5", "--iterations", "1", "--out", str(tmp_path / "r"),
                 "--plot", str(tmp_path / "c.txt"), "--no-progress"]) == 2
    assert "--plot: " in capsys.readouterr().err and not (tmp_path / "r").exists()  # nothing trained


@pytest.mark.parametrize("backend, install", [("tensorboard", "pip install tensorboard"),
                                              ("wandb", "pip install 'mixture\\[wandb\\]'")])
def test_a_logger_whose_package_is_missing_is_refused_before_training(tmp_path, monkeypatch, capsys, backend,
                                                                     install):
    """TorchRL imports the backend at the first logged row: a missing package crashed after the demos and the
    first iteration, with a traceback."""
    import importlib.util

    from mixture.cli import main
    from mixture.training.metrics import MetricsLog

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == backend else real(name, *a))
    with pytest.raises(InputError, match=rf"logger '{backend}' needs the '{backend}' package: {install}"):
        MetricsLog(tmp_path / "m.csv", backend=backend)
    assert main(["train", "--env", "pp-5x5", "--iterations", "1", "--out", str(tmp_path / "r"),
                 "--logger", backend, "--no-progress"]) == 2
    assert f"logger '{backend}' needs" in capsys.readouterr().err
    assert not (tmp_path / "r" / "metrics.csv").exists()
