"""Finding gaits: DQN training (`robofish train`), PSO / CMA-ES / TPE (`robofish optimize`), the
optima of each model configuration re-measured in steady and long swimming, the pike's
calibration (`robofish calibrate`), and the provenance of stored results."""
