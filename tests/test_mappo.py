"""MAPPO and IPPO (``algorithm/learner=mappo`` / ``ippo``): the team network and its
critics, the acting policy, GAE per robot, the update and its own draws, and which team
sizes each learner takes."""

import copy

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.objectives.value.functional import generalized_advantage_estimate

from ccrl.agent.learner import check_team_size, learner_node, make_learner
from ccrl.agent.mappo import IPPO, MAPPO, TeamPPOSettings, expand_team_done
from ccrl.agent.models import AUX_SIZE, MAP_SHAPE, NUM_ACTIONS
from ccrl.agent.ppo import PPODrAC
from ccrl.agent.recurrent_ppo import RecurrentPPO
from ccrl.env.transforms import rotate_state

LEARNERS = {"mappo": "ccrl.agent.mappo.MAPPO", "ippo": "ccrl.agent.mappo.IPPO"}
OPTIM = {"lr": 1e-3, "eps": 1e-5, "weight_decay": 1e-3}
ROBOTS = 3


def _learner(name, seed=0, **keys):
    return make_learner({"_target_": LEARNERS[name], "minibatches": 4, "epochs": 2, **keys},
                        model={}, optim=OPTIM, seed=seed,
                        sizes={"map_shape": MAP_SHAPE, "aux_size": AUX_SIZE,
                               "num_actions": NUM_ACTIONS, "num_robots": ROBOTS})


def _states(shape, generator):
    """Team states as the team's env writes them: ``("agents", ...)`` ``[*shape, R, ...]``."""
    robots = TensorDict({
        "map_obs": torch.randint(0, 256, (*shape, ROBOTS, *MAP_SHAPE), dtype=torch.uint8,
                                 generator=generator),
        "aux_obs": torch.rand(*shape, ROBOTS, AUX_SIZE, generator=generator),
    }, batch_size=[*shape, ROBOTS])
    return TensorDict({"agents": robots}, batch_size=shape)


def _rollout(learner, levels=2, copies=2, steps=8, seed=0):
    """A ``[levels, copies, steps]`` rollout of the acting policy on made-up team states:
    a reward per robot, the team's done / terminated at the root."""
    generator = torch.Generator().manual_seed(seed)
    shape = [levels, copies, steps]
    data = _states(shape, generator)
    with torch.no_grad():
        data = learner.acting_policy(learner.agent)(data)
    following = _states(shape, generator)
    following["agents", "reward"] = torch.randn(*shape, ROBOTS, 1, generator=generator)
    done = torch.rand(*shape, 1, generator=generator) < 0.2
    terminated = done & (torch.rand(*shape, 1, generator=generator) < 0.5)
    following.update({"done": done, "terminated": terminated, "truncated": done & ~terminated})
    data["next"] = following
    return data


# -- config and team sizes ---------------------------------------------------------------
@pytest.mark.parametrize("name", LEARNERS)
def test_each_learner_has_ppos_keys_and_drac_but_no_compile(name):
    node = learner_node({"_target_": LEARNERS[name]})
    assert set(node) - {"_target_"} == {field for field in TeamPPOSettings.__dataclass_fields__}
    assert node["drac_coeff"] == learner_node({"_target_": "ccrl.agent.ppo.PPODrAC"})["drac_coeff"]
    assert "compile" not in node


def test_a_team_learner_takes_teams_and_a_one_robot_learner_one_robot():
    for cls in (MAPPO, IPPO):
        for robots in (2, 5):
            check_team_size(cls, robots)
        with pytest.raises(ValueError, match=r"^env\.num_robots=1: algorithm\.learner "
                                             r"ccrl\.agent\.mappo\.\w+ trains teams of 2 or "
                                             r"more robots; .*algorithm/learner=ppo"):
            check_team_size(cls, 1)
    for cls in (PPODrAC, RecurrentPPO):
        check_team_size(cls, 1)
        with pytest.raises(ValueError, match=r"^env\.num_robots=2: algorithm\.learner .* "
                                             r"trains one robot; use algorithm/learner=mappo "
                                             r"or algorithm/learner=ippo for a team$"):
            check_team_size(cls, 2)

    class OwnLearner:  # says nothing: one robot
        pass

    check_team_size(OwnLearner, 1)
    with pytest.raises(ValueError, match="trains one robot"):
        check_team_size(OwnLearner, 3)


def test_a_team_learner_refuses_one_robots_sizes():
    with pytest.raises(ValueError, match=r"MAPPO needs a team's sizes \(num_robots >= 2\)"):
        MAPPO.make_agent(TeamPPOSettings(), {}, {"map_shape": MAP_SHAPE, "aux_size": AUX_SIZE,
                                                "num_actions": NUM_ACTIONS})


