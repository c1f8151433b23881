"""RoboFish co-simulation: FMI 2.0 pike and N-CPG FMUs stepped together under fmpy."""
__version__ = "0.1.0"


def _register_envs() -> None:
    try:
        import gymnasium  # noqa: F401
    except ImportError:  # the FMU tools work without gymnasium
        return
    from .envs import register
    register()


_register_envs()
