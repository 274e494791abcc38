"""The runnable examples in the docstrings of the public modules run and print what they say."""

import doctest
import importlib

import pytest

MODULES = ["ccrl.simulator", "ccrl.transforms", "ccrl.envs", "ccrl.gym_env", "ccrl.losses",
           "ccrl.frontier", "ccrl.metrics"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0
