"""The robot's controller taken out of the co-simulation: the N-CPG and a trained agent as a C99
firmware library (`robofish export-firmware`)."""
