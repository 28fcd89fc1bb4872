"""Experiment machinery around the pure trainer: run directories, config files, checkpoints,
metrics, progress, plots and the training loop that `make train` and `make transfer` share."""
