"""The gymnasium adapter: registration, checkers for every option, seeding, actions, rendering."""

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import bearingrl
from bearingrl.config import EnvConfig
from bearingrl.envs import RadiolocationEnv
from bearingrl.envs.transforms import REWARD_TRANSFORMS

SMALL = dict(n_particles=64, bins=20, obs_bins=10, horizon=10)

OPTION_SETS = {
    "default": {},
    "mean_cov": dict(mean_cov=True),
    "egocentric": dict(egocentric=True),
    "frame_stack": dict(frame_stack=3),
    "all_features": dict(mean_cov=True, egocentric=True, frame_stack=2),
    "flat": dict(flatten=True),
    "flat_all_features": dict(mean_cov=True, egocentric=True, frame_stack=2, flatten=True),
    "features_only_flat": dict(mean_cov=True, belief_grid=False, flatten=True),
    "features_only_stacked": dict(mean_cov=True, belief_grid=False, frame_stack=3),
    "centred": dict(reward_loc=2.5, reward_scale=2.0),
    "continuous_flat": dict(action_space="continuous", mean_cov=True, flatten=True),
    **{f"reward_{name}": dict(reward=name) for name in REWARD_TRANSFORMS},
    "potential_on_belief_only": dict(
        reward="potential", reward_params=dict(gamma=0.9, base="belief_only"), reward_loc=1.0
    ),
}


def make(**options):
    return gymnasium.make(bearingrl.GYM_ID, **{**SMALL, **options})


def run_checker(checker, env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        checker(env)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("name", sorted(OPTION_SETS))
def test_gymnasium_env_checker_passes_for_every_option_set(name):
    env = make(**OPTION_SETS[name])
    # check_env reports soft problems as warnings ("WARN: ..."); there must be none
    messages = run_checker(lambda e: check_env(e, skip_render_check=True), env.unwrapped)
    assert not messages, messages
    env.close()


@pytest.mark.parametrize("name", sorted(OPTION_SETS))
def test_stable_baselines3_env_checker_passes_for_every_option_set(name):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    options = OPTION_SETS[name]
    env = make(**options)
    messages = run_checker(sb3_check_env, env.unwrapped)  # raises on a real violation
    flat = options.get("flatten", False) or isinstance(env.observation_space, gymnasium.spaces.Box)
    if flat:
        assert not messages, messages
    else:
        # a Dict holding the (m, m) or (K, m, m) grid draws SB3's advice about image-like entries only
        assert all("image" in m or "unconventional shape" in m for m in messages), messages


@pytest.mark.parametrize("action_space", ["discrete", "continuous"])
def test_default_spaces_match_the_documented_layout(action_space):
    env = make(action_space=action_space)
    obs_space = env.observation_space
    assert isinstance(obs_space, gymnasium.spaces.Dict)
    assert obs_space["belief"].shape == (10, 10) and obs_space["seeker"].shape == (4,)
    if action_space == "discrete":
        assert env.action_space == gymnasium.spaces.Discrete(25)
    else:
        assert env.action_space.shape == (2,)
        assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)


def test_observation_space_follows_the_feature_options():
    space = make(mean_cov=True, egocentric=True, frame_stack=3).observation_space
    assert set(space.spaces) == {"belief_ego", "seeker", "belief_features"}
    assert space["belief_ego"].shape == (3, 10, 10)
    assert space["seeker"].shape == (12,) and space["belief_features"].shape == (33,)
    assert np.all(space["belief_ego"].low == 0) and np.all(space["belief_ego"].high == 1)
    assert np.all(space["belief_features"].high >= np.finfo(np.float32).max)  # unbounded, as in TorchRL
    only = make(mean_cov=True, belief_grid=False, flatten=True).observation_space
    assert isinstance(only, gymnasium.spaces.Box) and only.shape == (4 + 11,)


def test_flat_observation_is_the_dict_observation_concatenated():
    options = dict(mean_cov=True, frame_stack=2)
    dict_env, flat_env = make(**options), make(flatten=True, **options)
    obs_d, _ = dict_env.reset(seed=5)
    obs_f, _ = flat_env.reset(seed=5)
    for t in range(4):
        keys = ["belief", "seeker", "belief_features"]  # the documented order: grid, then vectors
        expected = np.concatenate([obs_d[k].reshape(-1) for k in keys])
        np.testing.assert_array_equal(obs_f, expected)
        assert flat_env.observation_space.contains(obs_f)
        obs_d, *_ = dict_env.step(t)
        obs_f, *_ = flat_env.step(t)


