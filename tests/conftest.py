import pytest


@pytest.fixture(autouse=True, scope="session")
def _demo_cache(tmp_path_factory):
    """Every test caches generated expert demos in one session temp dir (not the user's ~/.cache)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MIXTURE_CACHE", str(tmp_path_factory.mktemp("mixture_cache")))
    yield
    mp.undo()


# Tests marked ``heavy`` (a minute or more on 2 cores) run first, so that the two pytest-xdist workers of
# scripts/test.sh do not wait at the end on one of them (the rest keep their collection order).
def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)
