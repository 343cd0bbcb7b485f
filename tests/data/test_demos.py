"""Demo generation, storage round-trip, validation (mismatch / corruption) and atomic writes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import mixture
from mixture.data import (
    EPISODE_KEY,
    DatasetError,
    demo_metadata,
    episode_lengths,
    generate_demos,
    load_demos,
    save_demos,
)
from mixture.data import demos as demos_mod
from mixture.envs import list_presets, make, resolve
from mixture.errors import InputError

PRESETS = list_presets()


def _key_set(td):
    return {k for k in td.keys(True, True)}


def _check_whole_episodes(td, timesteps):
    """Flat, whole, time-major episodes; episode ids, is_init, done flags consistent."""
    assert td.batch_dims == 1
    ids = td[EPISODE_KEY]
    lengths = episode_lengths(td)
    n = lengths.numel()
    assert torch.equal(torch.unique_consecutive(ids), torch.arange(n))
    starts = torch.cumsum(lengths, 0) - lengths
    ends = torch.cumsum(lengths, 0) - 1
    is_init = td["is_init"].squeeze(-1)
    assert is_init[starts].all() and int(is_init.sum()) == n
    done = td["next", "done"].squeeze(-1)
    assert done[ends].all() and int(done.sum()) == n  # done exactly on each episode's last step
    term, trunc = td["next", "terminated"].squeeze(-1), td["next", "truncated"].squeeze(-1)
    assert torch.equal(term | trunc, done)
    assert int(lengths.sum()) >= timesteps > int(lengths.sum()) - int(lengths[-1])  # minimal: whole eps only
    assert torch.equal(td["episode_len"].squeeze(-1)[starts], torch.zeros(n, dtype=torch.long))
    return lengths


@pytest.mark.parametrize("preset", PRESETS)
def test_generate_keys_match_env_rollout(preset):
    """Every preset: whole episodes, the env's rollout keys (minus the global state) + episode ids."""
    td = generate_demos(preset, 120, seed=3, policy="random", num_envs=8)
    lengths = _check_whole_episodes(td, 120)
    env = make(preset, num_envs=2, seed=0)
    ref = env.rollout(3, break_when_any_done=False)
    expected = {k for k in _key_set(ref) if k not in ("state", ("next", "state"))}
    expected |= {EPISODE_KEY, "is_init"}
    assert _key_set(td) == expected
    cfg = env.config
    for g in cfg.groups:
        assert td[g, "observation"].shape == (td.shape[0], cfg.teams[g], cfg.obs_dim(g))
        assert td[g, "action"].dtype == torch.int64 and td[g, "action"].shape == (td.shape[0], cfg.teams[g])
        # within an episode the next observation is the following observation
        not_last = torch.ones(td.shape[0], dtype=torch.bool)
        not_last[torch.cumsum(lengths, 0) - 1] = False
        idx = not_last.nonzero().squeeze(-1)
        assert torch.equal(td["next", g, "observation"][idx], td[g, "observation"][idx + 1])
    assert (lengths <= cfg.max_steps).all()


def test_generate_is_deterministic_and_seeded():
    a = generate_demos("pcp-5x5", 200, seed=1, num_envs=8)
    b = generate_demos("pcp-5x5", 200, seed=1, num_envs=8)
    c = generate_demos("pcp-5x5", 200, seed=2, num_envs=8)
    assert (a == b).all()
    assert a.shape != c.shape or not (a == c).all()


def test_generate_uses_the_expert_by_default():
    td = generate_demos("pp-5x5", 100, seed=0, num_envs=4)
    meta = demo_metadata(td)
    fake = make("pp-5x5").fake_tensordict()
    expected = {k for k in _key_set(fake) if k not in ("state", ("next", "state"))}
    assert _key_set(td) == expected | {EPISODE_KEY, "is_init"}  # nothing the policy wrote besides actions
    assert meta["expert"] == {"name": "predator_prey", "variant": "original"}


def test_a_broken_expert_import_fails_instead_of_recording_random_actions(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "mixture.experts", None)  # import raises ImportError
    with pytest.raises(ImportError):
        generate_demos("pp-5x5", 50, seed=0, num_envs=2)
    assert demo_metadata(generate_demos("pp-5x5", 50, seed=0, num_envs=2, policy="random"))["expert"][
        "name"] == "random"


def test_generate_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown preset"):
        generate_demos("pp-3x3", 10)
    with pytest.raises(ValueError, match="unknown override"):
        generate_demos("pp-5x5", 10, n_wolves=2)
    with pytest.raises(ValueError, match="timesteps"):
        generate_demos("pp-5x5", 0)


