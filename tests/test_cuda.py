"""The env and the simulator backends on CUDA (issue 5). Skipped where no CUDA device exists.

On CUDA the eager and compiled backends run as on CPU; the fused backend's kernels are CPU-only
(numba), so on CUDA it warns and runs the compiled backend instead.
"""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.sim import SimState, make_simulator
from bearingrl.sim.simulator import step_and_summarise

pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device"),
]


@pytest.mark.parametrize("backend", ["eager", "compiled"])
@pytest.mark.parametrize("extra", [{}, dict(sensor="front_back", ess_fraction=0.5, inject_fraction=0.02)])
def test_env_on_cuda_passes_check_env_specs_and_rolls_out(backend, extra):
    env = RadiolocationEnv(EnvConfig(n_particles=256, backend=backend, **extra), batch_size=[8], device="cuda")
    check_env_specs(env, seed=0)
    rollout = env.rollout(10, break_when_any_done=False)
    assert rollout.device.type == "cuda"
    assert rollout["next", "belief"].device.type == "cuda"
    assert torch.isfinite(rollout["next", "reward"]).all()
    assert env.sim_state.particles.device.type == "cuda"


def test_fused_backend_on_cuda_falls_back_to_compiled_with_a_warning():
    pytest.importorskip("numba")
    env = RadiolocationEnv(EnvConfig(n_particles=128, backend="fused"), batch_size=[4], device="cuda")
    env.reset()
    with pytest.warns(RuntimeWarning, match="CPU-only"):
        rollout = env.rollout(3, break_when_any_done=False)
    assert rollout["next", "reward"].device.type == "cuda"


def test_eager_step_on_cuda_matches_cpu_on_the_same_noise():
    """The same state and noise on both devices give the same step (float tolerance; a
    resampled particle may take a neighbouring ancestor where a CDF value moved by an ulp)."""
    sim = make_simulator(EnvConfig(n_particles=512))
    gen = torch.Generator().manual_seed(0)
    state = sim.initial_state(4, gen, "cpu")
    velocity = torch.tensor([[5.0, 0.0], [0.0, -5.0], [0.0, 0.0], [3.0, 4.0]])
    noise = sim.draw_noise(4, gen, "cpu")
    ref_state, ref_z, ref = step_and_summarise(state, velocity, noise, sim.params, sim.sensor)

    def cuda(x):
        return x.cuda() if isinstance(x, torch.Tensor) else x

    filter_noise = type(noise.filter)(*(cuda(v) for v in vars(noise.filter).values()))
    noise_cuda = type(noise)(cuda(noise.observation), filter_noise)
    state_cuda = SimState(*(cuda(v) for v in vars(state).values()))
    got_state, got_z, got = step_and_summarise(state_cuda, velocity.cuda(), noise_cuda, sim.params, sim.sensor)
    torch.testing.assert_close(got_state.seeker.cpu(), ref_state.seeker, atol=1e-4, rtol=0)
    torch.testing.assert_close(got_z.cpu(), ref_z, atol=1e-4, rtol=0)
    moved = ~torch.isclose(got_state.particles.cpu(), ref_state.particles, atol=1e-3, rtol=0).all(0)
    assert moved.float().mean() < 0.01
    torch.testing.assert_close(got.entropy_norm.cpu(), ref.entropy_norm, atol=0.01, rtol=0)


def test_greedy_planner_on_cuda_picks_valid_actions():
    greedy = pytest.importorskip("bearingrl.policies.greedy")
    cfg = EnvConfig(n_particles=256)
    env = RadiolocationEnv(cfg, batch_size=[4], device="cuda", emit_state=True)
    policy = greedy.GreedyPolicy(cfg, samples=2, device="cuda")
    rollout = env.rollout(3, policy, break_when_any_done=False)
    actions = rollout["action"]
    assert actions.device.type == "cuda"
    assert ((actions >= 0) & (actions < cfg.n_actions)).all()


def check_training_on(device: str, algo: str, run_dir) -> None:
    """Three collector iterations of the tiny training config on ``device``: the networks live
    there and the updates give finite losses. (A plain function, so it can be checked on CPU.)"""
    from train_utils import radio_config, run_iterations

    from bearingrl.training.trainer import OffPolicyTrainer

    trainer = OffPolicyTrainer(radio_config(algo, run_dir, f"device={device}"))
    try:
        metrics = run_iterations(trainer, 3)
        assert trainer.algo.num_updates > 0
        params = list(trainer.algo.loss.parameters())
        assert params and all(p.device.type == torch.device(device).type for p in params)
        losses = [v for m in metrics for k, v in m.items() if k.startswith("loss/")]
        assert losses and all(torch.isfinite(torch.tensor(v)) for v in losses)
    finally:
        trainer.close()


@pytest.mark.parametrize("algo", ["dqn", "td3"])
def test_training_runs_on_cuda_unchanged(algo, tmp_path):
    """The same trainer and config with ``device=cuda``."""
    check_training_on("cuda", algo, tmp_path)
