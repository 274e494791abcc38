import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import ClipPPOLoss

from ccrl.agent.losses import PPODrACLoss, PPOUpdate, make_advantage, total_loss
from ccrl.agent.models import make_agent
from ccrl.env.builders import make_env
from ccrl.env.transforms import rotate_state


def _batch(size=16, seed=0):
    generator = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "map_obs": torch.randint(0, 256, (size, 2, 24, 24), dtype=torch.uint8,
                                     generator=generator),
            "aux_obs": torch.rand(size, 32, generator=generator),
            "action": torch.randint(0, 3, (size,), generator=generator),
            "action_log_prob": -torch.rand(size, generator=generator) - 0.6,
            "advantage": torch.randn(size, 1, generator=generator),
            "value_target": torch.randn(size, 1, generator=generator),
        },
        batch_size=[size],
    )


def test_outputs_the_ppo_terms_and_drac_only_when_enabled():
    agent = make_agent()
    with_drac = PPODrACLoss(agent)(_batch())
    without = PPODrACLoss(agent, drac_coeff=0.0)(_batch())
    assert {"loss_objective", "loss_critic", "loss_entropy", "loss_drac"} <= set(with_drac.keys())
    assert "loss_drac" not in without.keys()


def test_ppo_terms_equal_torchrls_loss_on_the_whole_networks():
    # Sharing one encoder pass must not change ClipPPOLoss's result.
    torch.manual_seed(0)
    agent = make_agent()
    batch = _batch()
    ours = PPODrACLoss(agent, drac_coeff=0.0)(batch)
    reference = ClipPPOLoss(
        agent.get_policy_operator(), agent.get_value_operator(), clip_epsilon=0.2,
        entropy_coeff=0.01, critic_coeff=0.5, loss_critic_type="l2", normalize_advantage=True,
    )(batch)
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        torch.testing.assert_close(ours[key], reference[key])


def test_critic_term_is_half_the_squared_error_times_its_coefficient():
    agent = make_agent()
    batch = _batch()
    losses = PPODrACLoss(agent, critic_coeff=2.0, drac_coeff=0.0)(batch)
    value = agent.get_value_operator()(batch.clone())["state_value"]
    expected = 2.0 * 0.5 * (value - batch["value_target"]).pow(2).mean()
    torch.testing.assert_close(losses["loss_critic"], expected)


def test_drac_term_compares_clean_and_rotated_heads_with_one_k():
    agent = make_agent()
    batch = _batch()
    torch.manual_seed(3)
    k = int(torch.randint(1, 4, ()))
    torch.manual_seed(3)
    losses = PPODrACLoss(agent, drac_coeff=0.1)(batch)

    clean = agent(batch.clone())
    rotated_map, rotated_aux = rotate_state(batch["map_obs"], batch["aux_obs"], k)
    rotated = agent(TensorDict({"map_obs": rotated_map, "aux_obs": rotated_aux}, [16]))
    target = clean["logits"].log_softmax(-1)
    kl = (target.exp() * (target - rotated["logits"].log_softmax(-1))).sum(-1).mean()
    value_gap = 0.5 * (clean["state_value"] - rotated["state_value"]).pow(2).mean()
    torch.testing.assert_close(losses["loss_drac"], 0.1 * (kl + value_gap))


def test_drac_gradient_reaches_the_encoder_but_not_through_the_clean_targets():
    agent = make_agent()
    loss = PPODrACLoss(agent, drac_coeff=1.0)
    features = loss.features(_batch()).detach().requires_grad_()
    drac = loss.heads_loss(_batch(), features)["loss_drac"]
    (grad,) = torch.autograd.grad(drac, features)
    # The clean half is the target: only the rotated half receives gradient from DrAC.
    assert not grad[:16].any() and grad[16:].any()


def _constant_critic_agent(value):
    agent = make_agent()
    critic = agent.get_value_head().module
    with torch.no_grad():
        critic.weight.zero_()
        critic.bias.fill_(value)
    return agent


@pytest.mark.parametrize("ending, bootstrap_truncation, bootstrapped", [
    ("truncated", True, True), ("terminated", True, False),
    ("truncated", False, False), ("terminated", False, False),
])
def test_gae_bootstraps_through_truncation_but_not_termination(ending, bootstrap_truncation,
                                                                bootstrapped):
    agent = _constant_critic_agent(2.0)
    gamma = 0.9
    state = {"map_obs": torch.zeros(1, 1, 2, 24, 24, dtype=torch.uint8),
             "aux_obs": torch.zeros(1, 1, 32)}
    flags = {key: torch.tensor([[[key == ending]]]) for key in ("terminated", "truncated")}
    rollout = TensorDict(
        {**state, "next": {**state, "reward": torch.zeros(1, 1, 1),
                           "done": torch.ones(1, 1, 1, dtype=torch.bool), **flags}},
        batch_size=[1, 1],
    )
    out = make_advantage(agent, gamma=gamma, lmbda=0.95,
                         bootstrap_truncation=bootstrap_truncation)(rollout)
    expected = gamma * 2.0 - 2.0 if bootstrapped else -2.0
    torch.testing.assert_close(out["advantage"], torch.full((1, 1, 1), expected))


