"""The gymnasium adapter (SPEC section 5): registration, env_checker, seeding, plain returns."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import bearingrl

SMALL = dict(n_particles=64, bins=20, obs_bins=10, horizon=10)


@pytest.mark.parametrize("action_space", ["discrete", "continuous"])
def test_gymnasium_env_checker_passes(action_space):
    env = gymnasium.make(bearingrl.GYM_ID, action_space=action_space, **SMALL)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    # check_env reports soft problems as warnings ("WARN: ..."); there must be none
    messages = [str(w.message) for w in caught]
    assert not messages, messages
    env.close()


@pytest.mark.parametrize("action_space", ["discrete", "continuous"])
def test_spaces_match_the_documented_layout(action_space):
    env = gymnasium.make(bearingrl.GYM_ID, action_space=action_space, **SMALL)
    obs_space = env.observation_space
    assert isinstance(obs_space, gymnasium.spaces.Dict)
    assert obs_space["belief"].shape == (10, 10) and obs_space["seeker"].shape == (4,)
    if action_space == "discrete":
        assert env.action_space == gymnasium.spaces.Discrete(25)
    else:
        assert env.action_space.shape == (2,)
        assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)


def test_reset_with_a_seed_is_reproducible_and_returns_plain_python_types():
    env = gymnasium.make(bearingrl.GYM_ID, **SMALL)

    def episode(seed):
        obs, info = env.reset(seed=seed)
        frames = [obs["belief"].copy()]
        rewards = []
        for t in range(SMALL["horizon"]):
            obs, reward, terminated, truncated, info = env.step(t % 25)
            assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
            assert terminated is False
            assert truncated is (t == SMALL["horizon"] - 1)
            assert isinstance(info["tracking_error"], float) and isinstance(info["near_collision"], bool)
            assert obs["belief"].dtype == np.float32 and obs["seeker"].dtype == np.float32
            frames.append(obs["belief"].copy())
            rewards.append(reward)
        return np.stack(frames), rewards

    a, ra = episode(3)
    b, rb = episode(3)
    c, rc = episode(4)
    np.testing.assert_array_equal(a, b)
    assert ra == rb
    assert not np.array_equal(a, c)


def test_continuous_numpy_action_is_accepted():
    env = gymnasium.make(bearingrl.GYM_ID, action_space="continuous", **SMALL)
    env.reset(seed=0)
    obs, reward, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert env.observation_space.contains(obs)
    assert np.isfinite(reward)


def test_config_errors_surface_as_value_errors_from_gymnasium_make():
    with pytest.raises(ValueError, match="n_particles"):
        gymnasium.make(bearingrl.GYM_ID, n_particles=0)