def test_minibatches_must_divide_the_team_steps_of_a_rollout():
    MAPPO.check(TeamPPOSettings(minibatches=4), rollout_steps=8, copies=2)
    with pytest.raises(ValueError, match=r"^minibatches \(3\) must divide the team steps of a "
                                         r"rollout per map \(train\.rollout_steps x "
                                         r"env\.num_envs_per_map = 16\)$"):
        MAPPO.check(TeamPPOSettings(minibatches=3), rollout_steps=8, copies=2)


# -- network -----------------------------------------------------------------------------
@pytest.mark.parametrize("name, centralized", [("mappo", True), ("ippo", False)])
def test_a_robots_value_reads_its_teammates_only_under_the_centralised_critic(name, centralized):
    learner = _learner(name)
    generator = torch.Generator().manual_seed(1)
    states = _states([5], generator)
    changed = states.clone()
    changed["agents", "aux_obs"][:, 1:] = torch.rand(5, ROBOTS - 1, AUX_SIZE,
                                                     generator=generator)
    with torch.no_grad():
        before, after = (learner.agent.get_value_operator()(td.clone()) for td in
                         (states, changed))
        logits = [learner.acting_policy(learner.agent)(td.clone())["agents", "logits"]
                  for td in (states, changed)]
    values = before["agents", "state_value"]
    assert values.shape == (5, ROBOTS, 1)
    first_moved = not torch.allclose(values[:, 0], after["agents", "state_value"][:, 0])
    assert first_moved == centralized
    # The actor is every robot's own, in both.
    torch.testing.assert_close(logits[0][:, 0], logits[1][:, 0])
    assert not torch.allclose(logits[0][:, 1:], logits[1][:, 1:])


def test_every_robot_shares_one_set_of_weights():
    learner = _learner("mappo")
    generator = torch.Generator().manual_seed(2)
    states = _states([4], generator)
    same = states.clone()
    for key in ("map_obs", "aux_obs"):  # robot 0's state given to every robot
        same["agents", key] = states["agents", key][:, :1].expand_as(states["agents", key])
    with torch.no_grad():
        logits = learner.acting_policy(learner.agent)(same)["agents", "logits"]
    for robot in range(1, ROBOTS):
        torch.testing.assert_close(logits[:, robot], logits[:, 0])


# -- acting ------------------------------------------------------------------------------
def test_the_policy_samples_under_random_and_takes_the_most_likely_action_under_deterministic():
    learner = _learner("ippo")
    # Sharper logits than the initial near-uniform ones, so a draw often differs from them.
    with torch.no_grad():
        learner.agent.get_policy_head().module[0].module.params.mul_(100)
    policy = learner.acting_policy(learner.agent)
    states = _states([64], torch.Generator().manual_seed(3))
    for exploration, greedy in ((ExplorationType.DETERMINISTIC, True),
                                (ExplorationType.RANDOM, False)):
        with torch.no_grad(), set_exploration_type(exploration):
            out = policy(states.clone())
        action, log_prob = out["agents", "action"], out["agents", "action_log_prob"]
        assert action.shape == log_prob.shape == (64, ROBOTS) and action.dtype == torch.long
        log_probs = out["agents", "logits"].log_softmax(-1)
        assert bool((action == log_probs.argmax(-1)).all()) == greedy
        torch.testing.assert_close(log_prob, log_probs.gather(-1, action.unsqueeze(-1))[..., 0])


# -- update ------------------------------------------------------------------------------
def test_the_teams_done_reaches_every_robot():
    data = expand_team_done(_rollout(_learner("mappo")))
    for key in ("done", "terminated"):
        per_robot = data["next", "agents", key]
        assert per_robot.shape == (2, 2, 8, ROBOTS, 1)
        assert torch.equal(per_robot, data["next", key].unsqueeze(-2).expand_as(per_robot))


@pytest.mark.parametrize("bootstrap_truncation", [True, False])
def test_gae_runs_per_robot_on_its_own_rewards(bootstrap_truncation):
    learner = _learner("ippo", bootstrap_truncation=bootstrap_truncation)
    data = _rollout(learner)
    with torch.no_grad():
        out = learner.advantage(data.clone())
    settings = TeamPPOSettings()
    stop = "terminated" if bootstrap_truncation else "done"
    for robot in range(ROBOTS):
        advantage, target = generalized_advantage_estimate(
            settings.gamma, settings.lmbda,
            out["agents", "state_value"][..., robot, :],
            out["next", "agents", "state_value"][..., robot, :],
            data["next", "agents", "reward"][..., robot, :],
            data["next", "done"], data["next", stop], time_dim=-2)
        torch.testing.assert_close(out["agents", "advantage"][..., robot, :], advantage)
        torch.testing.assert_close(out["agents", "value_target"][..., robot, :], target)


