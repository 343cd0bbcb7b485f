"""``mixture study report`` on synthetic run directories whose IQMs, CIs and verdicts are worked out by hand;
the statistics against an exact bootstrap; what ``plan`` runs, skips and resumes."""

import csv
import dataclasses
import itertools
import json

import numpy as np
import pytest

from mixture.errors import InputError
from mixture.studies import Arm, Claim, Study, plan, select, trial_config
from mixture.studies.report import report
from mixture.training.checkpoint import atomic_save
from mixture.training.stats import bootstrap_iqm, iqm_ci, iqm_diff_ci, welch_p

FRAMES = [0, 1000, 2000, 3000]


def _study(claims=(), presets=("fc-5x5",)):
    arms = (Arm("ours", "mixture"), Arm("base", "nc-ma-gail"), Arm("twin", "mixture", {"mim_coef": 0.0}))
    return Study("synthetic", presets, arms, seeds=(0, 1, 2), claims=claims,
                 overrides={"iterations": 3, "frames_per_batch": 1024, "num_envs": 64})


def fake_run(out, study, preset, arm, seed, curve, success=0.9, iterations=None):
    """A finished run directory as the trainer writes it: config.json, metrics.csv, summary.json."""
    d = out / preset / arm / f"seed_{seed}"
    d.mkdir(parents=True)
    cfg = trial_config(study, preset, study.arm(arm), seed, d)
    (d / "config.json").write_text(cfg.to_json())
    with open(d / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "frames", "episode_len_mean", "loss_objective"])
        for i, (fr, v) in enumerate(zip(FRAMES, curve)):
            w.writerow([i, fr, v, 0.1])
    summary = {"env": preset, "algo": cfg.algo, "seed": seed, "iterations": iterations or cfg.iterations,
               "frames": FRAMES[-1], "episode_len_mean": curve[-1], "success_rate": success,
               "train_time_s": 60.0}
    (d / "summary.json").write_text(json.dumps(summary))
    return d


def test_iqm_ci_of_three_seeds_is_their_mean_within_min_and_max():
    # n = 3: the IQM trims nothing (the mean); each value resampled 3 times has probability 1/27 > 2.5 %, so
    # the 95 % percentile interval runs from the smallest to the largest value.
    assert iqm_ci([10.0, 20.0, 40.0]) == pytest.approx((70 / 3, 10.0, 40.0))
    d, lo, hi = iqm_diff_ci([20.0, 21.0, 22.0], [10.0, 11.0, 12.0])
    assert d == pytest.approx(10.0) and 8.0 <= lo < 10.0 < hi <= 12.0
    assert iqm_ci([5.0]) == (5.0, 5.0, 5.0)


def test_iqm_diff_ci_with_one_value_on_a_side_shifts_the_other_sides_interval():
    # One value resamples to itself; the other side's 95 % interval is [10, 40] (above), so d = 20 - 70/3 has
    # the interval [20 - 40, 20 - 10], and with the sides swapped [10 - 5, 40 - 5].
    assert iqm_diff_ci([20.0], [10.0, 20.0, 40.0]) == pytest.approx((20 - 70 / 3, -20.0, 10.0))
    assert iqm_diff_ci([10.0, 20.0, 40.0], [5.0, 5.0]) == pytest.approx((70 / 3 - 5, 5.0, 35.0))


def test_bootstrap_matches_the_exact_bootstrap_distribution():
    # n = 4: all 4^4 resamples are equally likely; their IQMs' quantiles are the exact percentile interval.
    x = np.array([1.0, 2.0, 4.0, 8.0])
    exact = [np.sort(np.asarray(r))[1:3].mean() for r in itertools.product(x, repeat=4)]
    want_lo, want_hi = np.quantile(exact, [0.025, 0.975])
    point, lo, hi = iqm_ci(x, n_boot=20000)
    assert point == pytest.approx(3.0)  # trim one from each end: (2 + 4) / 2
    assert lo == pytest.approx(want_lo, abs=0.26) and hi == pytest.approx(want_hi, abs=0.26)
    # curves of 2 trials, [2, time]: a resample is (a, a), (a, b), (b, a) or (b, b), each with probability
    # 1/4, so at each time the IQM (the mean of 2) is the midpoint and the 95 % band runs from one trial to
    # the other.
    lo_c, mid_c, hi_c = bootstrap_iqm(np.stack([x, x + 1.0]), n_boot=20000)
    assert mid_c == pytest.approx(x + 0.5) and lo_c == pytest.approx(x) and hi_c == pytest.approx(x + 1.0)