def test_reward_centring_and_scaling_apply_to_the_env_reward():
    plain, centred = make(), make(reward_loc=2.5, reward_scale=4.0)
    plain.reset(seed=2)
    centred.reset(seed=2)
    for t in range(5):
        _, r, *_, info = plain.step(t)
        _, rc, *_, info_c = centred.step(t)
        assert rc == pytest.approx((r - 2.5) * 4.0, rel=1e-5, abs=1e-5)
        assert info_c["reward_raw"] == pytest.approx(r, rel=1e-6)  # the default lambdas are 1, 1, 1


def test_a_named_shaping_replaces_the_reward():
    env = make(reward="belief_only", reward_params=dict(l1=2.0, l3=0.5))
    env.reset(seed=0)
    for t in range(3):
        _, r, *_, info = env.step(t)
        assert r == pytest.approx(2.0 * info["reward_entropy"] + 0.5 * info["reward_collision"], rel=1e-5)


@pytest.mark.parametrize(
    "options, field",
    [
        (dict(bogus=1), "bogus"),
        (dict(reward="nonee"), "reward"),
        (dict(reward="weighted", reward_params=dict(bogus=1)), "bogus"),
        (dict(reward_scale=0.0), "reward_scale"),
        (dict(reward_loc=float("nan")), "reward_loc"),
        (dict(frame_stack=0), "frame_stack"),
        (dict(mean_cov="yes"), "mean_cov"),
        (dict(flatten=1), "flatten"),
        (dict(belief_grid=False), "belief_grid"),
        (dict(n_particles=0), "n_particles"),
        (dict(render_mode="ansi"), "render_mode"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
def test_bad_options_are_value_errors_naming_the_option(options, field):
    with pytest.raises(ValueError, match=field):
        make(**options)


# --------------------------------------------------------------------------- seeding


def first_observations(env, n=3, **reset_kw):
    obs, _ = env.reset(**reset_kw)
    out = [obs["belief"].copy()]
    for t in range(n):
        obs, *_ = env.step(t)
        out.append(obs["belief"].copy())
    return np.stack(out)


def test_reset_with_a_seed_is_reproducible_and_returns_plain_python_types():
    env = make()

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
    c, _ = episode(4)
    np.testing.assert_array_equal(a, b)
    assert ra == rb
    assert not np.array_equal(a, c)


def test_unseeded_envs_play_different_episodes():
    a, b = first_observations(make()), first_observations(make())
    assert not np.array_equal(a, b)


def test_unseeded_resets_draw_from_np_random():
    env = make()
    env.reset(seed=11)
    second = first_observations(env)  # an unseeded reset after a seeded one
    env.reset(seed=11)
    again = first_observations(env)
    np.testing.assert_array_equal(second, again)  # the stream is np_random's, seeded by 11
    env.reset(seed=11)
    first_observations(env)
    third = first_observations(env)
    assert not np.array_equal(second, third)  # and it moves on at every reset


def test_make_vec_sync_of_unseeded_envs_starts_different_episodes():
    envs = gymnasium.make_vec(bearingrl.GYM_ID, num_envs=4, vectorization_mode="sync", **SMALL)
    obs, _ = envs.reset()
    beliefs = obs["belief"].reshape(4, -1)
    assert len({row.tobytes() for row in beliefs}) == 4


# --------------------------------------------------------------------------- actions


def torchrl_message(action: torch.Tensor, **config) -> str:
    env = RadiolocationEnv(EnvConfig(**{**SMALL, **config}), batch_size=())
    td = env.reset()
    td["action"] = action
    with pytest.raises(ValueError) as err:
        env.step(td)
    return str(err.value)


@pytest.mark.parametrize(
    "action, equivalent",
    [
        (3.7, torch.tensor(3.7, dtype=torch.float64)),
        (3.0, torch.tensor(3.0, dtype=torch.float64)),
        (True, torch.tensor(True)),
        (np.float32(2.0), torch.tensor(2.0)),
        (25, torch.tensor(25)),
        (-1, torch.tensor(-1)),
        (np.array([1, 2]), torch.tensor([1, 2])),
    ],
)
def test_discrete_actions_follow_the_torchrl_rules_and_messages(action, equivalent):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError) as err:
        env.step(action)
    assert str(err.value) == torchrl_message(equivalent)


@pytest.mark.parametrize("action", ["3", None, object()])
def test_discrete_actions_that_are_not_numbers_are_refused_in_the_same_words(action):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer tensor of shape \[\], got"):
        env.step(action)


@pytest.mark.parametrize("action", [3, np.int64(3), np.array(3), np.array([3]), np.uint8(3)])
def test_integer_actions_of_any_integer_type_are_accepted(action):
    env = make()
    env.reset(seed=0)
    reference = make()
    reference.reset(seed=0)
    obs, r, *_ = env.step(action)
    obs_ref, r_ref, *_ = reference.step(3)
    np.testing.assert_array_equal(obs["seeker"], obs_ref["seeker"])
    assert r == r_ref


def test_continuous_actions_follow_the_torchrl_rules():
    env = make(action_space="continuous")
    env.reset(seed=0)
    obs, reward, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert env.observation_space.contains(obs) and np.isfinite(reward)
    env.step([0.5, 0.5])  # a list of floats is a (2,) action
    nan = np.array([np.nan, 0.0])
    with pytest.raises(ValueError) as err:
        env.step(nan)
    assert str(err.value) == torchrl_message(torch.tensor([np.nan, 0.0]), action_space="continuous")
    with pytest.raises(ValueError, match=r"action must have shape \[2\]"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="action must be a tensor of shape"):
        env.step("up")


# --------------------------------------------------------------------------- episode end


def test_spec_max_episode_steps_is_the_horizon_and_a_long_horizon_is_not_cut():
    assert make().spec.max_episode_steps == SMALL["horizon"]
    env = make(horizon=130)
    assert env.spec.max_episode_steps == 130
    env.reset(seed=0)
    truncated_at = [t for t in range(130) if env.step(24)[3]]
    assert truncated_at == [129]


def test_stepping_after_truncation_without_reset_is_a_clear_error():
    env = make().unwrapped
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for _ in range(SMALL["horizon"]):
        env.step(0)
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"truncated at the horizon \(10 steps\); call reset\(\)"):
        env.step(0)
    env.reset()
    env.step(0)  # a reset clears it


# --------------------------------------------------------------------------- rendering


def test_rgb_array_render_draws_the_state_and_changes_with_it():
    env = make(render_mode="rgb_array")
    assert env.metadata["render_fps"] > 0 and "rgb_array" in env.metadata["render_modes"]
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.std() > 0  # not a blank picture
    for t in range(3):
        env.step(t)
    later = env.render()
    assert later.shape == first.shape and not np.array_equal(first, later)


def test_render_without_a_mode_returns_none():
    env = make().unwrapped
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None


def test_record_video_writes_a_file(tmp_path):
    # RecordVideo writes mp4 with moviepy (in the dev extra)
    folder = tmp_path / "videos"
    env = make(render_mode="rgb_array", horizon=6)
    env = gymnasium.wrappers.RecordVideo(env, str(folder), episode_trigger=lambda i: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    videos = list(folder.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


# --------------------------------------------------------------------------- evaluation


def test_gym_policy_is_scored_on_the_same_episodes_as_a_torchrl_policy():
    from bearingrl.evaluation.evaluator import evaluate
    from bearingrl.evaluation.gym_policy import gym_policy

    class Null(torch.nn.Module):  # the null action, written straight into the TensorDict
        in_keys, out_keys = ["seeker"], ["action"]

        def forward(self, td):
            td.set("action", torch.full(td.batch_size, 24, dtype=torch.int64))
            return td

    config = EnvConfig(**SMALL)
    seen = []

    def null_from_observations(obs):  # what a gymnasium policy sees: the flat [B, 15] batch
        seen.append(obs.shape)
        return np.full(obs.shape[0], 24)

    options = dict(mean_cov=True, belief_grid=False, flatten=True)
    kw = dict(episodes=6, chunk_size=3, burn_in_steps=2, record_episode=False)
    ours = evaluate(gym_policy(null_from_observations, env_config=config, **options), config, **kw)
    reference = evaluate(Null(), config, **kw)
    assert seen[0] == (3, 15)
    error = "tracking_error_all_m"
    np.testing.assert_array_equal(ours.per_episode[error], reference.per_episode[error])
    moving = evaluate(gym_policy(lambda obs: np.zeros(obs.shape[0]), env_config=config, **options), config, **kw)
    assert not np.array_equal(moving.per_episode[error], reference.per_episode[error])


def test_the_doors_run_the_fused_kernels_where_they_can_and_the_reference_elsewhere(tmp_path):
    def backend(**options):
        env = gymnasium.make("bearingrl/Radiolocation-v0", **options)
        try:
            return env.unwrapped.config.backend
        finally:
            env.close()

    assert backend() == "fused" and backend(sensor="front_back") == "fused"
    assert backend(sensor="dir_omni") == "fused"  # the shipped pattern is on the kernels' 0.1 degree grid
    off_grid = {"pattern": str(tmp_path / "p.csv")}
    (tmp_path / "p.csv").write_text("angle_deg,gain_dbi\n0,3\n90.05,0\n180,-20\n270,0\n", encoding="utf-8")
    assert backend(sensor="dir_omni", sensor_params=off_grid) == "eager"  # no kernel: no fallback warning
    assert backend(randomize={"sigma_deg": [2.0, 8.0]}) == "eager"  # domain randomization runs eagerly
    assert backend(backend="compiled") == "compiled" and backend(backend="eager") == "eager"  # asked for
    vec = gymnasium.make_vec("bearingrl/Radiolocation-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.unwrapped.config.backend == "fused"
    vec.close()
