"""``ccrl-train [overrides]``: the Hydra entry point of :func:`ccrl.training.loop.train`.

``ccrl-train --help`` lists every key with its description and value (the schema's
``help`` texts, through the ``ccrl.keys`` resolver that :func:`register_configs` adds).
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ccrl.env.maps import MapError
from ccrl.training.checkpoint import CheckpointError
from ccrl.training.config import ConfigError, register_configs, to_config
from ccrl.training.loop import train

register_configs()


@hydra.main(config_path="pkg://ccrl.conf", config_name="config", version_base=None)
def _hydra_main(cfg: DictConfig) -> None:
    try:
        config = to_config(cfg)
        train(config, HydraConfig.get().runtime.output_dir)
    except (ConfigError, CheckpointError, MapError) as error:
        # A mistake in the command line: one line, no traceback.
        print(f"ccrl-train: error: {error}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    """``ccrl-train [overrides]`` / ``python -m ccrl.cli.train [overrides]``."""
    _hydra_main()


if __name__ == "__main__":
    main()
