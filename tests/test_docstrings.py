"""The runnable examples in the docstrings of the public modules run and print what they say."""

import doctest
import importlib

import pytest

MODULES = ["ccrl.settings", "ccrl.env.actions", "ccrl.env.lidar", "ccrl.env.episodes",
           "ccrl.env.rewards", "ccrl.env.settings",
           "ccrl.env.simulator", "ccrl.env.transforms", "ccrl.env.builders", "ccrl.env.gym",
           "ccrl.agent.models", "ccrl.agent.losses", "ccrl.agent.recurrent_ppo",
           "ccrl.agent.learner", "ccrl.agent.mappo",
           "ccrl.agent.published", "ccrl.training.curriculum", "ccrl.training.formats",
           "ccrl.training.config", "ccrl.env.frontier", "ccrl.env.team_frontier",
           "ccrl.env.buildings",
           "ccrl.experiments.metrics", "ccrl.experiments.claims",
           "ccrl.experiments.evaluation_config", "ccrl.experiments.subjects",
           "ccrl.experiments.rollouts", "ccrl.experiments.results_store",
           "ccrl.experiments.tables"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0
