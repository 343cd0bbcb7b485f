import pytest


@pytest.fixture(autouse=True, scope="session")
def _demo_cache(tmp_path_factory):
    """Every test caches generated expert demos in one session temp dir (not the user's ~/.cache)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MIXTURE_CACHE", str(tmp_path_factory.mktemp("mixture_cache")))
    yield
    mp.undo()


# Tests that take a minute or more on 2 cores run first, so that the two pytest-xdist workers of
# scripts/test.sh do not wait at the end on one of them (the rest keep their collection order).
HEAVY = ("tests/studies/test_run_on_ray.py::test_a_killed_study_resumes_without_recomputing_finished_runs",)


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.nodeid not in HEAVY)
