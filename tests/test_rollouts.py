"""Evaluation episodes: one per copy, the same for every policy of a seed, greedy or
sampled actions."""

import pytest
import torch
from evaluation_runs import TINY, make_run

from ccrl.experiments.evaluation_config import EpisodesConfig, PolicyKind
from ccrl.experiments.rollouts import evaluate_on_map
from ccrl.experiments.subjects import baseline, checkpoint_subjects


def test_each_copy_counts_only_its_first_episode():
    metrics, rollout, _ = evaluate_on_map(baseline(PolicyKind.random), "tiny/box", TINY, seed=0)
    done = rollout["next", "done"].squeeze(-1)
    lengths = metrics["length"].astype(int)
    # Random walks collide early; after its end a copy's entries repeat its last step.
    assert (lengths < TINY.max_steps).any() and metrics["collision"].sum() > 0
    for copy, length in enumerate(lengths.tolist()):
        assert done[copy, length - 1] and not done[copy, : length - 1].any()
        assert metrics["explore_rate"][copy] == rollout["next", "explore_rate"][copy, length - 1]


@pytest.mark.slow
def test_every_policy_meets_the_same_episodes_for_one_seed():
    _, random_rollout, _ = evaluate_on_map(baseline(PolicyKind.random), "tiny/box", TINY, seed=5)
    _, frontier_rollout, _ = evaluate_on_map(baseline(PolicyKind.frontier), "tiny/box", TINY, seed=5)
    for key in ("position", "orientation"):
        assert torch.equal(random_rollout[key][:, 0], frontier_rollout[key][:, 0])


def test_the_frontier_baseline_explores_a_tiny_map_without_collisions():
    metrics = evaluate_on_map(baseline(PolicyKind.frontier), "tiny/box",
                              EpisodesConfig(episodes=4, max_steps=100), seed=0)[0]
    assert (metrics["explore_rate"] == 1.0).all()
    assert (metrics["collision"] == 0).all()
    assert (metrics["steps_90"] <= metrics["steps_95"]).all()
    assert (metrics["steps_95"] <= metrics["steps_99"]).all()


def test_greedy_actions_repeat_and_sampled_ones_follow_the_seed(tmp_path):
    subject = checkpoint_subjects(str(make_run(tmp_path)), "cpu")[0]
    greedy = EpisodesConfig(episodes=3, max_steps=10, greedy=True)
    rollout = evaluate_on_map(subject, "tiny/box", greedy, seed=1)[1]
    policy = subject.make_policy(None)
    with torch.no_grad():
        logits = policy.actor(policy.encoder(rollout["map_obs"], rollout["aux_obs"]))
    # Greedy means the most likely action at every step, not a seeded sample.
    assert torch.equal(rollout["action"], logits.argmax(-1))
    sampled = EpisodesConfig(episodes=3, max_steps=10)
    a = evaluate_on_map(subject, "tiny/box", sampled, seed=2)[1]["action"]
    b = evaluate_on_map(subject, "tiny/box", sampled, seed=2)[1]["action"]
    assert torch.equal(a, b)