# ----------------------------------------------------------------------------------------- round trip
def test_an_in_place_edit_of_a_loaded_set_never_reaches_its_files(tmp_path, pp_demos):
    """Loaded sets are memory-mapped copy-on-write: normalising them in place stays in this process (it
    rewrote the stored set, which then failed its checksum or, with verify=False, loaded edited)."""
    path = save_demos(pp_demos, tmp_path / "pp")
    td = load_demos(path)
    before = pp_demos["predator", "observation"].sum().item()
    assert before != 0
    td["predator", "observation"].mul_(0)
    assert td["predator", "observation"].sum().item() == 0  # the edit holds in memory
    del td
    again = load_demos(path)  # verify=True: every file's sha256
    assert again["predator", "observation"].sum().item() == pytest.approx(before)


def test_round_trip(tmp_path, pp_demos):
    path = save_demos(pp_demos, tmp_path / "pp")
    td = load_demos(path)
    assert td.batch_size == pp_demos.batch_size
    assert _key_set(td) == _key_set(pp_demos)
    assert (td == pp_demos).all()
    for key in td.keys(True, True):
        assert td[key].dtype == pp_demos[key].dtype
    assert td["predator"].batch_size == pp_demos["predator"].batch_size  # group batch [T, n_g] kept
    meta = demo_metadata(td)
    cfg = resolve("pp-5x5")
    assert meta["preset"] == "pp-5x5"
    assert meta["env_config"] == json.loads(json.dumps(cfg.as_dict()))
    assert meta["seed"] == 0 and meta["comm_size"] is None
    assert meta["format"] == "mixture-demos" and meta["format_version"] == demos_mod.FORMAT_VERSION
    assert meta["package_version"] == mixture.__version__
    assert meta["num_transitions"] == pp_demos.shape[0]
    assert meta["num_episodes"] == episode_lengths(pp_demos).numel()
    assert set(meta["expert"]) == {"name", "variant"}
    assert len(meta["checksum"]) == 64 and meta["files"]
    # a loaded set can be saved again (its metadata travels with it) and matches the env
    save_demos(td, tmp_path / "copy")
    assert (load_demos(tmp_path / "copy", make("pp-5x5", num_envs=2)) == pp_demos).all()


def test_round_trip_comm(tmp_path, pcp_comm_demos):
    path = save_demos(pcp_comm_demos, tmp_path / "pcp")
    env = make("pcp-5x5", num_envs=2, comm_size=26)
    td = load_demos(path, env)
    assert (td == pcp_comm_demos).all()
    assert demo_metadata(td)["comm_size"] == 26
    assert demo_metadata(td)["comm_heuristic"]["n_clusters"] == 26


