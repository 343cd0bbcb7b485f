"""The one-line mutants a code review found surviving (issue 18), each applied to a throwaway copy of the
tree and run against the tests that must kill it. Not part of CI (~3 min); exits 1 if any survives.

    .venv/bin/python scripts/review_mutants.py [--only SUBSTRING]

mutmut (scripts/mutation.sh) generates mutants of the losses and modules by the thousand; these are the
hand-written ones, including the trainer's, whose tests are end-to-end runs too slow for mutmut.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (file, original text, mutant text, tests that must fail)
MUTANTS: list[tuple[str, str, str, str]] = [
    ("mixture/objectives/bc.py", "mask = read_mask(td, keys.mask)", "mask = None", "tests/objectives"),
    ("mixture/objectives/mim.py", "mask = read_mask(td, self.tensor_keys.mask)", "mask = None",
     "tests/objectives"),
    ("mixture/objectives/discriminator.py",
     "return loss.mean() if w is None else (loss * w).sum() / w.sum().clamp_min(1.0)", "return loss.mean()",
     "tests/objectives"),
    ("mixture/objectives/ppo.py",
     "torch.where(ends, a, torch.cat([a[..., 1:, :], a[..., -1:, :]], dim=-2))", "a", "tests/objectives"),
    ("mixture/objectives/ppo.py",
     "torch.where(ends, a, torch.cat([a[..., 1:, :], a[..., -1:, :]], dim=-2))",
     "torch.cat([a[..., 1:, :], a[..., -1:, :]], dim=-2)", "tests/objectives"),
    ("mixture/objectives/ppo.py", 'out["kl_approx"] = out["kl_approx"] / n_total',
     'out["kl_approx"] = 0 * out["kl_approx"]', "tests/objectives"),
    ("mixture/objectives/ppo.py", 'out["clip_fraction"] = out["clip_fraction"] / n_total',
     'out["clip_fraction"] = 0 * out["clip_fraction"]', "tests/objectives"),
    ("mixture/objectives/discriminator.py", "return ((norms - 1) ** 2).mean()", "return (norms ** 2).mean()",
     "tests/objectives"),
    ("mixture/modules/normalization.py", "b_mean = ret.mean(0)", "b_mean = ret[:1].mean(0)", "tests/modules"),
    ("mixture/objectives/ppo.py",
     'flag = require(td, ("next", leaf), "PPOLoss.compute_advantage")  # root [*E, T, 1]',
     "flag = torch.zeros(*td.batch_size, 1, dtype=torch.bool)", "tests/objectives"),
    ("mixture/modules/discriminator.py", "return torch.log(torch.sigmoid(logit) + eps)",
     "return torch.log(torch.sigmoid(-logit) + eps)", "tests/training/test_trainer_paths.py"),
    ("mixture/training/trainer.py", "        if not math.isfinite(norm):\n", "        if False:\n",
     "tests/training/test_trainer_paths.py"),
    ("mixture/training/trainer.py", "        self._check_weights()\n        t3 = time.perf_counter()",
     "        t3 = time.perf_counter()", "tests/training/test_trainer_paths.py"),
    ("mixture/training/trainer.py", "if self.iteration == 0 and self.cfg.bc_pretrain_epochs:",
     "if self.cfg.bc_pretrain_epochs:", "tests/training/test_trainer_paths.py"),
    ("mixture/training/trainer.py",
     "            check_layout(self.demos, env_cfg)  # also without metadata (a hand-built set or a clone)\n",
     "", "tests/training/test_trainer_paths.py"),
]


def copy_tree(dst: Path) -> None:
    ignore = shutil.ignore_patterns(".venv", ".git", "runs", "mutants", "__pycache__", "*.egg-info")
    for name in ("mixture", "tests", "pyproject.toml"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=ignore)
        else:
            shutil.copy(src, dst / name)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", default="", help="run the mutants whose file or text contains this")
    args = p.parse_args()
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", OMP_NUM_THREADS="1")
    survived = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        copy_tree(tmp)
        env["PYTHONPATH"] = str(tmp)  # the copy's mixture, not the installed one
        for path, old, new, tests in MUTANTS:
            if args.only and args.only not in path + old:
                continue
            target = tmp / path
            text = target.read_text()
            if text.count(old) != 1:
                print(f"STALE    {path}: {old.strip()[:70]!r} occurs {text.count(old)} times")
                survived += 1
                continue
            target.write_text(text.replace(old, new))
            try:
                cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", tests]
                r = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True)
            finally:
                target.write_text(text)
            killed = r.returncode != 0
            survived += not killed
            verdict = "killed  " if killed else "SURVIVED"
            print(f"{verdict} {path}: {old.strip()[:60]!r} -> {new.strip()[:40]!r}", flush=True)
    print(f"# {survived} survived" if survived else "# every review mutant is killed")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
