"""Stable-Baselines3 runs the paper's encoder on ``ccrl/Exploration-v0`` and learns with it."""

import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.preprocessing import preprocess_obs  # noqa: E402

import ccrl  # noqa: E402, F401  (registers the id)
from ccrl.agent.models import ConvMapEncoder  # noqa: E402
from ccrl.agent.sb3 import ExplorationExtractor, policy_kwargs  # noqa: E402
from ccrl.env.gym import ENV_ID  # noqa: E402


@pytest.fixture(autouse=True)
def log_into_the_test_directory(tmp_path, monkeypatch):
    # SB3's default logger makes an SB3-<date> directory under /tmp for every model.
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_extractor_sizes_itself_from_the_observation_space():
    env = gym.make(ENV_ID, map="tiny/box")
    extractor = ExplorationExtractor(env.observation_space, hidden_size=16)
    obs, _ = env.reset(seed=0)
    batch = {key: torch.as_tensor(value).unsqueeze(0).expand(5, *value.shape)
             for key, value in obs.items()}
    features = extractor(preprocess_obs(batch, env.observation_space))
    assert extractor.features_dim == 32 and features.shape == (5, 32)


def test_maps_are_scaled_once():
    env = gym.make(ENV_ID, map="tiny/box")
    obs, _ = env.reset(seed=0)
    maps = torch.as_tensor(obs["map_obs"]).unsqueeze(0)
    extractor = ExplorationExtractor(env.observation_space)
    sb3_input = preprocess_obs(maps, env.observation_space["map_obs"],
                               normalize_images=policy_kwargs()["normalize_images"])
    encoder = extractor.encoder.map_encoder
    assert isinstance(encoder, ConvMapEncoder)
    torch.testing.assert_close(encoder(sb3_input), encoder(maps))  # uint8: divided by 255 inside


def test_ppo_builds_and_predicts_on_the_env():
    env = gym.make(ENV_ID, map="tiny/box")
    model = PPO("MultiInputPolicy", env, policy_kwargs=policy_kwargs(), n_steps=16, batch_size=16,
                seed=0)
    assert isinstance(model.policy.features_extractor, ExplorationExtractor)
    assert model.policy.action_net.in_features == 64  # the paper's linear heads on 64 features
    model.learn(16)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))


def mean_final_explore_rate(choose, env_kwargs, seeds) -> float:
    env = gym.make(ENV_ID, **env_kwargs)
    rates = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(choose(env, obs))
            done = terminated or truncated
        rates.append(info["explore_rate"])
    return float(np.mean(rates))


@pytest.mark.slow
def test_ppo_learns_to_explore_better_than_random():
    env_kwargs = {"map": "tiny/box", "max_steps": 100}
    model = PPO("MultiInputPolicy", make_vec_env(ENV_ID, n_envs=4, seed=0, env_kwargs=env_kwargs),
                n_steps=128, batch_size=128, n_epochs=4, learning_rate=1e-3, ent_coef=0.01,
                policy_kwargs=policy_kwargs(), seed=0)
    seeds = range(1000, 1010)
    random = mean_final_explore_rate(lambda env, obs: int(env.action_space.sample()),
                                     env_kwargs, seeds)
    model.learn(15_000)
    trained = mean_final_explore_rate(lambda env, obs: int(model.predict(obs)[0]),
                                      env_kwargs, seeds)
    # Measured (seeds 1, 2): trained 0.91, 0.95 against random 0.71.
    assert trained > random + 0.1, (trained, random)