def test_welch_p_by_hand_and_two_seeds_barely_apart_are_not_a_verdict(tmp_path):
    # a = [3, 5], b = [0, 0, 0]: mean difference 4, se = sqrt(2 / 2) = 1 (b has no spread), t = 4 on
    # 1 degree of freedom (Welch-Satterthwaite: all of the variance is a's): p = 1/2 - atan(4)/pi.
    import math

    above, below = welch_p([3.0, 5.0], [0.0, 0.0, 0.0])
    assert above == pytest.approx(0.5 - math.atan(4.0) / math.pi) and below == pytest.approx(1 - above)
    assert welch_p([3.0, 5.0], [0.0, 0.0, 0.0], bound=4.0) == pytest.approx((0.5, 0.5))
    assert welch_p([2.0, 2.0], [1.0, 1.0]) == (0.0, 1.0) and math.isnan(welch_p([1.0], [0.0, 2.0])[0])
    # Two seeds an arm, completely separated by a hair: the percentile bootstrap's 95 % CI of d is
    # [min(a) - max(b), max(a) - min(b)] = [0.01, 0.03], off 0; Welch (se = sqrt(2 x 0.00005 / 2),
    # t = 2 sqrt(2) on 2 dof, p = 1/2 - t / (2 sqrt(t^2 + 2)) = 1/2 - 1/sqrt(5) = 0.053): inconclusive.
    claims = (Claim("beats-all", "ours", ("base",), text="ours beats base"),)
    study = _study(claims)
    for seed, (o, b) in enumerate([(10.0, 10.02), (10.01, 10.03)]):
        fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40.0, o])
        fake_run(tmp_path, study, "fc-5x5", "base", seed, [40.0, b])
    (claim,) = report(tmp_path, tmp_path / "rep", [study])["claims"]
    assert claim["verdict"] == "inconclusive", claim["details"]
    assert "[+0.01, +0.03]" in claim["details"][0] and "Welch p 0.053" in claim["details"][0]


def test_sample_efficiency_reads_arms_on_the_grid_they_share(tmp_path):
    """An arm evaluated every 3 iterations (a --fast arm) beside one evaluated every iteration, both learning
    the same way: compared on the coarse grid they tie, where each arm's own grid would make the first
    one slower by 2,000 frames."""
    claims = (Claim("sample-efficiency", "ours", ("base",), text="ours faster"),)
    study = _study(claims)
    curve = [40.0, 12.0, 11.0, 11.0]  # at FRAMES = 0, 1000, 2000, 3000
    for seed in range(3):
        fake_run(tmp_path, study, "fc-5x5", "base", seed, curve)
        d = fake_run(tmp_path, study, "fc-5x5", "ours", seed, curve)
        rows = (d / "metrics.csv").read_text().splitlines()
        (d / "metrics.csv").write_text("\n".join([rows[0], rows[1], rows[4]]) + "\n")  # 0 and 3000 frames
    (claim,) = report(tmp_path, tmp_path / "rep", [study])["claims"]
    # level 1.1 x 11 = 12.1: base reaches it at 1000 on its own grid, at 3000 on the shared one, as ours
    assert claim["verdict"] == "inconclusive", claim["details"]
    assert "3,000 vs 3,000" in claim["details"][0] and "on the 2 evaluations" in claim["details"][0]


