import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.envs import ExplorationType, set_exploration_type

from ccrl.agent.models import ActingPolicy, ConvMapEncoder, make_agent
from ccrl.cli.learner_bench import PlainActorCritic
from ccrl.env.transforms import rotate_state


def _state(*batch):
    return TensorDict(
        {
            "map_obs": torch.randint(0, 256, (*batch, 2, 24, 24), dtype=torch.uint8),
            "aux_obs": torch.rand(*batch, 32),
        },
        batch_size=list(batch),
    )


@pytest.mark.parametrize("batch", [(5,), (2, 4), (1, 4, 3)])
def test_agent_outputs_follow_any_leading_batch_shape(batch):
    td = make_agent()(_state(*batch))
    assert td["action"].shape == batch and td["action"].dtype == torch.long
    assert td["action_log_prob"].shape == batch
    assert td["logits"].shape == (*batch, 3)
    assert td["state_value"].shape == (*batch, 1)
    assert ((td["action"] >= 0) & (td["action"] < 3)).all()


def test_default_network_matches_the_papers_layers_and_size():
    agent = make_agent()
    encoder = agent.module[0].module
    convs = [m for m in encoder.modules() if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size, c.padding) for c in convs] == [
        (2, 8, (5, 5), (2, 2)), (8, 16, (3, 3), (0, 0))
    ]
    linears = [(m.in_features, m.out_features) for m in agent.modules() if isinstance(m, nn.Linear)]
    assert linears == [(400, 32), (32, 32), (64, 3), (64, 1)]
    assert sum(p.numel() for p in agent.parameters()) == 15724


def test_same_function_as_the_plain_pytorch_network():
    # Channels-last layout and pooling before ReLU must not change the network's function.
    agent, plain = make_agent(), PlainActorCritic()
    encoder = agent.module[0].module
    pairs = [
        (encoder.map_encoder.conv1, plain.map_encoder[0]),
        (encoder.map_encoder.conv2, plain.map_encoder[3]),
        (encoder.map_encoder.linear, plain.map_encoder[7]),
        (encoder.sensor_encoder.net[0], plain.sensor_encoder[0]),
        (agent.get_policy_head().module[0].module, plain.actor),
        (agent.get_value_head().module, plain.critic),
    ]
    with torch.no_grad():
        for ours, theirs in pairs:
            theirs.weight.copy_(ours.weight)
            theirs.bias.copy_(ours.bias)
        state = _state(16)
        td = agent(state)
        logits, value = plain(state["map_obs"], state["aux_obs"])
    torch.testing.assert_close(td["logits"], logits, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(td["state_value"].squeeze(-1), value, rtol=1e-5, atol=1e-5)


def test_uint8_maps_are_divided_by_255():
    encoder = ConvMapEncoder()
    maps = torch.randint(0, 256, (3, 2, 24, 24), dtype=torch.uint8)
    torch.testing.assert_close(encoder(maps), encoder(maps.float() / 255))


def test_orthogonal_init_with_the_papers_gains_and_zero_biases():
    agent = make_agent()
    actor = agent.get_policy_head().module[0].module
    critic = agent.get_value_head().module
    sensor = agent.module[0].module.sensor_encoder.net[0]
    torch.testing.assert_close(actor.weight @ actor.weight.T, 0.01**2 * torch.eye(3))
    torch.testing.assert_close(critic.weight.norm(), torch.tensor(1.0))
    torch.testing.assert_close(sensor.weight @ sensor.weight.T, 2 * torch.eye(32),
                               rtol=1e-4, atol=1e-4)
    assert all(not p.any() for name, p in agent.named_parameters() if name.endswith("bias"))


def test_channel_widths_and_hidden_size_are_configurable():
    agent = make_agent(channels=(4, 6), hidden_size=16)
    td = agent(_state(2))
    assert td["features"].shape == (2, 32)
    assert agent.module[0].module.map_encoder.linear.in_features == 6 * 5 * 5


class TinyMapEncoder(nn.Module):
    """A pluggable encoder for the test below: mean of each channel."""

    def __init__(self, map_shape, channels, hidden_size):
        super().__init__()
        self.linear = nn.Linear(map_shape[0], hidden_size)
        self.out_features = hidden_size

    def forward(self, map_obs):
        return self.linear(map_obs.float().mean((-1, -2)))


def test_other_encoders_plug_in_by_import_path():
    agent = make_agent(map_encoder=f"{__name__}:TinyMapEncoder", hidden_size=8)
    assert isinstance(agent.module[0].module.map_encoder, TinyMapEncoder)
    assert agent(_state(3))["features"].shape == (3, 16)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_rotated_features_from_rotated_filters_equal_features_of_rotated_maps(k):
    encoder = make_agent().module[0].module
    state = _state(6)
    rotated_map, rotated_aux = rotate_state(state["map_obs"], state["aux_obs"], k)
    expected = torch.cat([encoder(state["map_obs"], state["aux_obs"]),
                          encoder(rotated_map, rotated_aux)])
    paired = encoder.forward_with_rotation(state["map_obs"], state["aux_obs"], k)
    torch.testing.assert_close(paired, expected, rtol=1e-5, atol=1e-5)


def test_rotated_features_of_an_encoder_without_its_own_rotation():
    encoder = make_agent(map_encoder=f"{__name__}:TinyMapEncoder").module[0].module
    state = _state(4)
    rotated_map, rotated_aux = rotate_state(state["map_obs"], state["aux_obs"], 2)
    torch.testing.assert_close(
        encoder.forward_with_rotation(state["map_obs"], state["aux_obs"], 2),
        torch.cat([encoder(state["map_obs"], state["aux_obs"]), encoder(rotated_map, rotated_aux)]),
    )


def test_acting_policy_samples_the_agents_distribution():
    agent = make_agent()
    state = _state(64)
    td = ActingPolicy(agent)(state.clone())
    logits = agent(state.clone())["logits"]
    expected = logits.log_softmax(-1).gather(-1, td["action"].unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(td["action_log_prob"], expected)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = ActingPolicy(agent)(state.clone())["action"]
    assert torch.equal(greedy, logits.argmax(-1))


def test_bfloat16_map_encoder_keeps_float32_weights_and_outputs():
    torch.manual_seed(0)
    exact = make_agent()
    fast = make_agent(precision="bfloat16")
    fast.load_state_dict(exact.state_dict())
    state = _state(8)
    features = fast.module[0].module(state["map_obs"], state["aux_obs"])
    assert features.dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in fast.parameters())
    torch.testing.assert_close(features, exact.module[0].module(state["map_obs"],
                                                                state["aux_obs"]),
                               rtol=0.05, atol=0.05)


def test_unknown_encoder_name_is_an_error():
    with pytest.raises(ValueError, match="unknown encoder 'resnet'"):
        make_agent(map_encoder="resnet")
