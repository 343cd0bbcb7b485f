import pytest


@pytest.fixture(autouse=True, scope="session")
def _demo_cache(tmp_path_factory):
    """Every test caches generated expert demos in one session temp dir (not the user's ~/.cache)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MIXTURE_CACHE", str(tmp_path_factory.mktemp("mixture_cache")))
    yield
    mp.undo()