def test_report_tables_and_verdicts(tmp_path):
    claims = (Claim("beats-all", "ours", ("base",), text="ours beats base"),
              Claim("beats-all", "base", ("ours",), text="base beats ours"),
              Claim("beats-all", "ours", ("twin",), text="ours beats twin"),
              Claim("competitive", "twin", ("ours",), margin=0.1, text="twin competitive"),
              Claim("sample-efficiency", "ours", ("twin",), text="ours faster"))
    study = _study(claims)
    for seed, (o, b, t) in enumerate([(10.0, 20.0, 10.5), (11.0, 21.0, 10.6), (12.0, 22.0, 10.7)]):
        fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40.0, 15.0, o, o])  # reaches 1.1 x 11.0 at 2000
        fake_run(tmp_path, study, "fc-5x5", "base", seed, [40.0, 30.0, 25.0, b])
        fake_run(tmp_path, study, "fc-5x5", "twin", seed, [40.0, 35.0, 30.0, t])  # reaches it only at 3000
    res = report(tmp_path, tmp_path / "rep", [study])
    table = res["tables"]["synthetic"]
    assert table[("fc-5x5", "ours")] == pytest.approx((11.0, 10.0, 12.0, 3))
    assert table[("fc-5x5", "base")] == pytest.approx((21.0, 20.0, 22.0, 3))
    verdicts = {c["claim"]: c["verdict"] for c in res["claims"]}
    assert verdicts == {"ours beats base": "holds", "base beats ours": "fails",
                        # twin - ours = 10.6 - 11.0, its CI inside [10.5 - 12, 10.7 - 10] = [-1.5, 0.7]:
                        # it contains 0
                        "ours beats twin": "inconclusive",
                        # 1.1 x ours - twin >= 11.0 - 10.7 = +0.3 on every resample: the bootstrap alone
                        # would say holds; Welch's t on 1.1 x ours = [11, 12.1, 13.2] against twin is
                        # 1.5 / sqrt(1.21/3 + 0.01/3) = 2.35: p > 0.025, not shown with 3 seeds
                        "twin competitive": "inconclusive",
                        # every seed: 2000 vs 3000 frames to reach 1.1 x ours' final 11.0 = 12.1
                        "ours faster": "holds"}
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "11.00 [10.00, 12.00]" in md and "**fails**" in md
    assert "neither learned" not in md
    assert (tmp_path / "rep" / "synthetic.png").stat().st_size > 10_000
    rows = list(csv.DictReader(open(tmp_path / "rep" / "runs.csv")))
    assert len(rows) == 9 and {r["arm"] for r in rows} == {"ours", "base", "twin"}


def test_report_counts_only_finished_runs_and_says_what_is_missing(tmp_path):
    study = _study((Claim("beats-all", "ours", ("base",)),))
    for seed in range(3):
        fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40.0, 20.0, 12.0, 10.0 + seed])
    fake_run(tmp_path, study, "fc-5x5", "base", 0, [40, 30, 25, 20.0])
    fake_run(tmp_path, study, "fc-5x5", "base", 1, [40, 30, 25, 99.0], iterations=1)  # interrupted
    res = report(tmp_path, tmp_path / "rep", [study], plots=False)
    assert res["tables"]["synthetic"][("fc-5x5", "base")] == pytest.approx((20.0, 20.0, 20.0, 1))
    assert res["claims"][0]["verdict"] == "incomplete"
    assert "20.00 [20.00, 20.00] (1/3 seeds)" in (tmp_path / "rep" / "report.md").read_text()


def test_report_leaves_out_a_run_of_another_configuration_and_says_why(tmp_path):
    """Two recorded studies may want the same preset/arm directory at different profiles: the report
    counts a run only for the study whose configuration it is, names the others, and still reports."""
    study = _study()
    d = fake_run(tmp_path, study, "fc-5x5", "ours", 0, [40, 30, 20, 10.0])
    fake_run(tmp_path, study, "fc-5x5", "ours", 1, [40, 30, 20, 14.0])
    cfg = json.loads((d / "config.json").read_text())
    cfg["lr"] = 0.5
    (d / "config.json").write_text(json.dumps(cfg))
    res = report(tmp_path, tmp_path / "rep", [study], plots=False)
    assert res["tables"]["synthetic"][("fc-5x5", "ours")] == pytest.approx((14.0, 14.0, 14.0, 1))
    (why,) = res["left_out"]["synthetic"]
    assert why.startswith("fc-5x5/ours seed 0: ") and "another configuration: lr 0.5 (wanted 0.001)" in why
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "Left out of synthetic" in text and "lr 0.5 (wanted 0.001)" in text
    with pytest.raises(InputError, match="another configuration"):
        plan(study, tmp_path)
    with pytest.raises(InputError, match="holds no study"):
        report(tmp_path / "empty", None)


