"""Nothing lost, nothing crashes: run names, resume, corrupt checkpoints and bad train configs.

A new run never writes into an existing run directory; a resume that fails leaves the run as
it was; a corrupt newest checkpoint is skipped (with a warning naming it) for the newest
intact one; every bad config is one line, exit status 2, and no run directory."""

from __future__ import annotations

import os
import warnings

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bearingrl import cli
from bearingrl.training import checkpoint as ckpt
from bearingrl.training.trainer import free_run_name

# Tiny: 50 particles, 2 envs, 16-frame batches, 8-unit networks; three checkpoints in 48 frames.
TINY = [
    "env.n_particles=50",
    "env.bins=10",
    "env.obs_bins=5",
    "env.horizon=10",
    "task.num_envs=2",
    "collector.frames_per_batch=16",
    "collector.total_frames=48",
    "collector.init_random_frames=16",
    "buffer.size=200",
    "buffer.batch_size=8",
    "eval.episodes=1",
    "eval.interval_frames=32",
    "checkpoint.interval_frames=16",
    "checkpoint.keep=3",
    "model.hidden=[8]",
    "model.embedding_dim=4",
    "model.cnn_channels=[2]",
    "model.grid_hidden=[8]",
    "logger.wandb_mode=disabled",
    "logger.progress_bar=false",
]


def _train(tmp_path, *extra: str) -> int:
    return cli.main(["train", "dqn", *TINY, f"run_dir={tmp_path / 'runs'}", *extra])


