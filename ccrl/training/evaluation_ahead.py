"""Evaluation in a thread beside the next rollout and update (``eval.concurrent``).

An evaluation needs nothing of training but the policy's weights at its vector step and
the random numbers its sampled actions draw. :class:`EvaluationAhead` runs it on a frozen
copy of the policy whose draws come from a generator of its own (:func:`drawing_from`), in
a thread with the loop's torch thread count, while the loop goes on with the next rollout
and update. That generator starts where torch's global generator stands, and the global
one skips what the evaluation will draw (:func:`skip_draws`: one categorical draw per robot
per env copy per step, for the episode's ``max_steps`` steps, a count fixed by the env's
action spec), so training draws the numbers it would draw had it evaluated in between. The
thread checks that its generator ended where the skip did.

The next rollout and update go ahead before the evaluation has applied the curriculum's
switch rule. Where the rule switches the stage or ends the run, or the evaluation drew
other numbers than skipped, the loop discards them and brings the learner and the
generators back to the evaluation's moment (:class:`TrainingState`): a run takes the same
steps and writes the same metrics and checkpoints with ``eval.concurrent`` as without.
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict.nn import InteractionType, TensorDictModuleBase
from torchrl.envs import EnvBase

from ccrl.agent.learner import Learner
from ccrl.agent.models import ActingPolicy
from ccrl.training.checkpoint import rng_states, set_rng_states


@dataclass
class TrainingState:
    """The agent's weights, the learner's state and every generator at one moment."""

    agent: dict
    learner: dict
    rng: dict

    @classmethod
    def of(cls, learner: Learner) -> TrainingState:
        return cls({name: value.clone() for name, value in learner.agent.state_dict().items()},
                   copy.deepcopy(learner.state_dict()), rng_states())

    def restore(self, learner: Learner) -> None:
        learner.agent.load_state_dict(self.agent)
        learner.load_state_dict(self.learner)
        set_rng_states(self.rng)


class EvaluationAhead:
    """One evaluation of ``policy`` as it is now, running in a thread: ``episodes(policy)``
    with the policy frozen and drawing from its own generator. ``draws`` is
    :func:`evaluation_draws` of the env it acts in, ``steps`` the episode's step limit.
    :attr:`state` is the learner and the generators now (the global one past the skip)."""

    def __init__(self, episodes: Callable[[TensorDictModuleBase], dict],
                 policy: TensorDictModuleBase, draws: list[tuple[int, int]], steps: int,
                 learner: Learner):
        self._generator = torch.Generator()
        self._generator.set_state(torch.get_rng_state())
        frozen = drawing_from(policy, self._generator)
        self._skipped = skip_draws(draws, steps)
        self.state = TrainingState.of(learner)
        self._outcome: dict = {}
        self._thread = threading.Thread(
            target=self._evaluate, args=(episodes, frozen, torch.get_num_threads()),
            name="ccrl-evaluation", daemon=True)
        self._thread.start()

    def _evaluate(self, episodes, policy, num_threads: int) -> None:
        # OpenMP's thread count is per thread, and oneDNN's sums follow it: the loop's
        # count, so that the policy computes what it would in the loop's thread.
        torch.set_num_threads(num_threads)
        try:
            self._outcome["result"] = episodes(policy)
        except BaseException as error:  # raised again in the loop's thread by result()
            self._outcome["error"] = error

    def result(self) -> dict:
        """The evaluation's result, once the thread is done (its error, if it raised).
        Where it drew other numbers than skipped, :attr:`state` takes the global
        generator's state that evaluating in between would have left."""
        self._thread.join()
        if "error" in self._outcome:
            raise self._outcome["error"]
        if not self.drew_as_skipped:
            self.state.rng["torch"] = self._generator.get_state()
        return self._outcome["result"]

    @property
    def drew_as_skipped(self) -> bool:
        return torch.equal(self._generator.get_state(), self._skipped)


def evaluation_draws(env: EnvBase) -> list[tuple[int, int]]:
    """``(rows, categories)`` of each categorical draw that acting in ``env`` makes per
    step: one row per robot per env copy, per action of its action spec."""
    spec = env.full_action_spec
    return [(spec[key].shape.numel(), spec[key].space.n)
            for key in spec.keys(include_nested=True, leaves_only=True)]


def skip_draws(draws: list[tuple[int, int]], steps: int) -> torch.Tensor:
    """Moves torch's global generator past ``steps`` steps of ``draws`` and returns its
    state. A categorical draw of one sample per row (``torch.multinomial`` with
    ``num_samples=1``, as torch's ``Categorical`` and :class:`ActingPolicy` draw) takes one
    exponential variate per row and category, whatever the probabilities."""
    for _ in range(steps):
        for rows, categories in draws:
            torch.empty(rows, categories).exponential_()
    return torch.get_rng_state()


def drawing_from(policy: TensorDictModuleBase, generator: torch.Generator
                 ) -> TensorDictModuleBase:
    """A frozen copy of ``policy`` that samples its actions from ``generator`` whatever
    the process-wide interaction type; a ``ValueError`` unless ``policy`` is an
    :class:`ActingPolicy` (the PPO learners' policy)."""
    if not isinstance(policy, ActingPolicy):
        # TorchRL's probabilistic modules read the interaction type (and recurrent modules
        # the recurrent mode) from a process-wide setting that TorchRL's losses change
        # while they run: in a thread beside the update, they would act deterministically.
        raise ValueError(f"the learner's policy ({type(policy).__name__}) acts by the "
                         "process-wide interaction type, which the update changes; only "
                         "the PPO learners' ActingPolicy can evaluate beside it")
    frozen = copy.deepcopy(policy).requires_grad_(False)
    frozen.generator, frozen.interaction = generator, InteractionType.RANDOM
    return frozen
