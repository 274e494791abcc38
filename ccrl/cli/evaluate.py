"""``ccrl-evaluate [overrides]``: the Hydra entry point of :func:`ccrl.experiments.evaluate.run`."""

from __future__ import annotations

import sys

import hydra
from hydra import compose, initialize_config_module
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ccrl.cli.overrides import check_sweep, without_hydra_overrides
from ccrl.env.buildings import GenerationError
from ccrl.env.maps import MapError
from ccrl.experiments.evaluate import run
from ccrl.experiments.evaluation_config import check_config
from ccrl.training.checkpoint import CheckpointError
from ccrl.training.config import ConfigError, override_error, register_help_resolver

register_help_resolver()  # --help lists every key (conf/ccrl_help.yaml)


def check_overrides(overrides: list[str]) -> None:
    """Compose the config from command-line overrides once before Hydra does, so that an
    unknown key or a bad value gets a one-line :class:`ConfigError` instead of Hydra's
    multi-line report; with ``-m``, every job of the sweep (:func:`check_sweep`). Hydra's
    own keys and flags are left to Hydra."""
    flags = {arg for arg in overrides if arg.startswith("-")}
    if flags and not flags <= {"-m", "--multirun"}:
        return  # --help, --cfg, --config-dir ...: Hydra's business
    with initialize_config_module("ccrl.conf", version_base=None):
        if flags:
            check_sweep("evaluate", [arg for arg in overrides if arg not in flags],
                        lambda cfg: check_config(OmegaConf.to_object(cfg)))
            return
        try:
            cfg = compose("evaluate", overrides=without_hydra_overrides(overrides))
        except (HydraException, OmegaConfBaseException) as error:
            raise override_error(error) from None
    check_config(OmegaConf.to_object(cfg))


@hydra.main(config_path="pkg://ccrl.conf", config_name="evaluate", version_base=None)
def _hydra_main(cfg: DictConfig) -> None:
    try:
        run(OmegaConf.to_object(cfg), HydraConfig.get().runtime.output_dir)
    except (ConfigError, CheckpointError, MapError, GenerationError) as error:
        print(f"ccrl-evaluate: error: {error}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    """``ccrl-evaluate [overrides]`` / ``python -m ccrl.cli.evaluate [overrides]``."""
    try:
        check_overrides(sys.argv[1:])
    except ConfigError as error:
        print(f"ccrl-evaluate: error: {error}", file=sys.stderr)
        sys.exit(2)
    _hydra_main()


if __name__ == "__main__":
    main()