def test_a_run_finished_at_a_shorter_budget_is_left_out_with_the_reason(tmp_path):
    """A finished run whose budget ends before the study's is not counted, and the report says why (not a
    silent skip: an unfinished run of the same configuration is skipped without a word)."""
    study = _study()
    short = dataclasses.replace(study, overrides={**study.overrides, "iterations": 2})
    fake_run(tmp_path, short, "fc-5x5", "ours", 0, [40, 30, 20, 10.0], iterations=2)
    fake_run(tmp_path, study, "fc-5x5", "ours", 1, [40, 30, 20, 14.0], iterations=1)  # interrupted
    fake_run(tmp_path, study, "fc-5x5", "ours", 2, [40, 30, 20, 12.0])
    res = report(tmp_path, tmp_path / "rep", [study], plots=False)
    assert res["tables"]["synthetic"][("fc-5x5", "ours")] == pytest.approx((12.0, 12.0, 12.0, 1))
    (why,) = res["left_out"]["synthetic"]
    assert why.startswith("fc-5x5/ours seed 0: ") and "iterations 2 (wanted 3)" in why


def test_a_study_directory_holds_one_budget(tmp_path):
    """Recording a study on a second preset at another --frames is refused (naming both budgets) before
    anything is written: the report judges every preset's runs by the record's one budget."""
    from mixture.studies import get_study
    from mixture.studies.runner import record_study

    fig8 = get_study("fig8")
    path = record_study(select(fig8, presets=["pp-5x5"], frames=327680), tmp_path)
    before = path.read_text()
    with pytest.raises(InputError, match=r"on pp-5x5 at --frames 327,680; this run asks for the difficulty"):
        record_study(select(fig8, presets=["fc-5x5"]), tmp_path)
    with pytest.raises(InputError, match=r"--frames 327680` here"):
        record_study(select(fig8, presets=["fc-5x5"], frames=40960), tmp_path)
    assert path.read_text() == before
    record_study(select(fig8, presets=["fc-5x5"], frames=327680), tmp_path)  # the same budget: recorded
    assert json.loads(path.read_text())["presets"] == ["pp-5x5", "fc-5x5"]
    record_study(select(fig8, presets=["pp-5x5", "fc-5x5"], frames=40960), tmp_path)  # the plan's to judge
    assert json.loads(path.read_text())["frames"] == 40960


def test_a_preset_with_runs_holds_one_profile(tmp_path):
    """Adding seeds to a preset at another --profile than its finished seeds ran at is refused before the
    record flips (the report would then leave the earlier seeds out, and archiving them would fail)."""
    from mixture.studies.runner import record_study

    study = _study(presets=("fc-5x5",))
    paper = select(study, profile="paper")
    path = record_study(paper, tmp_path)
    fast_seed_2 = select(study, seeds=[2], profile="fast")
    record_study(fast_seed_2, tmp_path)  # no runs there yet: switching the profile is allowed
    record_study(paper, tmp_path)
    fake_run(tmp_path, paper, "fc-5x5", "ours", 0, [40, 30, 20, 10.0])
    before = path.read_text()
    with pytest.raises(InputError, match=r"on fc-5x5 at the paper profile, and .* holds runs of it "
                                         r"\(fc-5x5/ours/seed_0\); this run asks for the fast profile .*"
                                         r"`--presets fc-5x5 --profile paper`"):
        record_study(fast_seed_2, tmp_path)
    assert path.read_text() == before
    record_study(select(study, seeds=[2], profile="paper"), tmp_path)  # the same profile: recorded


