"""The authors' released networks: bundled with their notice, every key mapped, the same
function as the authors' network, and ``paper:`` specs checked."""

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.envs.utils import RandomPolicy

import ccrl
from ccrl.agent.models import make_agent
from ccrl.agent.published import (
    ALGORITHMS,
    NETWORKS_DIR,
    SEEDS,
    PublishedSpecError,
    load_published_agent,
    network_path,
    parse_spec,
    published_state_dict,
)
from ccrl.env.builders import make_env
from ccrl.env.settings import EnvSettings

NETWORKS = [(algorithm, seed) for algorithm in ALGORITHMS for seed in SEEDS]


def test_the_networks_are_bundled_in_the_package_with_the_authors_notice():
    assert NETWORKS_DIR.resolve().is_relative_to(next(iter(ccrl.__path__)))
    assert all(network_path(*network).is_file() for network in NETWORKS)
    assert "MIT License" in (NETWORKS_DIR / "LICENSE").read_text()
    assert "BeamanLi/CCRL_Exploration" in (NETWORKS_DIR / "README.md").read_text()


@pytest.mark.parametrize("algorithm, seed", NETWORKS)
def test_every_key_of_every_network_maps_onto_ccrls_network(algorithm, seed):
    agent = make_agent()
    mapped = published_state_dict(algorithm, seed)
    assert set(mapped) == set(agent.state_dict())
    result = agent.load_state_dict(mapped, strict=False)
    assert (result.missing_keys, result.unexpected_keys) == ([], [])


def authors_network(weights: dict, map_obs: torch.Tensor, aux_obs: torch.Tensor):
    """The authors' network from their layout (published_networks/README.md), in torch's
    functional ops: ReLU before max-pool, as they wrote it. Returns (probabilities, value)."""
    x = map_obs.float() / 255
    x = F.max_pool2d(F.relu(F.conv2d(x, weights["map_layer.0.weight"],
                                     weights["map_layer.0.bias"], padding=2)), 2)
    x = F.max_pool2d(F.relu(F.conv2d(x, weights["map_layer.3.weight"],
                                     weights["map_layer.3.bias"])), 2)
    x = F.relu(F.linear(x.flatten(1), weights["map_layer.7.weight"], weights["map_layer.7.bias"]))
    s = F.relu(F.linear(aux_obs, weights["sensor_layer.0.weight"], weights["sensor_layer.0.bias"]))
    features = torch.cat([x, s], dim=-1)
    logits = F.linear(features, weights["actor_out.weight"], weights["actor_out.bias"])
    value = F.linear(features, weights["critic_out.weight"], weights["critic_out.bias"])
    return logits.softmax(-1), value


@pytest.fixture(scope="module")
def states():
    """States the networks were made for: a few random steps on a bundled map, with the
    paper's sampled lidar and agent mark."""
    env = make_env("paper/t1", 4, EnvSettings(lidar={"model": "sampled"}, agent_mark="paper"),
                   seed=0)
    torch.manual_seed(0)
    rollout = env.rollout(8, RandomPolicy(env.full_action_spec), break_when_any_done=False)
    return rollout["map_obs"].flatten(0, 1), rollout["aux_obs"].flatten(0, 1)


@pytest.mark.parametrize("algorithm, seed", [("ccppo", 11), ("cppo", 1), ("ppo", 90)])
def test_a_loaded_network_computes_the_authors_action_probabilities_and_value(
        algorithm, seed, states):
    map_obs, aux_obs = states
    weights = torch.load(network_path(algorithm, seed), weights_only=True, map_location="cpu")
    expected_probs, expected_value = authors_network(weights, map_obs, aux_obs)

    agent = load_published_agent(algorithm, seed)
    td = agent(TensorDict({"map_obs": map_obs, "aux_obs": aux_obs}, batch_size=[len(map_obs)]))
    torch.testing.assert_close(td["logits"].softmax(-1), expected_probs)
    torch.testing.assert_close(td["state_value"], expected_value)
    # Not a constant: the states lead the network to different choices.
    assert expected_probs.max(0).values.min() > 0.5 and expected_probs.std(0).max() > 0.1


def test_an_algorithm_alone_names_all_five_seeds_and_a_seed_names_one():
    assert parse_spec("paper:ccppo") == [("ccppo", seed) for seed in SEEDS]
    assert parse_spec("paper:ppo:30") == [("ppo", 30)]


@pytest.mark.parametrize("spec, choices", [
    ("paper:bogus", "paper:ccppo, paper:cppo, paper:ppo"),
    ("paper:", "paper:ccppo, paper:cppo, paper:ppo"),
    ("paper:ccppo:12", "1, 11, 30, 80, 90"),
    ("paper:cppo:x", "1, 11, 30, 80, 90"),
])
def test_a_spec_naming_no_network_is_a_one_line_error_naming_the_choices(spec, choices):
    with pytest.raises(PublishedSpecError) as error:
        parse_spec(spec)
    message = str(error.value)
    assert "\n" not in message and message.startswith(f"checkpoint={spec}:")
    assert choices in message
