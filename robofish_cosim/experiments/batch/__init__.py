"""Batches of independent runs on one execution layer (local workers or Ray): sweep files and
sweeps (`robofish sweep`), tune files and the DQN hyperparameter search (`robofish tune`)."""
