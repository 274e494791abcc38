"""The learner benchmark's kernel ceiling: the update's passes, and nothing else."""

import pytest
import torch
from tensordict import TensorDict

from ccrl.agent.models import make_agent
from ccrl.cli.learner_bench import network_passes


def _rollout(envs=2, steps=16):
    def states():
        return {"map_obs": torch.randint(0, 256, (envs, steps, 2, 24, 24), dtype=torch.uint8),
                "aux_obs": torch.rand(envs, steps, 32)}

    return TensorDict({**states(), "next": states()}, batch_size=[envs, steps])


@pytest.mark.parametrize("drac", [False, True])
def test_the_ceiling_makes_the_updates_passes_and_leaves_no_gradient(drac):
    agent = make_agent()
    encoder = agent.module[0].module
    calls = {"forward": 0, "rotated": 0}
    encoder.register_forward_hook(lambda *_: calls.__setitem__("forward", calls["forward"] + 1))
    rotated = encoder.forward_with_rotation

    def counted(*args):
        calls["rotated"] += 1
        return rotated(*args)

    encoder.forward_with_rotation = counted
    weights = [p.detach().clone() for p in agent.parameters()]
    network_passes(agent, _rollout(), epochs=3, minibatches=4, drac=drac,
                   generator=torch.Generator().manual_seed(0))
    # GAE's two value passes (states, next states), then one pass per minibatch.
    assert calls["forward"] == 2 + (0 if drac else 3 * 4)
    assert calls["rotated"] == (3 * 4 if drac else 0)
    assert all(p.grad is None for p in agent.parameters())
    assert all(torch.equal(p, w) for p, w in zip(agent.parameters(), weights))


def test_the_ceiling_backpropagates_through_every_parameter():
    agent = make_agent()
    seen = set()
    for name, parameter in agent.named_parameters():
        parameter.register_hook(lambda grad, name=name: seen.add(name))
    network_passes(agent, _rollout(), epochs=1, minibatches=2, drac=True,
                   generator=torch.Generator().manual_seed(0))
    assert seen == {name for name, _ in agent.named_parameters()}


def test_the_aten_pool_rounds_pool_with_aten_and_restore_the_fused_pool(monkeypatch):
    import argparse

    import torch.nn.functional as F

    from ccrl.agent import models
    from ccrl.cli.learner_bench import add_learner_args, run_learner_bench

    aten_pools = []
    aten_pool = F.max_pool2d
    monkeypatch.setattr(F, "max_pool2d",
                        lambda *a, **k: aten_pools.append(1) or aten_pool(*a, **k))
    fused = models.max_pool2_relu

    def pools_in_a_run(*extra):
        aten_pools.clear()
        args = add_learner_args(argparse.ArgumentParser()).parse_args(
            ["--envs", "1", "--steps", "16", "--epochs", "1", "--minibatches", "2",
             "--rounds", "1", "--compile", "false", "--threads", "1", "--grad-chunks", "1",
             *extra])
        return run_learner_bench(args), len(aten_pools)

    plain_only, with_aten_rounds = pools_in_a_run()[1], pools_in_a_run("--aten-pool")
    result, pools = with_aten_rounds
    assert result["aten_pool_transitions_per_s"] > 0 and result["fused_pool_speedup"] > 0
    # Two rounds (warm-up, timed) of 2 value passes + 2 minibatches, 2 pools each.
    assert pools - plain_only == 2 * (2 + 2) * 2
    assert models.max_pool2_relu is fused


def test_the_eager_loss_rounds_build_a_second_learner_with_the_loss_not_compiled(monkeypatch):
    import argparse

    from ccrl.agent import ppo
    from ccrl.cli.learner_bench import add_learner_args, run_learner_bench

    settings = []

    def compiles(setting, device):
        settings.append(setting)  # what each learner asks for
        return False  # and nothing compiles: a test need not wait for it

    monkeypatch.setattr(ppo, "compiles", compiles)
    args = add_learner_args(argparse.ArgumentParser()).parse_args(
        ["--envs", "1", "--steps", "16", "--epochs", "1", "--minibatches", "2",
         "--rounds", "1", "--compile", "true", "--threads", "1", "--eager-loss"])
    result = run_learner_bench(args)
    assert [str(s).lower() for s in settings] == ["true", "false"]
    assert result["eager_loss_transitions_per_s"] > 0 and result["compiled_loss_speedup"] > 0
