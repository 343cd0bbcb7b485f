import pytest


@pytest.fixture(autouse=True, scope="session")
def _demo_cache(tmp_path_factory):
    """Cache generated expert demos in a session temp dir (not the user's ~/.cache)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MIXTURE_CACHE", str(tmp_path_factory.mktemp("mixture_cache")))
    yield
    mp.undo()


TINY = dict(iterations=2, num_envs=8, frames_per_batch=128, eval_every=1, eval_episodes=4, demo_timesteps=300,
            segments_per_minibatch=4, checkpoint_every=1)
