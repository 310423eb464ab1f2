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