def _snapshot(folder) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished tiny run with checkpoints at 16, 32 and 48 frames (trained once per module)."""
    root = tmp_path_factory.mktemp("finished")
    assert _train(root, "name=first", "seed=1") == 0
    return root / "runs" / "first"


@pytest.fixture
def run_copy(finished_run, tmp_path):
    import shutil

    return shutil.copytree(finished_run, tmp_path / "runs" / "first")


def _one_error_line(capsys) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip() and "Warning" not in line]
    assert len(err) == 1 and err[0].startswith("bearingrl train: "), err
    return err[0]


# --------------------------------------------------------------------------- name collisions


def test_a_second_run_with_an_existing_name_is_refused_and_the_first_is_untouched(run_copy, tmp_path, capsys):
    before = _snapshot(run_copy)
    assert _train(tmp_path, "name=first", "seed=2") == 2
    line = _one_error_line(capsys)
    assert "already exists" in line and f"--resume {run_copy}" in line
    assert _snapshot(run_copy) == before


def test_default_run_names_get_a_suffix_instead_of_colliding(tmp_path):
    (tmp_path / "dqn_radio_s0_x").mkdir()
    (tmp_path / "dqn_radio_s0_x-2").mkdir()
    assert free_run_name(tmp_path, "dqn_radio_s0_x") == "dqn_radio_s0_x-3"
    assert free_run_name(tmp_path, "fresh") == "fresh"


# --------------------------------------------------------------------------- resume


def test_a_rejected_resume_leaves_the_run_exactly_as_it_was(run_copy, capsys):
    before = _snapshot(run_copy)
    assert cli.main(["train", "dqn", "--resume", str(run_copy), "env.n_particles=500"]) == 2
    assert "cannot resume" in _one_error_line(capsys)
    assert _snapshot(run_copy) == before  # config.yaml, CSVs and checkpoints


@pytest.mark.parametrize(
    "override", ["seed=5", "name=other", "run_dir=elsewhere", "env.sigma_deg=9.0", "task.num_envs=4"]
)
def test_a_resume_that_would_change_what_the_run_is_is_refused_naming_the_field(run_copy, capsys, override):
    before = _snapshot(run_copy)
    assert cli.main(["train", "dqn", "--resume", str(run_copy), override]) == 2
    line = _one_error_line(capsys)
    assert f"{override.split('=')[0]}=" in line and "saved" in line and "new run" in line
    assert _snapshot(run_copy) == before
    assert not (run_copy.parent / "other").exists() and not (run_copy.parent / "elsewhere").exists()


def test_a_resume_may_restate_the_saved_identity(run_copy):
    assert cli.main(["train", "dqn", "--resume", str(run_copy), "seed=1", "name=first"]) == 0


def test_a_checkpoint_outside_a_runs_checkpoints_folder_is_not_resumed_there(run_copy, tmp_path, capsys):
    elsewhere = tmp_path / "downloads"
    elsewhere.mkdir()
    (elsewhere / "config.yaml").write_text("the user's own file\n")
    newest = ckpt.list_checkpoints(run_copy)[-1]
    for source in (newest, ckpt.buffer_path(newest)):
        if source.exists():
            (elsewhere / source.name).write_bytes(source.read_bytes())
    before = _snapshot(elsewhere)
    assert cli.main(["train", "dqn", "--resume", str(elsewhere / newest.name)]) == 2
    assert "checkpoints/" in _one_error_line(capsys)
    assert _snapshot(elsewhere) == before


def _corrupt(path, how: str) -> None:
    if how == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "text":
        path.write_text("not a checkpoint\n")
    elif how == "missing buffer":
        ckpt.buffer_path(path).unlink()
    elif how == "short buffer":
        buffer = ckpt.buffer_path(path)
        buffer.write_bytes(buffer.read_bytes()[:-10])


@pytest.mark.parametrize("how", ["truncated", "empty", "text", "missing buffer", "short buffer"])
def test_a_corrupt_newest_checkpoint_falls_back_to_the_newest_intact_one_with_a_warning(run_copy, how):
    newest = ckpt.list_checkpoints(run_copy)[-1]
    _corrupt(newest, how)
    with pytest.warns(UserWarning, match=rf"corrupt checkpoint: .*{newest.name}"):
        data = ckpt.load_checkpoint(run_copy)
    assert data["path"].endswith("ckpt_0000000032.pt") and data["counters"]["frames"] == 32


def test_a_checkpoint_file_given_by_name_is_read_as_given(run_copy):
    newest = ckpt.list_checkpoints(run_copy)[-1]
    _corrupt(newest, "truncated")
    with pytest.raises(ValueError, match=newest.name):
        ckpt.load_checkpoint(newest)


def test_resume_of_a_run_whose_newest_checkpoint_is_corrupt_continues_from_the_intact_one(run_copy, capsys):
    newest = ckpt.list_checkpoints(run_copy)[-1]
    _corrupt(newest, "truncated")
    stale = run_copy / "checkpoints" / ".ckpt_0000000064.tmp-99999.pt"  # an interrupted save
    stale.write_bytes(b"half")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cli.main(["train", "dqn", "--resume", str(run_copy), "collector.total_frames=64"]) == 0
    assert any(newest.name in str(w.message) for w in caught)
    assert not stale.exists()
    assert ckpt.read_checkpoint_file(ckpt.list_checkpoints(run_copy)[-1])["counters"]["frames"] == 64


def test_resume_with_no_intact_checkpoint_says_so_in_one_line(run_copy, capsys):
    for path in ckpt.list_checkpoints(run_copy):
        _corrupt(path, "empty")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cli.main(["train", "dqn", "--resume", str(run_copy)]) == 2
    line = _one_error_line(capsys)
    assert "no intact checkpoint" in line and "ckpt_0000000016.pt" in line


# --------------------------------------------------------------------------- bad configs


BAD_CONFIGS = {
    "name: '..'": "TrainConfig.name",
    "name: a/b": "TrainConfig.name",
    "device: banana": "TrainConfig.device",
    "device: cuda:7": "TrainConfig.device",
    "task: {features: 3}": "features",
    "task: {reward: nonee}": "nonee",
    "task: {reward_params: {bogus: 1}}": "bogus",
    "model: {extra_keys: [nonexistent_key]}": "nonexistent_key",
    "collector: 7": "collector",
    "env: 5": "env",
    "env: [1, 2]": "env",
    "algo: x": "algo",
    "algorithm: x": "algorithm",
    "a: [1,\n b: }": "not valid YAML",
}


@pytest.mark.parametrize("text", list(BAD_CONFIGS), ids=list(BAD_CONFIGS))
@pytest.mark.parametrize("check", [True, False], ids=["--check", "train"])
def test_a_bad_config_is_one_line_and_leaves_no_run_directory(text, check, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "bad.yaml"
    path.write_text(text + "\n")
    argv = ["train", "dqn", "--config", str(path), "run_dir=runs"] + (["--check"] if check else [])
    assert cli.main(argv) == 2
    assert BAD_CONFIGS[text] in _one_error_line(capsys)
    assert not (tmp_path / "runs").exists() and not (tmp_path.parent / "bad").exists()


def test_a_folder_given_as_config_is_one_line(tmp_path, capsys):
    assert cli.main(["train", "dqn", "--config", str(tmp_path), "--check"]) == 2
    _one_error_line(capsys)


_SECTIONS = ["env", "task", "model", "collector", "buffer", "update", "eval", "logger", "checkpoint", "algo"]
_KEYS = _SECTIONS + ["name", "seed", "device", "threads", "run_dir", "n_particles", "features", "reward", "bogus"]
_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.lists(st.integers(-2, 2), max_size=3),
)
_nested = st.recursive(_leaf, lambda inner: st.dictionaries(st.sampled_from(_KEYS), inner, max_size=3), max_leaves=6)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.dictionaries(st.sampled_from(_KEYS), _nested, min_size=1, max_size=4))
def test_fuzzed_train_configs_give_only_the_one_line_error_and_no_run_directory(data, tmp_path, capsys):
    """Random nested dicts of wrong types and unknown keys over the tiny settings: ``--check``
    exits 0 or 2 with one line, never a traceback, and nothing is written under the run folder."""
    folder = tmp_path / f"fuzz{os.getpid()}"
    folder.mkdir(exist_ok=True)
    path = folder / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    runs = folder / "runs"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(["train", "dqn", "--config", str(path), *TINY, f"run_dir={runs}", "--check"])
    captured = capsys.readouterr()
    assert code in (0, 2)
    if code == 2:
        _ = [line for line in captured.err.splitlines() if line.strip()]
        assert len(_) == 1 and _[0].startswith("bearingrl train: "), captured.err
    assert not runs.exists()
