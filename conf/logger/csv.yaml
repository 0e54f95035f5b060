# torchrl CSVLogger: one CSV per scalar under <run>/logs/<algo>/scalars/.
defaults:
  - /_schemas/logger/csv@_here_