def test_a_set_that_appears_while_another_is_written_is_kept(tmp_path, pp_demos, monkeypatch):
    """Two runs caching the same demo set at once: the second writer's rename is refused (FileExistsError,
    which the trainer reads as "another run cached it") and the first writer's set stays, whole."""
    from mixture.data import demos as dm

    path, write = tmp_path / "set", dm._write_data
    other = pp_demos[: pp_demos.shape[0] // 2]  # told apart by its length

    def racing_write(td, data_dir):
        write(td, data_dir)
        if not path.exists():  # another process finishes its own set at ``path`` meanwhile
            monkeypatch.setattr(dm, "_write_data", write)
            save_demos(other, path, meta=demo_metadata(pp_demos))

    monkeypatch.setattr(dm, "_write_data", racing_write)
    with pytest.raises(FileExistsError, match="appeared while this set was written"):
        save_demos(pp_demos, path)
    assert load_demos(path).shape[0] == other.shape[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no temporary directory left behind


def test_save_refuses_to_clobber(tmp_path, pp_demos):
    save_demos(pp_demos, tmp_path / "d")
    with pytest.raises(FileExistsError):
        save_demos(pp_demos, tmp_path / "d")
    other = tmp_path / "notes"
    other.mkdir()
    (other / "important.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a mixture demo set"):
        save_demos(pp_demos, other, overwrite=True)
    assert (other / "important.txt").read_text() == "keep me"
    with pytest.raises(ValueError, match="preset"):
        save_demos(pp_demos.clone(), tmp_path / "no_meta")  # clone drops the provenance


# ------------------------------------------------------------------------------------------- mismatch
@pytest.fixture(scope="module")
def saved_pp(tmp_path_factory, pp_demos):
    return save_demos(pp_demos, tmp_path_factory.mktemp("mismatch") / "pp")


@pytest.mark.parametrize("env_args, fields", [
    (("pp-10x10", {}), ["preset: dataset 'pp-5x5', env 'pp-10x10'", "map_size: dataset 5, env 10",
                        "vision", "max_steps", "obs_dim"]),
    (("fc-5x5", {}), ["preset: dataset 'pp-5x5', env 'fc-5x5'", "preset family", "team", "perception"]),
    (("pp-5x5", {"n_predator": 4}), ["team: dataset {'predator': 3}, env {'predator': 4}"]),
    (("pp-5x5", {"comm_size": 26}), ["comm_size: dataset None, env 26", "obs_dim 5, env obs_dim 57"]),
    (("pp-5x5", {"vision": 1}), ["vision: dataset 0, env 1", "dataset obs_dim 5, env obs_dim 29"]),
])
def test_load_refuses_other_env(saved_pp, env_args, fields):
    name, over = env_args
    env = make(name, num_envs=2, **over)
    with pytest.raises(DatasetError) as err:
        load_demos(saved_pp, env)
    msg = str(err.value)
    assert "recorded for another env" in msg
    for f in fields:
        assert f in msg, msg


def test_load_refuses_comm_set_on_plain_env(tmp_path, pcp_comm_demos):
    path = save_demos(pcp_comm_demos, tmp_path / "pcp")
    with pytest.raises(DatasetError, match="comm_size: dataset 26, env None"):
        load_demos(path, make("pcp-5x5", num_envs=1))
    with pytest.raises(DatasetError, match="null_message: dataset False, env True"):
        load_demos(path, make("pcp-5x5", num_envs=1, comm_size=26, null_message=True))
    with pytest.raises(DatasetError, match="comm_size: dataset 26, env 8"):
        load_demos(path, resolve("pcp-5x5", comm_size=8))  # an EnvConfig works too


def test_load_ignore_field(saved_pp):
    env = make("pp-5x5", num_envs=1, max_steps=50)
    with pytest.raises(DatasetError, match="max_steps: dataset 20, env 50"):
        load_demos(saved_pp, env)
    assert load_demos(saved_pp, env, ignore=("max_steps",)).shape[0] > 0


# ----------------------------------------------------------------------------------------- corruption
@pytest.fixture
def saved(tmp_path, pp_demos):
    return save_demos(pp_demos, tmp_path / "pp")


def _a_memmap(path: Path) -> Path:
    return path / "data" / "predator" / "observation.memmap"


def test_missing_file(saved):
    _a_memmap(saved).unlink()
    with pytest.raises(DatasetError, match="predator/observation.memmap is missing"):
        load_demos(saved)


def test_truncated_file(saved):
    f = _a_memmap(saved)
    size = f.stat().st_size
    with open(f, "r+b") as fh:
        fh.truncate(size // 2)
    with pytest.raises(DatasetError, match=r"truncated.*\(\d+ bytes, expected \d+\)"):
        load_demos(saved)


def test_flipped_bytes(saved):
    f = saved / "data" / "predator" / "action.memmap"
    raw = bytearray(f.read_bytes())
    raw[8] ^= 0xFF
    f.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="action.memmap is corrupted"):
        load_demos(saved)
    assert load_demos(saved, verify=False).shape[0] > 0  # sizes still agree: only the hash sees it


def test_edited_metadata(saved):
    mfile = saved / "mixture_demos.json"
    meta = json.loads(mfile.read_text())
    meta["preset"] = "pp-10x10"
    mfile.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="modified or corrupted"):
        load_demos(saved)


def test_corrupt_or_missing_metadata(saved):
    mfile = saved / "mixture_demos.json"
    mfile.write_text(mfile.read_text()[:100])
    with pytest.raises(DatasetError, match="corrupted"):
        load_demos(saved)
    mfile.unlink()
    with pytest.raises(DatasetError, match="not a mixture demo set"):
        load_demos(saved)
    with pytest.raises(FileNotFoundError):
        load_demos(saved.parent / "nothing_here")


def test_tensordict_meta_edit(saved):
    """Editing a shape in the TensorDict's own meta.json is caught (hash of every file)."""
    f = saved / "data" / "meta.json"
    f.write_text(f.read_text().replace('"shape": [', '"shape": [1, ', 1))
    with pytest.raises(DatasetError):
        load_demos(saved)


def test_newer_format_refused(saved):
    mfile = saved / "mixture_demos.json"
    meta = json.loads(mfile.read_text())
    meta["format_version"] = demos_mod.FORMAT_VERSION + 1
    meta["checksum"] = demos_mod._meta_checksum(meta)
    mfile.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="format version"):
        load_demos(saved)


