"""PettingZoo's own test suite on every preset, with and without the message channel.

Each test runs one PettingZoo checker and fails on its errors and on any warning it emits that is not an
inherent, expected property of these envs (listed in ``EXPECTED_WARNINGS`` with the reason).
"""

import contextlib
import functools
import io
import re
import warnings

import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.test.state_test import state_test

from mixture.envs import list_presets
from mixture.envs import pettingzoo as mpz

EXPECTED_WARNINGS = [
    # heterogeneous teams (two groups): observation sizes and action counts differ between agents
    "Observations are different shapes",
    "Agents have different observation space sizes",
    "Agents have different action space sizes",
    # with messages the action is Dict(action, message) (``joint_action=True`` gives a Discrete)
    "Action space for each agent probably should be gymnasium.spaces.box or gymnasium.spaces.discrete",
    # a non-sensing agent observes only pos, (0, 0) on the centre cell of an odd grid
    "Observation numpy array is all zeros.",
]

COMMS = {"plain": {}, "messages": {"comm_size": 26}}


def _run_checked(check) -> None:
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("always")
        check()
    unexpected = {str(w.message) for w in caught if str(w.message) not in EXPECTED_WARNINGS}
    assert not unexpected, f"PettingZoo checker warned: {sorted(unexpected)}"


CHECKS = {
    "parallel_api_test": lambda p, kw: parallel_api_test(mpz.parallel_env(p, seed=0, **kw), num_cycles=100),
    "api_test": lambda p, kw: api_test(mpz.env(p, seed=0, **kw), num_cycles=100),
    "parallel_seed_test": lambda p, kw: parallel_seed_test(functools.partial(mpz.parallel_env, p, **kw),
                                                           num_cycles=100),
    "seed_test": lambda p, kw: seed_test(functools.partial(mpz.env, p, **kw), num_cycles=100),
    "max_cycles_test": lambda p, kw: max_cycles_test(mpz.preset_module(p, seed=0, **kw)),
    "state_test": lambda p, kw: state_test(mpz.env(p, seed=0, **kw), mpz.parallel_env(p, seed=0, **kw)),
    "render_test": lambda p, kw: render_test(functools.partial(mpz.env, p, seed=0, **kw)),
}


@pytest.mark.parametrize("check", list(CHECKS))
@pytest.mark.parametrize("comm", list(COMMS))
@pytest.mark.parametrize("preset", list_presets())
def test_pettingzoo_suite(preset, comm, check):
    _run_checked(lambda: CHECKS[check](preset, COMMS[comm]))


@pytest.mark.parametrize("check", ["parallel_api_test", "api_test", "seed_test", "state_test"])
@pytest.mark.parametrize("preset", ["pcp-5x5", "fc-human-moderate"])
def test_pettingzoo_suite_joint_action(preset, check):
    _run_checked(lambda: CHECKS[check](preset, {"comm_size": 26, "joint_action": True}))


def test_the_checker_catches_empty_reset_infos(monkeypatch):
    """The suite is only as good as its warning filter: an env whose reset returns empty infos (the bug of
    issue 16) must fail it."""
    original = mpz.GridParallelEnv.reset

    def reset(self, seed=None, options=None):
        obs, _ = original(self, seed=seed, options=options)
        return obs, {}

    monkeypatch.setattr(mpz.GridParallelEnv, "reset", reset)
    empty = re.escape("`infos` dictionary returned by `env.reset` was empty")
    with pytest.raises(AssertionError, match=empty):
        _run_checked(lambda: CHECKS["api_test"]("pp-5x5", {}))
