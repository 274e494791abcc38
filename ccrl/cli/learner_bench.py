"""``ccrl-bench learner``: how fast the PPO+DrAC update learns from a stage-1 batch.

Every learner gets the same rollout (``--envs`` copies of ``--map`` for ``--steps`` steps,
collected with the initial policy) and run the full update at the paper's defaults: GAE,
then ``--epochs`` x ``--minibatches`` optimiser steps with the DrAC term.

* ``ccrl``: the project's update (:class:`ccrl.agent.ppo.PPODrAC`: ``ClipPPOLoss``, GAE,
  a replay buffer), built by :func:`ccrl.training.loop.make_learner_for` from the default
  config: exactly what ``ccrl-train`` runs.
* ``plain``: the same network and update written in plain PyTorch the usual way (NCHW
  convolutions, separate forward passes for the clean and the rotated minibatch, a Python
  GAE loop), standing in for the authors' learner.
* ``ceiling`` (with ``--ceiling``): ccrl's own network doing only the update's kernel work:
  the two value passes of GAE, then per minibatch the forward pass (clean and rotated with
  DrAC) and the backward pass of a trivial loss, with no loss terms, no optimiser, no
  TensorDict and no replay buffer. What the update cannot beat on this machine without
  faster kernels; ``of_ceiling`` is the update's rate as a fraction of it.
* ``one_chunk_worker`` (with ``--one-chunk-worker``): ccrl's update again, on a second
  learner built the same way, with the map encoder's chunks (``model.grad_chunks``) run in
  turn on the calling thread: the same numbers; ``chunk_workers_speedup`` is the
  per-round ratio of their times.
* ``aten_pool`` (with ``--aten-pool``): ccrl's update again, on a second learner built the
  same way, with the encoder's fused max-pool + ReLU (:mod:`ccrl.agent.pooling`) replaced
  by ATen's two calls; ``fused_pool_speedup`` is the per-round ratio of their times.
* ``eager_loss`` (with ``--eager-loss``): ccrl's update again, on a second learner built
  with ``algorithm.learner.compile=false``; ``compiled_loss_speedup`` is the per-round
  ratio of their times (with ``--compile true``, what compiling the loss gains here).

The rounds alternate between the learners so that a busy machine slows both alike; the main
figures are medians over the rounds (``speedup``: the median of the per-round ratios;
``best_*``: the fastest round). Round 0 warms up and compiles, untimed. The last line
printed is one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import json
import math
import statistics
import time
from unittest import mock

import torch
import torch.nn.functional as F
from torch import nn

from ccrl.agent import models
from ccrl.env.transforms import rotate_state
from ccrl.threads import ThreadPlan, chunk_workers, set_chunk_workers


def add_learner_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Options of ``ccrl-bench learner``."""
    parser.add_argument("--map", default="train/l1_loop", help="map of the rollout")
    parser.add_argument("--envs", type=int, default=4, help="copies (stage 1: 4)")
    parser.add_argument("--steps", type=int, default=256, help="rollout steps per copy")
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--minibatches", type=int, default=8)
    parser.add_argument("--no-drac", action="store_true", help="leave the DrAC term out")
    parser.add_argument("--compile", default="auto", choices=["auto", "true", "false"],
                        help="compile the loss (algorithm.learner.compile; auto: on CUDA, and on "
                             "the CPU with a C++ compiler)")
    parser.add_argument("--precision", default="float32", choices=["float32", "bfloat16"],
                        help="map encoder precision (model.precision)")
    parser.add_argument("--rounds", type=int, default=7, help="timed updates per learner")
    parser.add_argument("--threads", type=int, default=0,
                        help="torch threads (0: what ccrl-train's update uses by default)")
    parser.add_argument("--chunk-workers", type=int, default=0,
                        help="threads running the map encoder's chunks (model.grad_chunks; "
                             "0: ccrl-train's default with --threads 0, else 1)")
    parser.add_argument("--grad-chunks", type=int, default=None,
                        help="model.grad_chunks (default: the config's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--one-chunk-worker", action="store_true",
                        help="also time the update with its chunks in turn on one thread")
    parser.add_argument("--aten-pool", action="store_true",
                        help="also time the update with ATen's max-pool and ReLU")
    parser.add_argument("--eager-loss", action="store_true",
                        help="also time the update with its loss not compiled")
    parser.add_argument("--ceiling", action="store_true",
                        help="also time the network's forward and backward passes alone")
    return parser


