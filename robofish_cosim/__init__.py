"""RoboFish co-simulation: FMI 2.0 pike and N-CPG FMUs stepped together under fmpy.

Importing the package registers the Gymnasium env ids (`envs.register`) for whoever uses
gymnasium, without importing gymnasium itself: where gymnasium is already imported they are
registered at once; otherwise when gymnasium is first imported (`_AfterImport` below), so that
a command that never uses the env (`robofish run`, a sweep worker) does not pay gymnasium's and
the env package's import (BENCHMARKS.md, "Short runs")."""
import sys

__version__ = "0.1.0"

_ENVS = __name__ + ".envs"


def _complete(name: str, just_done: str | None = None) -> bool:
    """Module `name` is imported and done executing (`just_done`: the module whose execution
    just ended, which the import system marks done only when its finder returns)."""
    module = sys.modules.get(name)
    return module is not None and (name == just_done or not getattr(module.__spec__, "_initializing", False))


def _register_envs(just_done: str | None = None) -> bool:
    """Register the env ids now if gymnasium and the env package can both be had whole; True
    if they are registered.  (Registering twice does nothing: `envs.register` skips known ids.)"""
    if not _complete("gymnasium", just_done) or (_ENVS in sys.modules and not _complete(_ENVS, just_done)):
        return False  # (the env package is importing gymnasium: registered when it is done)
    try:
        from .envs import register
        register()
    finally:  # registered, or failing loudly: either way once
        sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _AfterImport)]
    return True


class _AfterImport:  # (a meta path finder: importlib.abc's base class alone costs 20 ms to import)
    """Registers the env ids as soon as gymnasium (or the env package, which imports it) has
    been imported, then leaves sys.meta_path.  It finds nothing itself: it asks the finders
    after it and wraps the found module's execution."""

    WATCHED = ("gymnasium", _ENVS)

    def find_spec(self, name, path=None, target=None):
        if name not in self.WATCHED or self not in sys.meta_path:
            return None
        for finder in sys.meta_path[sys.meta_path.index(self) + 1:]:
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find is not None else None
            if spec is not None:
                break
        else:
            return None
        run = getattr(spec.loader, "exec_module", None)
        if run is not None:
            def exec_module(module):
                run(module)
                _register_envs(just_done=name)
            spec.loader.exec_module = exec_module  # (this spec's own loader object)
        return spec


if not _register_envs():
    sys.meta_path.insert(0, _AfterImport())