# ------------------------------------------------------------------------------------------ atomicity
def _leftovers(parent: Path, name: str):
    return [p.name for p in parent.iterdir() if p.name.startswith(f".{name}.")]


def test_failed_write_leaves_nothing(tmp_path, pp_demos, monkeypatch):
    def half_write(td, data_dir):
        td.exclude("next").memmap(data_dir)  # part of the data is on disk
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(demos_mod, "_write_data", half_write)
    with pytest.raises(OSError, match="simulated"):
        save_demos(pp_demos, tmp_path / "d")
    assert not (tmp_path / "d").exists()
    assert _leftovers(tmp_path, "d") == []


def test_failed_overwrite_keeps_previous(tmp_path, pp_demos, pcp_comm_demos, monkeypatch):
    path = save_demos(pp_demos, tmp_path / "d")

    def fail_metadata(*args, **kwargs):
        raise KeyboardInterrupt  # interrupted after the data were written

    monkeypatch.setattr(demos_mod, "_fsync_tree", fail_metadata)
    with pytest.raises(KeyboardInterrupt):
        save_demos(pcp_comm_demos, path, overwrite=True)
    assert (load_demos(path) == pp_demos).all()
    assert _leftovers(tmp_path, "d") == []
    monkeypatch.undo()
    save_demos(pcp_comm_demos, path, overwrite=True)  # a real overwrite replaces it
    assert demo_metadata(load_demos(path))["preset"] == "pcp-5x5"
    assert _leftovers(tmp_path, "d") == []


_KILL_SCRIPT = r"""
import sys, time
from mixture.data import demos as m
from mixture.data import generate_demos, save_demos
td = generate_demos("pp-5x5", 200, seed=0, num_envs=8, policy="random")
real = m._fsync_tree
def slow(root):
    real(root)
    print("WRITTEN", flush=True)
    time.sleep(60)   # killed here: data and metadata are on disk, the rename has not happened
m._fsync_tree = slow
save_demos(td, sys.argv[1], overwrite=True)
"""


@pytest.mark.parametrize("previous", [False, True])
def test_killed_write(tmp_path, pp_demos, previous):
    """SIGKILL in the middle of a write: ``path`` holds the previous dataset or nothing."""
    path = tmp_path / "d"
    if previous:
        save_demos(pp_demos, path)
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(path)], stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    try:
        deadline = time.time() + 50
        line = ""
        while time.time() < deadline and "WRITTEN" not in line:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
        assert "WRITTEN" in line, "the writer did not reach the write"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    if previous:
        assert (load_demos(path) == pp_demos).all()
    else:
        assert not path.exists()
    stale = _leftovers(tmp_path, "d")
    assert len(stale) == 1 and ".tmp-" in stale[0]  # the half-finished write sits aside, not at path


def test_metadata_without_a_newer_field_reads_it_as_its_default(tmp_path):
    """``own_cell_fire`` came after datasets were written: metadata without it is a plain env's."""
    import copy

    from mixture.data.demos import check_compatible

    path = save_demos(generate_demos("fc-5x5", 100, seed=0), tmp_path / "fc")
    meta = copy.deepcopy(demo_metadata(load_demos(path, "fc-5x5")))
    assert meta["env_config"].pop("own_cell_fire") is False
    check_compatible(meta, None, resolve("fc-5x5"))  # no error
    with pytest.raises(DatasetError, match="own_cell_fire: dataset False, env True"):
        check_compatible(meta, None, resolve("fc-5x5", own_cell_fire=True))


def test_load_ignore_names_are_checked_and_the_error_names_them(saved_pp):
    env = make("pp-5x5", num_envs=2, max_steps=30)
    with pytest.raises(DatasetError, match=r"max_steps: dataset \d+, env 30 .*ignore=\('max_steps',\)"):
        load_demos(saved_pp, env)
    load_demos(saved_pp, env, ignore=("max_steps",))  # what the error says works
    with pytest.raises(InputError, match=r"unknown field\(s\) 'team'; allowed: preset, family, teams"):
        load_demos(saved_pp, env, ignore=("team",))
    with pytest.raises(InputError, match="unknown field"):
        load_demos(saved_pp, env, ignore="max_step")  # a typo was a silent no-op (substring match)
