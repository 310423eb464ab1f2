"""The TorchRL environment (docs/model.md, section 6): specs, partial resets, seeding, truncation."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from bearingrl import EnvConfig, RadiolocationEnv

SMALL = dict(n_particles=64, bins=20, obs_bins=10)


def _actions(env: RadiolocationEnv, steps: int, seed: int) -> list[torch.Tensor]:
    """A fixed, seeded action sequence (independent of torch's global RNG)."""
    gen = torch.Generator().manual_seed(seed)
    if env.config.action_space == "discrete":
        return [torch.randint(0, env.config.n_actions, env.batch_size, generator=gen) for _ in range(steps)]
    return [torch.rand(*env.batch_size, 2, generator=gen) * 2.4 - 1.2 for _ in range(steps)]


def _rollout(env: RadiolocationEnv, actions: list[torch.Tensor]) -> TensorDict:
    td = env.reset()
    frames = [td.clone()]
    for a in actions:
        td = env.step(td.set("action", a))["next"]
        frames.append(td.clone().set("action", a))
    frames[0].set("action", torch.zeros_like(actions[0]))
    frames[0]["reward"] = torch.zeros_like(frames[1]["reward"])
    return torch.stack(frames, dim=-1 if env.batch_size else 0)


@pytest.mark.parametrize("batch_size", [(), (1,), (8,)], ids=["unbatched", "B1", "B8"])
@pytest.mark.parametrize("action_space", ["discrete", "continuous"])
@pytest.mark.parametrize("emit_state", [False, True], ids=["plain", "emit_state"])
def test_check_env_specs_passes(batch_size, action_space, emit_state):
    env = RadiolocationEnv(
        EnvConfig(action_space=action_space, **SMALL), batch_size=batch_size, seed=0, emit_state=emit_state
    )
    check_env_specs(env, seed=1)
    td = env.rollout(3)
    assert td.batch_size == (*batch_size, 3)
    assert td["next", "belief"].shape == (*batch_size, 3, 10, 10)
    assert td["next", "seeker"].shape == (*batch_size, 3, 4)
    has_state = ("next", "state", "particles") in td.keys(True)
    assert has_state == emit_state


def test_observation_and_metric_keys_have_the_documented_shapes_and_dtypes():
    cfg = EnvConfig(n_particles=100)
    env = RadiolocationEnv(cfg, batch_size=[3], seed=0, emit_state=True)
    td = env.reset()
    nxt = env.step(td.set("action", torch.zeros(3, dtype=torch.int64)))["next"]
    assert nxt["belief"].shape == (3, cfg.obs_bins, cfg.obs_bins)
    torch.testing.assert_close(nxt["belief"].sum((-1, -2)), torch.ones(3), atol=1e-4, rtol=0)
    for k in ("entropy", "tracking", "collision"):
        assert nxt["reward_terms", k].shape == (3, 1) and nxt["reward_terms", k].dtype == torch.float32
    assert nxt["info", "tracking_error"].shape == (3, 1)
    assert nxt["info", "near_collision"].dtype == torch.bool
    assert nxt["reward"].shape == (3, 1)
    assert nxt["state", "particles"].shape == (3, 100, 4)
    assert nxt["state", "weights"].shape == (3, 100)
    assert nxt["state", "target"].shape == (3, 4) and nxt["state", "seeker"].shape == (3, 3)
    s = nxt["seeker"]
    torch.testing.assert_close(s[:, 2] ** 2 + s[:, 3] ** 2, torch.ones(3))


@pytest.mark.parametrize("backend", ["eager", "fused"])
def test_step_keys_are_the_documented_functions_of_the_state(backend):
    """Every small key (views of one per-step table) is what docs/model.md (sections 5-6) says it is, on the
    reference and on the fused kernel that writes the table itself, with non-unit lambdas."""
    if backend == "fused":
        pytest.importorskip("numba")
    cfg = EnvConfig(backend=backend, lambda_entropy=0.5, lambda_tracking=2.0, lambda_collision=3.0, **SMALL)
    env = RadiolocationEnv(cfg, batch_size=[6], seed=3, emit_state=True)
    td = env.reset()
    size, diag = cfg.domain_size_m, cfg.domain_size_m * 2.0**0.5
    for actions in _actions(env, 5, seed=4):
        td = env.step(td.set("action", actions))["next"]
        raw = td["state", "seeker"]
        expected_seeker = torch.stack((raw[:, 0] / size, raw[:, 1] / size, raw[:, 2].sin(), raw[:, 2].cos()), -1)
        torch.testing.assert_close(td["seeker"], expected_seeker, atol=1e-6, rtol=0)
        h, e, c = (td["reward_terms", k] for k in ("entropy", "tracking", "collision"))
        torch.testing.assert_close(td["reward"], 0.5 * h + 2.0 * e + 3.0 * c, atol=1e-5, rtol=0)
        torch.testing.assert_close(td["info", "entropy_norm"], h, atol=0, rtol=0)
        err = td["info", "tracking_error"]
        mean = (td["state", "particles"][..., :2] * td["state", "weights"][..., None]).sum(-2)
        torch.testing.assert_close(err[:, 0], (mean - td["state", "target"][:, :2]).norm(dim=-1), atol=1e-3, rtol=1e-4)
        torch.testing.assert_close(e, (1.0 - err / diag).clamp(0.0, 1.0), atol=1e-6, rtol=0)
        near = (td["state", "target"][:, :2] - raw[:, :2]).norm(dim=-1) < cfg.safe_distance_m
        assert torch.equal(td["info", "near_collision"][:, 0], near)
        # views of one table, but no key shares memory with another
        ptrs = [td[k].data_ptr() for k in (("reward_terms", "entropy"), ("info", "entropy_norm"), "reward")]
        assert len(set(ptrs)) == 3


@pytest.mark.parametrize("dtype", [torch.int64, torch.int32, torch.uint8])
@pytest.mark.parametrize("shape", ["B", "B1"])
def test_every_discrete_action_moves_the_seeker_by_its_table_velocity(dtype, shape):
    """The CPU lookup (numpy) gives ``action_to_velocity`` for every action index and dtype."""
    cfg = EnvConfig(seeker_start=(100.0, 100.0, 0.0), **SMALL)
    n = cfg.n_actions
    env = RadiolocationEnv(cfg, batch_size=[n], seed=0, emit_state=True)
    td = env.reset()
    actions = torch.arange(n).to(dtype)
    start = td["state", "seeker"][:, :2].clone()
    td = env.step(td.set("action", actions if shape == "B" else actions[:, None]))["next"]
    moved = td["state", "seeker"][:, :2] - start
    expected = env.action_to_velocity(torch.arange(n)) * cfg.dt_s
    torch.testing.assert_close(moved, expected, atol=1e-4, rtol=0)


def test_partial_reset_changes_only_the_masked_rows():
    env = RadiolocationEnv(EnvConfig(**SMALL), batch_size=[4], seed=0, emit_state=True)
    td = env.reset()
    for a in _actions(env, 3, seed=1):
        td = env.step(td.set("action", a))["next"]
    before = td.clone()
    state_before = env.sim_state
    mask = torch.tensor([[True], [False], [True], [False]])
    # as in a rollout, the running tensordict carries the current values of the kept rows
    after = env.reset(td.clone().set("_reset", mask))
    keep, redo = ~mask[:, 0], mask[:, 0]
    keys = ("belief", "seeker", ("state", "particles"), ("state", "target"), ("state", "seeker"))
    keys += tuple(("reward_terms", k) for k in ("entropy", "tracking", "collision"))
    for key in keys:
        assert (after[key][keep] == before[key][keep]).all(), key
        assert not torch.equal(after[key][redo], before[key][redo]), key
    st = env.sim_state
    assert torch.equal(st.particles[:, keep], state_before.particles[:, keep])
    assert torch.equal(st.target[keep], state_before.target[keep])
    assert env.step_counts.tolist() == [0, 3, 0, 3]
    assert not after["done"].any()


def test_partial_reset_restarts_the_horizon_only_for_the_masked_rows():
    horizon = 5
    env = RadiolocationEnv(EnvConfig(horizon=horizon, **SMALL), batch_size=[2], seed=0)
    td = env.reset()
    zero = torch.zeros(2, dtype=torch.int64)
    for _ in range(3):
        td = env.step(td.set("action", zero))["next"]
    td = env.reset(td.set("_reset", torch.tensor([[True], [False]])))
    truncs = []
    for _ in range(2 + horizon):
        td = env.step(td.set("action", zero))["next"]
        truncs.append(td["truncated"][:, 0].tolist())
    # row 1 reaches its horizon after 2 more steps (5 in all); row 0 restarted and needs 5
    assert [t[1] for t in truncs][:2] == [False, True]
    assert [t[0] for t in truncs] == [False] * 4 + [True] * 3


def test_same_seed_gives_identical_rollouts_and_a_different_seed_does_not():
    cfg = EnvConfig(n_particles=200, sensor="bearing")
    a = _rollout(RadiolocationEnv(cfg, batch_size=[3], seed=123, emit_state=True), _actions_for(cfg, [3], 15))
    b = _rollout(RadiolocationEnv(cfg, batch_size=[3], seed=123, emit_state=True), _actions_for(cfg, [3], 15))
    c = _rollout(RadiolocationEnv(cfg, batch_size=[3], seed=124, emit_state=True), _actions_for(cfg, [3], 15))
    assert (a == b).all()
    assert not torch.equal(a["state", "particles"], c["state", "particles"])


def _actions_for(cfg, batch, steps):
    gen = torch.Generator().manual_seed(99)
    return [torch.randint(0, cfg.n_actions, batch, generator=gen) for _ in range(steps)]


def test_set_seed_makes_a_used_env_reproduce_its_first_episode():
    env = RadiolocationEnv(EnvConfig(action_space="continuous", **SMALL), batch_size=[2], seed=5)
    actions = _actions(env, 6, seed=0)
    env.set_seed(42)
    first = _rollout(env, actions)
    env.set_seed(42)
    second = _rollout(env, actions)
    assert (first == second).all()


def test_rollout_without_policy_is_reproducible_with_the_global_seed_for_actions():
    def run():
        torch.manual_seed(0)  # rollout() without a policy draws actions from the global RNG
        env = RadiolocationEnv(EnvConfig(**SMALL), batch_size=[2], seed=7)
        return env.rollout(10)

    assert (run() == run()).all()


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_truncation_at_the_horizon_never_sets_terminated(batch_size):
    horizon = 7
    env = RadiolocationEnv(EnvConfig(horizon=horizon, **SMALL), batch_size=batch_size, seed=0)
    td = env.rollout(3 * horizon, break_when_any_done=False)  # auto-resets after each episode
    done, term, trunc = (td["next", k][..., 0] for k in ("done", "terminated", "truncated"))
    assert not term.any()
    assert torch.equal(done, trunc)
    expected = torch.zeros(3 * horizon, dtype=torch.bool)
    expected[horizon - 1 :: horizon] = True
    assert torch.equal(trunc.reshape(-1, 3 * horizon), expected.expand(trunc.reshape(-1, 3 * horizon).shape))


def test_rollout_stops_at_the_horizon_by_default():
    env = RadiolocationEnv(EnvConfig(horizon=4, **SMALL), batch_size=[2], seed=0)
    td = env.rollout(100)
    assert td.shape == (2, 4)
    assert td["next", "truncated"][:, -1].all() and not td["next", "truncated"][:, :-1].any()


def test_env_seed_none_and_default_config_construct():
    env = RadiolocationEnv(seed=None)
    assert env.config == EnvConfig()
    assert env.batch_size == torch.Size([])
    assert env.action_spec.n == 25


def test_stepping_before_reset_raises_a_clear_error():
    env = RadiolocationEnv(EnvConfig(**SMALL), batch_size=[1], seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(TensorDict({"action": torch.zeros(1, dtype=torch.int64)}, batch_size=[1]))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.cuda
def test_env_runs_on_cuda_and_matches_specs():
    env = RadiolocationEnv(EnvConfig(**SMALL), batch_size=[4], device="cuda", seed=0, emit_state=True)
    check_env_specs(env)
    td = env.rollout(5)
    assert td.device.type == "cuda"


def test_a_resume_snapshot_round_trip_continues_an_episode_exactly():
    """get_resume_snapshot / restore_resume_snapshot (used by checkpoints) continue bit-identically."""
    from bearingrl import EnvConfig, RadiolocationEnv

    cfg = EnvConfig(n_particles=300)
    env = RadiolocationEnv(cfg, batch_size=[3], seed=5)
    assert not env.is_reset
    td = env.reset()
    assert env.is_reset
    actions = [torch.tensor([k, (k + 7) % 25, 24]) for k in range(8)]
    for a in actions[:5]:
        td = env.step(td.set("action", a))["next"]
    saved = env.get_resume_snapshot()
    expected = []
    for a in actions[5:]:
        td = env.step(td.set("action", a))["next"]
        expected.append(td["belief"].clone())
    other = RadiolocationEnv(cfg, batch_size=[3], seed=99)
    td2 = other.reset()
    other.restore_resume_snapshot(saved)
    for a, want in zip(actions[5:], expected):
        td2 = other.step(td2.set("action", a))["next"]
        assert torch.equal(td2["belief"], want)
    with pytest.raises(ValueError, match="particles of shape"):
        RadiolocationEnv(EnvConfig(n_particles=100), batch_size=[3]).restore_resume_snapshot(saved)


def test_unchecked_tensordict_builder_equals_the_checked_constructor():
    from bearingrl._compat import new_tensordict

    source = {"a": torch.arange(6.0).view(3, 2), "nested": {"b": torch.ones(3, 1), "c": torch.zeros(3, 4, 4)}}
    fast = new_tensordict(source, torch.Size([3]), torch.device("cpu"))
    slow = TensorDict(source, batch_size=[3], device="cpu")
    assert fast.batch_size == slow.batch_size and fast.device == slow.device
    assert fast["nested"].batch_size == slow["nested"].batch_size and fast["nested"].device == slow["nested"].device
    assert set(fast.keys(True, True)) == set(slow.keys(True, True))
    assert (fast == slow).all()
