# experiment=smoke with algo=bc: at most 20 epochs.
epochs: 20
patience: 5
