"""Verbs whose handler lives in the experiments, imported only when the verb runs."""
from __future__ import annotations


def lazy_verb(module: str, function: str):
    """A verb implemented by `robofish_cosim.<module>.<function>(args)`, imported when used
    (torch and matplotlib stay out of `robofish build`)."""
    def verb(args) -> int:
        import importlib
        return getattr(importlib.import_module(f"..{module}", __package__), function)(args)
    return verb
