"""The batched gymnasium VectorEnv (vector_entry_point): the VectorEnv contract as gymnasium's
own SyncVectorEnv keeps it (gymnasium 1.4 ships no vector env checker), autoreset modes,
seeding and partial resets."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import bearingrl

SMALL = dict(n_particles=64, bins=20, obs_bins=10, horizon=3)
B = 4


def make_vec(num_envs=B, **options):
    return gymnasium.make_vec(
        bearingrl.GYM_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **{**SMALL, **options}
    )


def make_sync(num_envs=B, **options):
    return gymnasium.make_vec(bearingrl.GYM_ID, num_envs=num_envs, vectorization_mode="sync", **{**SMALL, **options})


@pytest.mark.parametrize(
    "options", [{}, dict(mean_cov=True, frame_stack=2), dict(mean_cov=True, belief_grid=False, flatten=True)]
)
def test_make_vec_builds_the_batched_env_without_warnings_and_with_syncs_spaces(options):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = make_vec(**options)
    assert not [str(w.message) for w in caught]
    assert type(env.unwrapped).__name__ == "RadiolocationVectorEnv"
    assert isinstance(env.metadata["autoreset_mode"], AutoresetMode)
    sync = make_sync(**options)
    assert env.single_observation_space == sync.single_observation_space
    assert env.observation_space == batch_space(env.single_observation_space, B) == sync.observation_space
    assert env.single_action_space == sync.single_action_space and env.action_space == sync.action_space
    assert env.spec.max_episode_steps == SMALL["horizon"] and env.num_envs == B


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
def test_step_returns_what_sync_vector_env_returns_in_every_autoreset_mode(mode):
    env, sync = make_vec(autoreset_mode=mode), make_sync(vector_kwargs=dict(autoreset_mode=mode))
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    obs_s, info_s = sync.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(info) == set(info_s)
    for t in range(2 * SMALL["horizon"] + 2):
        actions = env.action_space.sample()
        if mode == "Disabled" and t > 0 and t % SMALL["horizon"] == 0:
            mask = np.ones(B, dtype=bool)
            env.reset(options={"reset_mask": mask})
            sync.reset(options={"reset_mask": mask})
        out, out_s = env.step(actions), sync.step(actions)
        obs, reward, terminated, truncated, info = out
        assert env.observation_space.contains(obs)
        for mine, theirs in zip(out[1:4], out_s[1:4]):
            assert mine.shape == theirs.shape == (B,) and mine.dtype == theirs.dtype
        # the same episode structure: both truncate, and both restart, on the same steps
        np.testing.assert_array_equal(truncated, out_s[3])
        np.testing.assert_array_equal(reward == 0, out_s[1] == 0)
        assert set(info) == set(out_s[4]), (t, sorted(info), sorted(out_s[4]))
        for key in info:
            if key.startswith("_"):
                np.testing.assert_array_equal(info[key], out_s[4][key])
        if "final_obs" in info:
            assert all(env.single_observation_space.contains(o) for o in info["final_obs"][info["_final_obs"]])


def test_disabled_autoreset_needs_a_masked_reset_and_resets_only_those_rows():
    env = make_vec(autoreset_mode="Disabled", mean_cov=True, frame_stack=2)
    obs0, _ = env.reset(seed=3)
    for _ in range(SMALL["horizon"]):
        obs, *_ = env.step(np.zeros(B, dtype=np.int64))
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset_mask"):
        env.step(np.zeros(B, dtype=np.int64))
    mask = np.array([True, False, True, False])
    fresh, info = env.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(info["_tracking_error"], mask)
    # the kept rows carry their stacked frames on; the reset rows restart them (both frames equal)
    np.testing.assert_array_equal(fresh["seeker"][~mask], obs["seeker"][~mask])
    assert np.array_equal(fresh["seeker"][mask][:, :4], fresh["seeker"][mask][:, 4:])
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(B, dtype=np.int64))  # rows 1 and 3 still ended
    env.reset(options={"reset_mask": ~mask})
    env.step(np.zeros(B, dtype=np.int64))


def test_next_step_autoreset_restarts_only_the_ended_rows():
    env = make_vec(autoreset_mode="NextStep")
    env.reset(seed=1)
    env.step(np.zeros(B, dtype=np.int64))
    env.reset(options={"reset_mask": np.array([True, False, False, False])})  # row 0 runs one step behind
    for _ in range(SMALL["horizon"] - 1):
        *_, truncated, _ = env.step(np.zeros(B, dtype=np.int64))
    np.testing.assert_array_equal(truncated, [False, True, True, True])
    obs, reward, _, truncated, _ = env.step(np.zeros(B, dtype=np.int64))
    np.testing.assert_array_equal(truncated, [True, False, False, False])
    np.testing.assert_array_equal(reward[1:], 0.0)  # rows 1-3 restarted on this step
    assert reward[0] != 0.0
    assert env.observation_space.contains(obs)


def test_vector_env_of_one_plays_the_single_envs_episode():
    single = gymnasium.make(bearingrl.GYM_ID, **SMALL)
    vec = make_vec(num_envs=1)
    obs, _ = single.reset(seed=9)
    obs_v, _ = vec.reset(seed=9)
    for t in range(SMALL["horizon"]):
        np.testing.assert_allclose(obs_v["belief"][0], obs["belief"], atol=1e-6)
        np.testing.assert_allclose(obs_v["seeker"][0], obs["seeker"], atol=1e-6)
        obs, reward, *_ = single.step(t)
        obs_v, reward_v, *_ = vec.step(np.array([t]))
        assert reward_v[0] == pytest.approx(reward, abs=1e-5)


def test_seeding_unseeded_vector_envs_differ_and_a_seed_replays():
    a, b = make_vec(), make_vec()
    obs_a, _ = a.reset()
    obs_b, _ = b.reset()
    assert not np.array_equal(obs_a["belief"], obs_b["belief"])
    assert len({row.tobytes() for row in obs_a["belief"].reshape(B, -1)}) == B  # B different episodes
    first, _ = a.reset(seed=4)
    again, _ = b.reset(seed=4)
    np.testing.assert_array_equal(first["belief"], again["belief"])
    with pytest.raises(ValueError, match="seed must be an int or None"):
        a.reset(seed=[1, 2, 3, 4])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(autoreset_mode="Sometimes"), "autoreset_mode"),
        (dict(max_episode_steps=5), "max_episode_steps"),
        (dict(render_mode="rgb_array"), "render_mode"),
        (dict(frame_stack=99), "frame_stack"),
    ],
)
def test_bad_vector_options_are_value_errors_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        make_vec(**kwargs)


def test_discrete_actions_follow_the_torchrl_rules():
    env = make_vec()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer tensor of shape \[4\], got dtype"):
        env.step(np.full(B, 1.5))
    with pytest.raises(ValueError, match=r"action must be in \[0, 24\]"):
        env.step(np.full(B, 25))
    with pytest.raises(ValueError, match=r"action must have shape \[4\]"):
        env.step(np.zeros(3, dtype=np.int64))


def test_gymnasium_vector_wrappers_run_on_it():
    env = gymnasium.wrappers.vector.RecordEpisodeStatistics(make_vec(mean_cov=True, flatten=True))
    env = gymnasium.wrappers.vector.NormalizeObservation(env)
    env.reset(seed=0)
    episodes = 0
    for _ in range(2 * SMALL["horizon"] + 1):
        *_, info = env.step(env.action_space.sample())
        if "episode" in info:
            episodes += int(info["_episode"].sum())
            np.testing.assert_array_equal(info["episode"]["l"][info["_episode"]], SMALL["horizon"])
    assert episodes == 2 * B