def _rollout(num_envs, steps, agent):
    env = make_env("tiny/box", num_envs, seed=0, max_steps=20)
    with torch.no_grad():
        return env.rollout(steps, agent.get_policy_operator(), break_when_any_done=False)


def test_update_steps_the_optimizer_and_reports_mean_losses():
    torch.manual_seed(0)
    agent = make_agent()
    before = [p.detach().clone() for p in agent.parameters()]
    optimizer = torch.optim.AdamW(agent.parameters(), lr=1e-3)
    update = PPOUpdate(PPODrACLoss(agent), make_advantage(agent, gamma=0.99, lmbda=0.95),
                       optimizer, epochs=2, minibatches=4)
    stats = update(_rollout(4, 16, agent))
    assert {"loss_objective", "loss_critic", "loss_entropy", "loss_drac", "grad_norm"} <= set(stats)
    assert all(isinstance(value, float) for value in stats.values())
    assert all(not torch.equal(b, p) for b, p in zip(before, agent.parameters()))
    assert optimizer.state[next(agent.parameters())]["step"] == 2 * 4


def test_update_follows_a_rollout_that_grows_between_calls():
    agent = make_agent()
    update = PPOUpdate(PPODrACLoss(agent), make_advantage(agent, gamma=0.99, lmbda=0.95),
                       torch.optim.AdamW(agent.parameters()), epochs=1, minibatches=2)
    update(_rollout(2, 8, agent))
    assert update.buffer.batch_size == 8
    update(_rollout(4, 8, agent))
    assert update.buffer.batch_size == 16


def test_total_loss_sums_only_the_loss_terms():
    losses = TensorDict({"loss_a": torch.tensor(1.0), "loss_b": torch.tensor(2.0),
                         "entropy": torch.tensor(5.0)}, [])
    assert float(total_loss(losses)) == 3.0


@pytest.mark.slow
def test_compiled_heads_give_the_eager_losses():
    agent = make_agent()
    eager = PPODrACLoss(agent)
    compiled = PPODrACLoss(agent)
    compiled.heads_loss = torch.compile(compiled.heads_loss)
    batch = _batch()
    torch.manual_seed(5)
    expected = eager(batch)
    torch.manual_seed(5)
    got = compiled(batch)
    for key in ("loss_objective", "loss_critic", "loss_entropy", "loss_drac"):
        torch.testing.assert_close(got[key], expected[key], rtol=1e-4, atol=1e-5)


def _recorded_draws(compile_heads: bool, rollout):
    """The rotations and minibatches of one update with its own generator, and whether
    torch's global generator came out as it went in."""
    torch.manual_seed(0)
    agent = make_agent()
    generator = torch.Generator().manual_seed(7)
    loss = PPODrACLoss(agent, generator=generator)
    if compile_heads:
        loss.heads_loss = torch.compile(loss.heads_loss)
    rotations, minibatches = [], []
    encode = loss.encoder.module.forward_with_rotation

    def recording(map_obs, aux_obs, k):
        rotations.append(k)
        minibatches.append(aux_obs.sum().item())
        return encode(map_obs, aux_obs, k)

    loss.encoder.module.forward_with_rotation = recording
    update = PPOUpdate(loss, make_advantage(agent, gamma=0.99, lmbda=0.95),
                       torch.optim.AdamW(agent.parameters(), lr=1e-3), epochs=2,
                       minibatches=4, generator=generator)
    before = torch.get_rng_state()
    update(rollout.clone())
    return rotations, minibatches, torch.equal(before, torch.get_rng_state())


def test_the_update_draws_from_its_own_generator_and_leaves_the_global_one_alone():
    rollout = _rollout(4, 16, make_agent())
    rotations, minibatches, untouched = _recorded_draws(False, rollout)
    assert untouched and len(rotations) == 8 and set(rotations) <= {1, 2, 3}
    # The same generator seed gives the same draws, whatever torch's global seed.
    torch.manual_seed(123)
    assert _recorded_draws(False, rollout)[:2] == (rotations, minibatches)


@pytest.mark.slow
def test_compiled_and_eager_updates_take_the_same_steps():
    rollout = _rollout(4, 16, make_agent())
    eager = _recorded_draws(False, rollout)
    compiled = _recorded_draws(True, rollout)
    assert compiled[0] == eager[0] and compiled[2] and eager[2]
    assert compiled[1] == pytest.approx(eager[1], rel=1e-6)