def test_a_study_run_at_two_profiles_on_two_presets_is_recorded_and_reported_as_both(tmp_path):
    """fig9 at ``fast`` on the 5x5 presets and at ``paper`` on fc-10x10 (where fig6-medium's paper run of
    the same arm lives): the record keeps each preset's profile, and the report counts both presets' runs."""
    from mixture.studies.runner import record_study

    study = _study(presets=("fc-5x5", "pp-5x5"))
    fast_fc = select(study, presets=["fc-5x5"], profile="fast")
    paper_pp = select(study, presets=["pp-5x5"], profile="paper")
    assert trial_config(fast_fc, "fc-5x5", study.arm("ours"), 0, tmp_path) != trial_config(
        select(study, presets=["fc-5x5"], profile="paper"), "fc-5x5", study.arm("ours"), 0, tmp_path)
    for seed in range(2):
        fake_run(tmp_path, fast_fc, "fc-5x5", "ours", seed, [40, 30, 20, 10.0 + seed])
        fake_run(tmp_path, paper_pp, "pp-5x5", "ours", seed, [40, 30, 20, 20.0 + seed])
    record_study(fast_fc, tmp_path)
    record_study(paper_pp, tmp_path)
    data = json.loads((tmp_path / "studies" / "synthetic.json").read_text())
    assert (data["presets"], data["profile"], data["profiles"]) == (["fc-5x5", "pp-5x5"], "fast",
                                                                    {"pp-5x5": "paper"})
    res = report(tmp_path, tmp_path / "rep", plots=False)
    table = res["tables"]["synthetic"]
    assert table[("fc-5x5", "ours")][3] == 2 and table[("pp-5x5", "ours")][3] == 2
    assert table[("fc-5x5", "ours")][0] == pytest.approx(10.5) and table[("pp-5x5", "ours")][0] == 20.5
    assert not res["left_out"].get("synthetic")
    assert "profile `fast` on fc-5x5, `paper` on pp-5x5" in (tmp_path / "rep" / "report.md").read_text()
    # planning both presets at fast refuses pp-5x5's directory, and says which profile its run is
    with pytest.raises(InputError, match="run at the paper profile: run pp-5x5 with `--presets pp-5x5 "
                                         "--profile paper`"):
        plan(select(study, profile="fast"), tmp_path)
    with pytest.raises(InputError) as err:  # a run of another configuration altogether: no such hint
        plan(select(dataclasses.replace(study, overrides={**study.overrides, "lr": 0.5}), presets=["pp-5x5"],
                    profile="paper"), tmp_path)
    assert "another configuration" in str(err.value) and "profile" not in str(err.value)
    # recording both presets at fast is refused: pp-5x5's paper runs would be left out of the report
    with pytest.raises(InputError, match="on pp-5x5 at the paper profile"):
        record_study(select(study, profile="fast"), tmp_path)
    data = json.loads((tmp_path / "studies" / "synthetic.json").read_text())
    assert (data["profile"], data["profiles"]) == ("fast", {"pp-5x5": "paper"})


def test_plan_skips_done_runs_resumes_interrupted_ones_and_groups_fresh_seeds(tmp_path):
    study = _study()
    fake_run(tmp_path, study, "fc-5x5", "ours", 0, [40, 30, 20, 10.0])  # done
    ours = tmp_path / "fc-5x5" / "ours"
    atomic_save({"seeds": [1, 2]}, ours / "checkpoints" / "group.pt")  # an interrupted group of seeds 1 and 2
    solo = tmp_path / "fc-5x5" / "base" / "seed_2" / "checkpoints"
    atomic_save({}, solo / "last.pt")  # an interrupted solo run of seed 2
    p = plan(study, tmp_path)
    assert p.done == [("fc-5x5", "ours", 0)] and p.runs_total == 9
    tasks = {(t.arm, tuple(t.seeds)): (t.group, t.resume, t.out) for t in p.trials}
    assert tasks == {
        ("ours", (1, 2)): (True, True, ours),
        ("base", (0, 1)): (True, False, tmp_path / "fc-5x5" / "base"),  # width 64: grouped
        ("base", (2,)): (False, True, solo.parent),
        ("twin", (0, 1, 2)): (True, False, tmp_path / "fc-5x5" / "twin"),
    }
    never = plan(Study(**{**study.__dict__, "group": "never"}), tmp_path)
    assert all(len(t.seeds) == 1 or t.resume for t in never.trials)


