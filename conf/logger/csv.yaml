# torchrl CSVLogger: one CSV per scalar under <run>/logs/<algo>/scalars/.
defaults:
  - csv_schema
