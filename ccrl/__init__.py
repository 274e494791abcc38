"""ccrl: cumulative curriculum reinforcement learning for autonomous exploration, on TorchRL."""

__version__ = "0.1.0"