def test_plan_keeps_an_interrupted_groups_checkpoint_and_restarts_orphaned_members(tmp_path):
    """A new group never writes over an unselected interrupted group's group.pt (its seeds train alone
    meanwhile), and a group member's last.pt without its group.pt is not resumed as a solo run (the
    trainer refuses that): the seed starts again."""
    study = _study()
    ours = tmp_path / "fc-5x5" / "ours"
    atomic_save({"seeds": [0, 1]}, ours / "checkpoints" / "group.pt")  # seeds 0 and 1, interrupted
    p = plan(select(study, seeds=[2, 3]), tmp_path)
    tasks = {(t.arm, tuple(t.seeds)): (t.group, t.resume) for t in p.trials}
    assert tasks[("ours", (2,))] == (False, False) and tasks[("ours", (3,))] == (False, False)
    assert tasks[("base", (2, 3))] == (True, False)  # no group there: the fresh seeds group as usual
    # the interrupted group itself, once selected, resumes as it was started
    assert {(tuple(t.seeds), t.resume) for t in plan(study, tmp_path).trials if t.arm == "ours"} == {
        ((0, 1), True), ((2,), False)}

    member = {"group": {"dir": str(tmp_path / "fc-5x5" / "base"), "seeds": [0, 1]}}
    atomic_save(member, tmp_path / "fc-5x5" / "base" / "seed_1" / "checkpoints" / "last.pt")  # no group.pt
    atomic_save({}, tmp_path / "fc-5x5" / "base" / "seed_2" / "checkpoints" / "last.pt")  # a solo run's
    tasks = {(t.arm, tuple(t.seeds)): (t.group, t.resume) for t in plan(study, tmp_path).trials}
    assert tasks[("base", (0, 1))] == (True, False) and tasks[("base", (2,))] == (False, True)


def test_a_task_is_estimated_from_the_wall_time_of_a_finished_run_of_its_arm(tmp_path):
    from mixture.studies.runner import task_hours

    study = _study()
    d = fake_run(tmp_path, study, "fc-5x5", "ours", 0, [40, 30, 20, 10.0])
    (d / "train.json").write_text(json.dumps({"seeds": [0], "wall_s": 1800.0}))  # a solo task: 0.5 h
    p = plan(study, tmp_path)
    hours = {(t.arm, tuple(t.seeds)): task_hours(p, t) for t in p.trials}
    assert hours[("ours", (1, 2))] == pytest.approx(1.0)  # two seeds' worth
    assert hours[("base", (0, 1, 2))] is None  # no finished run of that arm to go by
    # the same from a study run on another preset of the same difficulty (here: one preset at a time)
    other = _study(presets=("fc-5x5", "pp-5x5"))
    p = plan(select(other, presets=["pp-5x5"]), tmp_path)
    hours = {(t.arm, tuple(t.seeds)): task_hours(p, t) for t in p.trials}
    assert hours[("ours", (0, 1, 2))] == pytest.approx(1.5) and hours[("base", (0, 1, 2))] is None


def test_a_comparison_of_two_arms_that_never_learned_says_so(tmp_path):
    study = _study((Claim("competitive", "ours", ("base",)),))
    for seed in range(3):
        fake_run(tmp_path, study, "fc-5x5", "ours", seed, [80.0, 79.0, 78.0, 78.0 + seed / 2])
        fake_run(tmp_path, study, "fc-5x5", "base", seed, [80.0, 79.5, 79.0, 79.0 - seed / 2])
    res = report(tmp_path, tmp_path / "rep", [study], plots=False)
    assert res["claims"][0]["verdict"] == "holds"  # within 10 %, as the definition says ...
    # ... vacuously, and the details say so
    assert "neither learned: both within 5% of the 80-step cap" in res["claims"][0]["details"][0]


def test_sample_efficiency_does_not_compare_an_offline_method(tmp_path):
    arms = (Arm("ours", "mixture"), Arm("bcdc", "bc-dc"))
    study = Study("synthetic", ("fc-5x5",), arms, seeds=(0, 1), overrides={"iterations": 3},
                  claims=(Claim("sample-efficiency", "ours", ("bcdc",)),
                          Claim("beats-all", "ours", ("bcdc",))))
    for seed in range(2):
        fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40.0, 20.0, 12.0, 10.0])
        fake_run(tmp_path, study, "fc-5x5", "bcdc", seed, [40.0, 20.0, 15.0, 14.0 + seed / 10])
    res = report(tmp_path, tmp_path / "rep", [study])
    by_kind = {c["kind"]: c for c in res["claims"]}
    assert by_kind["sample-efficiency"]["verdict"] == "not applicable"
    assert "offline method" in by_kind["sample-efficiency"]["details"][0]
    # 10.0 vs 14.05: final values compare as usual (Welch: t = 4.05 / 0.05 on 1 dof, p = 0.004)
    assert by_kind["beats-all"]["verdict"] == "holds"


