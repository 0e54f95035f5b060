# The YRC1000 robot behind the hardware UDP link. Not built yet: this config composes,
# and building the env stops with a clear message before any training.
defaults:
  - hardware_schema
