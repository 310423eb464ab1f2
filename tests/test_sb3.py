"""stable-baselines3 on the gymnasium door: the package's SB3 VecEnv adapter over the batched
vector env (``bearingrl.envs.sb3``) reports episode ends as SB3 expects, and SB3's DQN trained
through it beats the random policy on the fixed evaluation episodes."""

import numpy as np
import pytest
from stable_baselines3 import DQN

from bearingrl.envs.sb3 import OPTIONS, RECIPE_FRAMES, RECIPES
from bearingrl.envs.sb3 import make_sb3_vec_env as make_sb3_vec
from bearingrl.evaluation.eval_set import load_eval_set
from bearingrl.evaluation.evaluator import evaluate
from bearingrl.evaluation.gym_policy import gym_policy
from bearingrl.stats.metrics import mean_ci


def test_the_adapter_reports_truncation_with_the_last_observation_and_starts_the_next_episode():
    small = dict(n_particles=64, bins=20, obs_bins=10, horizon=3)
    env = make_sb3_vec(4, **small, **OPTIONS)
    env.seed(7)
    first = env.reset()
    for t in range(small["horizon"]):
        env.step_async(np.full(4, t))
        obs, reward, done, infos = env.step_wait()
        assert obs.shape == (4, 15) and reward.dtype == np.float32
    assert done.all()
    for i in range(4):
        assert infos[i]["TimeLimit.truncated"] is True
        assert not np.array_equal(infos[i]["terminal_observation"], obs[i])  # the old episode's end
    assert not np.array_equal(obs, first)  # new episodes, from the same stream
    env.seed(7)
    np.testing.assert_array_equal(env.reset(), first)  # SB3's seed() replays the same starts


def _train_sb3_dqn(seed: int):
    # The package's recipe: 40k frames of 16 batched envs, about 35 s on a free core.
    env = make_sb3_vec(16, backend="fused", **OPTIONS)
    model = DQN("MlpPolicy", env, seed=seed, **RECIPES["dqn"])
    model.learn(total_timesteps=RECIPE_FRAMES["dqn"])
    return model, env


@pytest.mark.slow
def test_sb3_dqn_beats_random_on_the_fixed_episodes():
    # Two seeds, about 70 s on a free core (several minutes when the 2 cores are shared), hence
    # "slow". One seed is not enough: the run is deterministic on one machine, but the floats
    # differ between CPUs (docs/results.md, "Which CPU"), and one seed that learned on an Intel
    # Xeon (seed 0: trained 6.9 m, random 12.2 m, paired lower bound 3.8 m) barely learned on an
    # AMD EPYC (10.8 m against 12.4 m, bound -1.7 m), where seeds 1 and 2 gave bounds of 4.4 and
    # 3.7 m. The claim tested is about the training procedure, so the gain is averaged over the
    # seeds' policies, episode by episode.
    config = load_eval_set("v1").env
    key = "tracking_error_burn_in_m"
    random = evaluate("random", config, episodes=50).per_episode[key]
    trained = []
    for seed in (0, 1):
        model, env = _train_sb3_dqn(seed)
        trained.append(evaluate(gym_policy(model, env_config=config, **OPTIONS), config, episodes=50).per_episode[key])
    trained_mean = np.mean(trained, axis=0)
    # Every policy plays the same 50 episodes (same starts, same sensor noise), so the
    # per-episode gains are paired. The bound is the one-sided 95% Student-t lower bound of the
    # mean gain: a procedure whose policies are no better than random passes it with
    # probability <= 5%.
    gain = mean_ci(random - trained_mean, confidence=0.90)
    means = ", ".join(f"{t.mean():.2f}" for t in trained)
    assert gain.low > 0.0, f"trained {means} m, random {random.mean():.2f} m, gain {gain}"
