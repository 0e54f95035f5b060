"""peg-torchrl: imitation learning for micrometre-clearance peg-in-hole insertion."""

__version__ = "0.1.0"