# -- the plain PyTorch learner ---------------------------------------------------------
class PlainActorCritic(nn.Module):
    """The paper's network in plain PyTorch (NCHW), initialised like ccrl's."""

    def __init__(self):
        super().__init__()
        self.map_encoder = nn.Sequential(
            nn.Conv2d(2, 8, 5, padding=2), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(8, 16, 3), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(), nn.Linear(400, 32), nn.ReLU(),
        )
        self.sensor_encoder = nn.Sequential(nn.Linear(32, 32), nn.ReLU())
        self.actor, self.critic = nn.Linear(64, 3), nn.Linear(64, 1)
        for layer in self.modules():
            if isinstance(layer, (nn.Linear, nn.Conv2d)):
                gain = {self.actor: 0.01, self.critic: 1.0}.get(layer, math.sqrt(2))
                nn.init.orthogonal_(layer.weight, gain)
                nn.init.zeros_(layer.bias)

    def forward(self, map_obs, aux_obs):
        features = torch.cat(
            [self.map_encoder(map_obs.float() / 255), self.sensor_encoder(aux_obs)], -1
        )
        return self.actor(features), self.critic(features).squeeze(-1)


def plain_update(net, optimizer, data, *, epochs, minibatches, drac, gamma=0.995, lmbda=0.95,
                 clip=0.2, entropy_coeff=0.01, critic_coeff=1.0, drac_coeff=0.1,
                 max_grad_norm=0.5):
    """GAE and ``epochs`` x ``minibatches`` PPO(+DrAC) steps on a ``[envs, time]`` rollout."""
    obs, nxt = (data["map_obs"], data["aux_obs"]), (data["next", "map_obs"],
                                                     data["next", "aux_obs"])
    reward = data["next", "reward"].squeeze(-1)
    terminated = data["next", "terminated"].squeeze(-1).float()
    done = data["next", "done"].squeeze(-1).float()
    with torch.no_grad():
        value = net(obs[0].flatten(0, 1), obs[1].flatten(0, 1))[1].view(reward.shape)
        next_value = net(nxt[0].flatten(0, 1), nxt[1].flatten(0, 1))[1].view(reward.shape)
        advantage = torch.zeros_like(reward)
        running = torch.zeros_like(reward[..., 0])
        for t in reversed(range(reward.shape[-1])):
            delta = reward[..., t] + gamma * next_value[..., t] * (1 - terminated[..., t])
            running = delta - value[..., t] + gamma * lmbda * (1 - done[..., t]) * running
            advantage[..., t] = running
        returns = (advantage + value).flatten()
    advantage = advantage.flatten()
    map_obs, aux_obs = obs[0].flatten(0, 1), obs[1].flatten(0, 1)
    action, old_log_prob = data["action"].flatten(), data["action_log_prob"].flatten()
    size = advantage.numel()
    for _ in range(epochs):
        for index in torch.randperm(size).split(size // minibatches):
            logits, value = net(map_obs[index], aux_obs[index])
            dist = torch.distributions.Categorical(logits=logits)
            ratio = (dist.log_prob(action[index]) - old_log_prob[index]).exp()
            adv = advantage[index]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            policy_loss = -torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv).mean()
            value_loss = 0.5 * (returns[index] - value).pow(2).mean()
            loss = policy_loss + critic_coeff * value_loss - entropy_coeff * dist.entropy().mean()
            if drac:
                k = int(torch.randint(1, 4, ()))
                rotated_logits, rotated_value = net(*rotate_state(map_obs[index],
                                                                  aux_obs[index], k))
                kl = F.kl_div(rotated_logits.log_softmax(-1), logits.detach().log_softmax(-1),
                              log_target=True, reduction="batchmean")
                loss = loss + drac_coeff * (
                    kl + 0.5 * (value.detach() - rotated_value).pow(2).mean()
                )
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), max_grad_norm)
            optimizer.step()