def test_sample_efficiency_is_judged_without_waiting_for_an_offline_arm(tmp_path):
    """The offline arm is never compared on frames, so its missing runs leave the verdict to the others."""
    arms = (Arm("ours", "mixture"), Arm("base", "nc-ma-gail"), Arm("bcdc", "bc-dc"))
    study = Study("synthetic", ("fc-5x5",), arms, seeds=(0, 1), overrides={"iterations": 3},
                  claims=(Claim("sample-efficiency", "ours", ("base", "bcdc")),))
    for seed in range(2):
        fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40.0, 10.5, 10.0, 10.0])
        fake_run(tmp_path, study, "fc-5x5", "base", seed, [80.0, 79.0, 78.0, 78.0])
    res = report(tmp_path, tmp_path / "rep", [study], plots=False)
    claim = res["claims"][0]
    # ours reaches 11.0 (1.1 x its final 10.0) at 1,000 frames; base never does (its last frames, 3,000)
    assert claim["verdict"] == "holds", claim["details"]
    assert any("bcdc: an offline method" in d for d in claim["details"])
    assert any("1,000 vs 3,000" in d for d in claim["details"])


def test_report_of_recorded_studies_keeps_to_the_selected_presets_arms_and_seeds(tmp_path, capsys):
    """``mixture study report DIR --presets P --arms A --seeds S`` (no --study) reports only those runs."""
    from mixture.cli import main
    from mixture.studies.runner import record_study

    study = _study((Claim("beats-all", "ours", ("base",)),), presets=("fc-5x5", "pp-5x5"))
    record_study(study, tmp_path)
    for preset, arm, seed in itertools.product(study.presets, ("ours", "base"), (0, 1, 2)):
        fake_run(tmp_path, study, preset, arm, seed, [40.0, 30.0, 20.0, 10.0 + seed])
    rep = tmp_path / "rep"
    args = ["study", "report", str(tmp_path), "--out", str(rep), "--no-plots"]
    assert main(args + ["--presets", "pp-5x5", "--arms", "ours", "--seeds", "0", "2"]) == 0
    rows = list(csv.DictReader(open(rep / "runs.csv")))
    assert sorted((r["preset"], r["arm"], r["seed"]) for r in rows) == [("pp-5x5", "ours", "0"),
                                                                       ("pp-5x5", "ours", "2")]
    capsys.readouterr()
    assert main(args + ["--presets", "pcp-5x5"]) == 2
    assert "--presets: no study recorded" in capsys.readouterr().err
    assert main(["study", "show", "fig7", "--frames", "0"]) == 2  # 0 frames is refused, not "the default"
    assert "frames must be a positive integer" in capsys.readouterr().err


def test_compute_hours_counts_a_solo_seed_beside_a_group_in_one_arm_directory(tmp_path):
    from mixture.studies.report import collect, compute_hours

    study = _study()
    fake_run(tmp_path, study, "fc-5x5", "ours", 0, [40, 30, 20, 10.0])  # solo: 60 s
    for seed in (1, 2):  # a group of seeds 1 and 2: 120 s for both, counted once
        d = fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40, 30, 20, 10.0])
        summary = json.loads((d / "summary.json").read_text())
        (d / "summary.json").write_text(json.dumps({**summary, "train_time_s": 120.0}))
    (tmp_path / "fc-5x5" / "ours" / "summary.json").write_text(json.dumps({"seeds": [1, 2]}))
    runs = collect(study, tmp_path)
    assert [r.group for r in runs[("fc-5x5", "ours")]] == [(), (1, 2), (1, 2)]
    assert compute_hours(runs) == pytest.approx((60 + 120) / 3600)


