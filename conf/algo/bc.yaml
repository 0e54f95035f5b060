# Behaviour cloning: cross-entropy on the labelled demos with a validation split by
# episode and early stopping (best validation weights kept).
#   algo=bc algo.epochs=100 algo.patience=5 algo.loss.label_smoothing=0.1
defaults:
  - /_schemas/algo/bc@_here_

epochs: 200
batch_size: 256
lr: 1.0e-3
val_fraction: 0.25
patience: 10