# -- the kernel ceiling ----------------------------------------------------------------
def network_passes(agent, data, *, epochs: int, minibatches: int, drac: bool,
                   generator: torch.Generator) -> None:
    """The forward and backward passes of one update of ``agent`` on ``data``, alone.

    The same passes as :class:`ccrl.agent.losses.PPOUpdate` makes, on the same modules
    (layout and precision included): the critic on every state and every next state, then
    ``epochs`` x ``minibatches`` minibatches through the encoder (clean and rotated halves
    with ``drac``) and both heads, backwards from the sum of their outputs.
    """
    encoder = agent.module[0].module
    actor = next(m for m in agent.get_policy_head().modules() if isinstance(m, nn.Linear))
    critic = agent.get_value_head().module
    map_obs, aux_obs = data["map_obs"].flatten(0, 1), data["aux_obs"].flatten(0, 1)
    with torch.no_grad():
        for maps, aux in ((map_obs, aux_obs),
                          (data["next", "map_obs"].flatten(0, 1),
                           data["next", "aux_obs"].flatten(0, 1))):
            critic(encoder(maps, aux))
    size = map_obs.shape[0]
    for _ in range(epochs):
        order = torch.randperm(size, generator=generator)
        for index in order[: size // minibatches * minibatches].split(size // minibatches):
            if drac:
                k = int(torch.randint(1, 4, (), generator=generator))
                features = encoder.forward_with_rotation(map_obs[index], aux_obs[index], k)
            else:
                features = encoder(map_obs[index], aux_obs[index])
            (actor(features).sum() + critic(features).sum()).backward()
            agent.zero_grad(set_to_none=True)


# -- the measurement -------------------------------------------------------------------
def _rollout(args, agent):
    from ccrl.env.builders import make_env

    env = make_env(args.map, args.envs, seed=args.seed)
    with torch.no_grad():
        data = env.rollout(args.steps, agent.get_policy_operator(), break_when_any_done=False)
    env.close()
    return data


@contextlib.contextmanager
def _one_chunk_worker():
    workers = chunk_workers()
    set_chunk_workers(1)
    try:
        yield
    finally:
        set_chunk_workers(workers)


def _aten_pool():
    return mock.patch.object(models, "max_pool2_relu", lambda x: F.relu(F.max_pool2d(x, 2)))


#: ccrl's update again on a second learner built the same way, with one thing changed:
#: name (its command-line flag, ``--one-chunk-worker``) -> (its ratio's key, a context
#: that makes the change, the overrides its learner is built with).
VARIANTS = {
    "one_chunk_worker": ("chunk_workers_speedup", _one_chunk_worker, ()),
    "aten_pool": ("fused_pool_speedup", _aten_pool, ()),
    "eager_loss": ("compiled_loss_speedup", contextlib.nullcontext,
                   ("algorithm.learner.compile=false",)),
}


def _variant_update(learner, data, changed):
    def update():
        with changed():
            learner.update(data.clone())
    return update


def _median_ratio(slow: list[float], fast: list[float]) -> float:
    """The median of the per-round ratios of two learners' times: the two learners of a
    round share the machine's state."""
    return statistics.median(a / b for a, b in zip(slow, fast))


def run_learner_bench(args: argparse.Namespace) -> dict:
    """Times every learner asked for on one rollout; returns the figures (the CLI prints
    them as one JSON line)."""
    from ccrl.training.config import load_config
    from ccrl.training.loop import make_learner_for

    plan = ThreadPlan.automatic()
    if args.threads:
        plan = ThreadPlan(args.threads, args.threads)
    if args.chunk_workers:
        plan = dataclasses.replace(plan, chunk_workers=args.chunk_workers)
    plan.learn()
    torch.manual_seed(args.seed)
    overrides = [
        f"algorithm.learner.epochs={args.epochs}",
        f"algorithm.learner.minibatches={args.minibatches}",
        f"algorithm.learner.compile={args.compile}", f"model.precision={args.precision}",
        *([f"model.grad_chunks={args.grad_chunks}"] if args.grad_chunks else []),
        *(["algorithm.learner.drac_coeff=0"] if args.no_drac else []),
    ]
    config = load_config(overrides)
    learner = make_learner_for(config)
    data = _rollout(args, learner.agent)
    frames = data.numel()
    net = PlainActorCritic()
    optimizer = torch.optim.AdamW(net.parameters(), lr=3e-4, eps=1e-5, weight_decay=1e-3)
    learners = {
        "ccrl": lambda: learner.update(data.clone()),
        "plain": lambda: plain_update(net, optimizer, data, epochs=args.epochs,
                                      minibatches=args.minibatches, drac=not args.no_drac),
    }
    if args.ceiling:
        # A copy, so that the passes' gradients never touch the learner's network.
        passes_agent, generator = copy.deepcopy(learner.agent), torch.Generator()
        generator.manual_seed(args.seed)
        learners["ceiling"] = lambda: network_passes(
            passes_agent, data, epochs=args.epochs, minibatches=args.minibatches,
            drac=not args.no_drac, generator=generator)
    for name, (_, changed, changes) in VARIANTS.items():
        if getattr(args, name):
            variant = make_learner_for(load_config([*overrides, *changes]))
            learners[name] = _variant_update(variant, data, changed)
    seconds = {name: [] for name in learners}
    for round_ in range(args.rounds + 1):  # round 0 warms up (and compiles)
        for name, learn in learners.items():
            start = time.perf_counter()
            learn()
            if round_:
                seconds[name].append(time.perf_counter() - start)
    rate = {name: frames / statistics.median(times) for name, times in seconds.items()}
    result = {
        "bench": "learner",
        "transitions_per_s": round(rate["ccrl"], 1),
        "plain_pytorch_transitions_per_s": round(rate["plain"], 1),
        "speedup": round(_median_ratio(seconds["plain"], seconds["ccrl"]), 2),
        "best_transitions_per_s": round(frames / min(seconds["ccrl"]), 1),
        "best_plain_pytorch_transitions_per_s": round(frames / min(seconds["plain"]), 1),
        "frames": frames,
        "epochs": args.epochs,
        "minibatches": args.minibatches,
        "drac": not args.no_drac,
        "compile": learner.compiles,
        "precision": args.precision,
        "rounds": args.rounds,
        "threads": torch.get_num_threads(),
        "chunk_workers": chunk_workers(),
        "grad_chunks": config.model.grad_chunks,
    }
    if args.ceiling:
        result["ceiling_transitions_per_s"] = round(rate["ceiling"], 1)
        result["of_ceiling"] = round(_median_ratio(seconds["ceiling"], seconds["ccrl"]), 3)
    for name, (ratio_key, _, _) in VARIANTS.items():
        if name in seconds:
            result[f"{name}_transitions_per_s"] = round(rate[name], 1)
            result[ratio_key] = round(_median_ratio(seconds[name], seconds["ccrl"]), 3)
    return result


def main(argv: list[str] | None = None) -> None:
    """Stand-alone entry (``python -m ccrl.cli.learner_bench``); ``ccrl-bench learner`` too."""
    parser = add_learner_args(argparse.ArgumentParser(description=__doc__))
    print(json.dumps(run_learner_bench(parser.parse_args(argv))))


if __name__ == "__main__":
    main()