def test_a_competitive_claim_tests_the_bound_with_both_arms_spread(tmp_path):
    """"At most 10 % worse" is ``1.1 x theirs - mine > 0``: the other arm's spread scaled by 1.1 counts in
    Welch's test (p printed), not a bound fixed at -0.1 x their IQM."""
    from scipy import stats as sps

    claims = (Claim("competitive", "twin", ("ours",), margin=0.1, text="twin competitive"),)
    study = _study(claims)
    ours, twin = [10.0, 10.4, 11.6], [10.9, 11.0, 11.4]
    for seed in range(3):
        fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40.0, 30.0, 20.0, ours[seed]])
        fake_run(tmp_path, study, "fc-5x5", "twin", seed, [40.0, 30.0, 20.0, twin[seed]])
    (claim,) = report(tmp_path, tmp_path / "rep", [study], plots=False)["claims"]
    want = sps.ttest_ind([1.1 * x for x in ours], twin, equal_var=False, alternative="greater").pvalue
    fixed = sps.ttest_ind([x + 0.1 * np.mean(ours) for x in ours], twin, equal_var=False,
                          alternative="greater").pvalue  # the bound taken as a constant
    assert f"{fixed:.3f}" != f"{want:.3f}"
    assert f"Welch p {want:.3f} (above)" in claim["details"][0], claim["details"]
    assert "bound -1.07 (10% of 10.67" in claim["details"][0]


def test_sample_efficiency_two_arms_that_never_reach_the_level_tie_whatever_their_budgets(tmp_path):
    """Budgets rounded differently (1,015,808 vs 1,003,520 frames for --frames 1000000): runs that never reach
    the level all count one value, so neither arm is faster, rather than an exact 'difference' of 12,288."""
    from mixture.studies.report import RunResult, judge

    study = _study((Claim("sample-efficiency", "ours", ("base",)),))
    frames = np.array([0.0, 500_000.0])

    def run(arm, seed, last, values):
        return RunResult("fc-5x5", arm, seed, np.append(frames, last), np.asarray(values), values[-1], 0.0,
                         1.0)

    runs = {("fc-5x5", "ours"): [run("ours", s, 1_015_808.0, [80.0, 60.0, 30.0 + s]) for s in range(3)],
            ("fc-5x5", "base"): [run("base", s, 1_003_520.0, [80.0, 79.0, 79.0]) for s in range(3)]}
    out = judge(study.claims[0], study, runs, "fc-5x5")
    assert out["verdict"] == "inconclusive", out
    assert "1,015,808 vs 1,015,808" in out["details"][0]


def test_report_with_some_arms_drops_claims_against_every_other_arm(tmp_path):
    """A claim with the default ``against`` (every other arm) judged on a subset of arms would read as the
    full claim; --arms drops it, as it drops a claim naming a deselected arm."""
    claims = (Claim("beats-all", "ours", text="ours beats all"), Claim("beats-all", "ours", ("base",)))
    study = _study(claims)
    sub = select(study, arms=["ours", "base"])
    assert [c.against for c in sub.claims] == [("base",)]
    assert [c.text for c in select(study, arms=["ours", "base", "twin"]).claims][0] == "ours beats all"


def test_a_claim_against_its_own_arm_is_refused():
    from mixture.studies.registry import validate_study

    for against in (("ours",), ("base", "base")):
        with pytest.raises(InputError, match="against must name other arms, each once"):
            validate_study(_study((Claim("competitive", "ours", against, margin=0.1),)))


def test_a_run_kept_as_its_summary_alone_is_checked_against_the_study(tmp_path):
    """A run restored without its config.json (e.g. rebuilt from a report's CSVs) counts only when what its
    summary records (preset, algorithm, seed, iterations, frames) is the study's."""
    study = _study()
    for seed in range(3):
        d = fake_run(tmp_path, study, "fc-5x5", "ours", seed, [40, 30, 20, 10.0 + seed])
        (d / "config.json").unlink()
        s = json.loads((d / "summary.json").read_text())
        s["frames"] = 3 * 1024  # 3 iterations of 1,024 frames
        if seed == 2:
            s["iterations"] = 5  # finished at a longer budget: run_done alone (>=) would count it
        (d / "summary.json").write_text(json.dumps(s))
    res = report(tmp_path, tmp_path / "rep", [study], plots=False)
    assert res["tables"]["synthetic"][("fc-5x5", "ours")] == pytest.approx((10.5, 10.0, 11.0, 2))
    (why,) = res["left_out"]["synthetic"]
    assert why.startswith("fc-5x5/ours seed 2: ") and "iterations 5 (wanted 3)" in why
    assert "read from its summary.json" in why


def test_a_study_with_a_negative_seed_is_refused():
    from mixture.studies.registry import validate_study

    with pytest.raises(InputError, match="seeds must be distinct non-negative integers"):
        validate_study(dataclasses.replace(_study(), seeds=(0, -1)))
