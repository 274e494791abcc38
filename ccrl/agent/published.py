"""The paper's released networks as ccrl agents: ``checkpoint=paper:ALGORITHM[:SEED]``.

The authors published fifteen trained networks (CCPPO, CPPO and PPO, seeds 1, 11, 30, 80
and 90, each after the paper's 300 x 10^3 vectorised steps); they are bundled in
``published_networks/`` with their MIT notice (``LICENSE``) and a README crediting them.
Each file is a plain ``state_dict`` of the same network as :func:`ccrl.agent.models.make_agent`
builds, under the authors' module names; :data:`KEY_PREFIXES` renames them.

The networks were trained on the paper's state: its sampled lidar and its GEM agent mark
(:data:`TRAINED_ENV`, the ``env`` keys of ``preset=paper``). Evaluation treats that as the
networks' own training config, as it does a checkpoint's.

Example:
    >>> agent = load_published_agent("ccppo", 11)
    >>> parse_spec("paper:ppo")[:2]
    [('ppo', 1), ('ppo', 11)]
"""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.modules import ActorValueOperator

from ccrl.agent.models import make_agent

#: The spec prefix that names a released network instead of a checkpoint path.
SPEC_PREFIX = "paper:"
NETWORKS_DIR = Path(__file__).parent / "published_networks"
#: Spec name -> the authors' (and the paper's) name of the algorithm.
ALGORITHMS = {"ccppo": "CCPPO", "cppo": "CPPO", "ppo": "PPO"}
#: The authors' training seeds; one network per algorithm and seed.
SEEDS = (1, 11, 30, 80, 90)
#: The authors' module names -> the same layers in :func:`~ccrl.agent.models.make_agent`.
KEY_PREFIXES = {
    "map_layer.0.": "module.0.module.map_encoder.conv1.",
    "map_layer.3.": "module.0.module.map_encoder.conv2.",
    "map_layer.7.": "module.0.module.map_encoder.linear.",
    "sensor_layer.0.": "module.0.module.sensor_encoder.net.0.",
    "actor_out.": "module.1.module.0.module.",
    "critic_out.": "module.2.module.",
}
#: The ``env`` keys the networks were trained with (the authors' sampled lidar and agent
#: mark), in the form of a training config's ``env``.
TRAINED_ENV = {"lidar": {"model": "sampled"}, "agent_mark": "paper"}


class PublishedSpecError(ValueError):
    """A ``paper:`` spec that names no released network; one line naming the choices."""


def is_published_spec(spec) -> bool:
    """Whether a ``checkpoint`` entry names released networks rather than a path."""
    return isinstance(spec, str) and spec.startswith(SPEC_PREFIX)


def parse_spec(spec: str) -> list[tuple[str, int]]:
    """``(algorithm, seed)`` of each network that ``paper:ALGORITHM`` (all five seeds) or
    ``paper:ALGORITHM:SEED`` names."""
    algorithm, _, seed = spec.removeprefix(SPEC_PREFIX).partition(":")
    if algorithm not in ALGORITHMS:
        raise PublishedSpecError(
            f"checkpoint={spec}: no released network {algorithm!r}; choose "
            + ", ".join(f"{SPEC_PREFIX}{name}" for name in ALGORITHMS)
            + f" (all seeds) or {SPEC_PREFIX}ALGORITHM:SEED")
    if not seed:
        return [(algorithm, value) for value in SEEDS]
    if not (seed.isdigit() and int(seed) in SEEDS):
        raise PublishedSpecError(
            f"checkpoint={spec}: no released {ALGORITHMS[algorithm]} network of seed "
            f"{seed!r}; the seeds are {', '.join(map(str, SEEDS))}")
    return [(algorithm, int(seed))]


def network_path(algorithm: str, seed: int) -> Path:
    """The bundled file of one released network (the authors' file name)."""
    return NETWORKS_DIR / (f"{ALGORITHMS[algorithm]}_env_v1_all_maps_number_1_seed_{seed}"
                           "_index_300.pth")


def published_state_dict(algorithm: str, seed: int) -> dict[str, torch.Tensor]:
    """One released network's weights under :func:`~ccrl.agent.models.make_agent`'s key
    names. The authors saved some of them from a GPU, hence ``map_location``."""
    authors = torch.load(network_path(algorithm, seed), weights_only=True, map_location="cpu")
    renamed = {}
    for key, value in authors.items():
        prefix = next((p for p in KEY_PREFIXES if key.startswith(p)), None)
        if prefix is None:
            raise KeyError(f"{network_path(algorithm, seed)}: unknown layer {key!r}")
        renamed[KEY_PREFIXES[prefix] + key.removeprefix(prefix)] = value
    return renamed


def load_published_agent(algorithm: str, seed: int, **sizes) -> ActorValueOperator:
    """:func:`~ccrl.agent.models.make_agent` (the paper's network; ``sizes`` as
    :func:`~ccrl.agent.models.sizes_from_specs` gives them) with one released network's
    weights, every key matched (``strict``)."""
    agent = make_agent(**sizes)
    agent.load_state_dict(published_state_dict(algorithm, seed))
    return agent