@pytest.mark.parametrize("name", LEARNERS)
def test_one_update_on_a_rollout_changes_every_weight(name):
    learner = _learner(name)
    before = [value.clone() for value in learner.parameters]
    stats = learner.update(_rollout(learner))
    assert {"loss_objective", "loss_critic", "loss_entropy", "explained_variance",
            "grad_norm"} <= set(stats)
    assert all(isinstance(value, float) and value == value for value in stats.values())
    assert all(not torch.equal(old, new) for old, new in zip(before, learner.parameters))


def test_minibatches_hold_whole_team_steps_each_once_an_epoch(monkeypatch):
    learner = _learner("mappo")
    data = _rollout(learner)
    steps = data.reshape(-1)  # 32 team steps
    batches = []
    forward = learner.loss.forward
    monkeypatch.setattr(learner.loss, "forward",
                        lambda batch: batches.append(batch.clone()) or forward(batch))
    learner.update(data)

    def which(row):
        found = [i for i in range(len(steps))
                 if torch.equal(row["agents", "aux_obs"], steps[i]["agents", "aux_obs"])]
        assert len(found) == 1, "a minibatch row is no team step of the rollout"
        return found[0]

    assert len(batches) == 2 * 4 and all(batch["agents"].shape == (8, ROBOTS)
                                         for batch in batches)
    for epoch in (batches[:4], batches[4:]):
        assert sorted(which(row) for batch in epoch for row in batch) == list(range(32))


def test_the_update_draws_from_its_own_generator_which_its_state_carries():
    first, second = _learner("mappo", seed=5), _learner("mappo", seed=5)
    first.update(_rollout(first, seed=1))
    second.agent.load_state_dict(first.agent.state_dict())
    # A copy, as a checkpoint holds it: the optimiser's state_dict shares its tensors.
    second.load_state_dict(copy.deepcopy(first.state_dict()))
    rollout = _rollout(first, seed=2)
    torch.manual_seed(0)
    global_state = torch.random.get_rng_state()
    stats = [learner.update(rollout.clone()) for learner in (first, second)]
    assert torch.equal(torch.random.get_rng_state(), global_state)  # left to the policy
    assert stats[0] == stats[1]
    for old, new in zip(first.parameters, second.parameters):
        torch.testing.assert_close(old, new, rtol=0, atol=0)


# -- DrAC over the team -----------------------------------------------------------------
def _minibatch(generator):
    batch = _states([6], generator)
    batch["agents", "action"] = torch.randint(0, NUM_ACTIONS, (6, ROBOTS), generator=generator)
    batch["agents", "action_log_prob"] = torch.full((6, ROBOTS), -1.1)
    batch["agents", "advantage"] = torch.randn(6, ROBOTS, 1, generator=generator)
    batch["agents", "value_target"] = torch.randn(6, ROBOTS, 1, generator=generator)
    return batch


@pytest.mark.parametrize("name", LEARNERS)
def test_the_drac_term_turns_every_robot_s_state_by_one_k(name):
    learner = _learner(name)
    batch = _minibatch(torch.Generator().manual_seed(3))
    before = learner.generator.get_state()
    losses = learner.loss(batch)
    # The k the loss drew: the first draw of its generator.
    k = int(torch.randint(1, 4, (), generator=torch.Generator().set_state(before)))
    maps, aux = batch["agents", "map_obs"], batch["agents", "aux_obs"]
    turned_maps, turned_aux = rotate_state(maps.flatten(0, 1), aux.flatten(0, 1), k)
    turned = batch.clone()
    turned["agents", "map_obs"] = turned_maps.unflatten(0, (6, ROBOTS))
    turned["agents", "aux_obs"] = turned_aux.unflatten(0, (6, ROBOTS))
    with torch.no_grad():
        clean_out, turned_out = learner.agent(batch.clone()), learner.agent(turned)
    log_p = clean_out["agents", "logits"].log_softmax(-1)
    log_q = turned_out["agents", "logits"].log_softmax(-1)
    kl = (log_p.exp() * (log_p - log_q)).sum(-1).mean()
    gap = 0.5 * (clean_out["agents", "state_value"]
                 - turned_out["agents", "state_value"]).pow(2).mean()
    drac = learner.loss.drac_coeff
    assert drac == 0.1
    torch.testing.assert_close(losses["loss_drac"], drac * (kl + gap), rtol=1e-4, atol=1e-6)
    # Its gradient reaches the encoder through the turned states only.
    learner.agent.zero_grad()
    losses["loss_drac"].backward()
    assert learner.agent.module[0].module.map_encoder.conv1.weight.grad.abs().sum() > 0


def test_without_drac_the_loss_has_no_drac_term_and_draws_nothing():
    learner = _learner("mappo", drac_coeff=0.0)
    before = learner.generator.get_state()
    losses = learner.loss(_minibatch(torch.Generator().manual_seed(3)))
    assert "loss_drac" not in losses.keys()
    assert torch.equal(learner.generator.get_state(), before)
