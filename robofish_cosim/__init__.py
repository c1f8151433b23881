"""RoboFish co-simulation: FMI 2.0 pike and N-CPG FMUs stepped together under fmpy."""
__version__ = "0.1.0"
