"""The build's error type: `BuildError`, raised by every stage with the file and what was wrong."""
from __future__ import annotations


class BuildError(Exception):
    """A build problem, with the file and what was wrong."""
