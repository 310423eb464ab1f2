"""The installed environment: torchrl's compiled extension loads (prioritized replay needs
it) and the public names of the package (docs/architecture.md) import."""

import subprocess
import sys


def test_torchrl_compiled_extension_loads():
    import torchrl._torchrl  # noqa: F401

    from bearingrl._compat import has_prioritized_replay

    assert has_prioritized_replay()


def test_prioritized_sampler_builds_its_segment_tree():
    from torchrl.data import PrioritizedSampler

    sampler = PrioritizedSampler(max_capacity=16, alpha=0.6, beta=0.4)
    assert sampler is not None


def test_public_names_import():
    from bearingrl import GYM_ID, EnvConfig, RadiolocationEnv, __version__

    assert GYM_ID == "bearingrl/Radiolocation-v0"
    assert isinstance(__version__, str)
    assert EnvConfig().n_particles == 2000
    assert RadiolocationEnv.__name__ == "RadiolocationEnv"


def test_sim_does_not_import_torchrl():
    code = "import sys, bearingrl.sim; assert 'torchrl' not in sys.modules, 'bearingrl.sim imported torchrl'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_wheel_ships_every_package_file_and_runs_from_a_fresh_environment(tmp_path):
    """Build the wheel, check it holds every file git tracks under bearingrl/, install it into a
    fresh virtual environment (its dependencies from this one's site-packages through a path
    file, so the source tree's editable install is not seen), and run from a folder away from
    the source: ``train dqn --check``, ``sweep --config dqn_seeds --check`` and a two-episode
    ``compare`` with a ``pretrained:`` policy."""
    import os
    import sysconfig
    import zipfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    # nothing of the caller's PYTHONPATH: with the source on it, pip would call the wheel installed
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OMP_NUM_THREADS="1", WANDB_MODE="disabled")
    wheels = tmp_path / "wheels"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels)]
    subprocess.run([*build, str(root)], check=True, capture_output=True, cwd=tmp_path, env=env)
    (wheel,) = wheels.glob("bearingrl-*.whl")
    shipped = set(zipfile.ZipFile(wheel).namelist())
    tracked = subprocess.run(["git", "ls-files", "bearingrl"], cwd=root, capture_output=True, text=True)
    if tracked.returncode == 0 and tracked.stdout:  # a git checkout: every tracked package file ships
        missing = [p for p in tracked.stdout.split() if p not in shipped]
        assert not missing, f"the wheel lacks {missing}"
    fresh = tmp_path / "fresh"
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run([base, "-m", "venv", "--without-pip", str(fresh)], check=True)
    python = fresh / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    (Path(purelib) / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
        check=True,
        capture_output=True,
        env=env,
    )
    away = tmp_path / "elsewhere"
    away.mkdir()

    # the console script once; the other commands in one interpreter (torch is imported once)
    done = subprocess.run([str(fresh / "bin" / "bearingrl"), "train", "dqn", "--check"], cwd=away, env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, f"bearingrl train dqn --check:\n{done.stderr[-3000:]}"
    commands = [
        ["sweep", "--config", "dqn_seeds", "--check", "--out", str(away / "sweeps")],
        ["compare", "--episodes", "2", "--policies", "pretrained:sac_entropy_shield_avg5", "--no-figures",
         "--latency-batches", "", "--out", str(away / "compare")],
    ]  # fmt: skip
    script = (
        "import sys, bearingrl; from bearingrl.cli import main; print(bearingrl.__file__)\n"
        f"for argv in {commands!r}:\n"
        "    status = main(argv)\n"
        "    if status: sys.exit(f'bearingrl {argv[0]}: status {status}')\n"
    )
    done = subprocess.run([str(python), "-c", script], cwd=away, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.splitlines()[0].startswith(str(fresh)), done.stdout  # not the source tree
    assert (away / "compare" / "table.md").is_file()
