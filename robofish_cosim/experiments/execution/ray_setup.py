"""Ray for the execution layer (optional: `pip install 'robofish-cosim[ray]'`): whether it is
installed, whether a cluster answers at --ray's address, and a local Ray of one run that
listens on 127.0.0.1 only (`local_ray`: Ray turns a node address of 127.0.0.1 into the
machine's network address unless told it is a single-node Ray) and authenticates with a
token of this process's own (Ray's token authentication, without writing ~/.ray/auth_token).
"""
from __future__ import annotations

import contextlib
import os
import secrets

from ...errors import InputError

RAY_MISSING = ("--ray: Ray is not installed in this Python environment ({python}); install the optional "
               "extra with `pip install 'robofish-cosim[ray]'` (or `pip install ray`), or run without --ray "
               "(local worker processes)")


def check_ray_address(address: str, timeout: float = 5.0) -> None:
    """InputError unless something accepts a TCP connection at --ray's HOST:PORT within
    `timeout` s (ray.init would otherwise retry a dead address for minutes).  "auto" and
    "ray://..." addresses are left to Ray."""
    import socket
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise InputError(f"--ray {address!r}: expected 'auto' or a cluster's HOST:PORT (e.g. 10.0.0.5:6379)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise InputError(f"--ray {address}: no Ray cluster answers there ({e.strerror or e}); start one with "
                         "`ray start --head` (docs/ray.md) or give its address") from None


#: Ray's token for the local Rays this process starts (one per process: Ray's driver keeps
#: the first token it reads); a token of the user's own (RAY_AUTH_TOKEN) is used instead.
_LOCAL_RAY_TOKEN = secrets.token_hex(32)
#: What makes Ray keep a node on 127.0.0.1: Ray reads it at import (ray_constants) and
#: then gives a node the localhost address instead of the machine's network address.
_SINGLE_NODE_VARIABLE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


@contextlib.contextmanager
def single_node_ray_environment(ray):
    """While a local Ray runs: its processes (which inherit the environment; Ray starts
    workers as it needs them) and this driver take 127.0.0.1 as the node address and a
    token of this process's own."""
    saved = {k: os.environ.get(k) for k in (_SINGLE_NODE_VARIABLE, "RAY_AUTH_TOKEN")}
    os.environ[_SINGLE_NODE_VARIABLE] = "0"
    os.environ.setdefault("RAY_AUTH_TOKEN", _LOCAL_RAY_TOKEN)
    constants = getattr(getattr(ray, "_private", None), "ray_constants", None)
    had = getattr(constants, "ENABLE_RAY_CLUSTER", None)
    if had is not None:  # ray imported before the variable was set: tell this driver too
        constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if had is not None:
            constants.ENABLE_RAY_CLUSTER = had
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def local_ray(ray, workers: int) -> None:
    """ray.init for a Ray of this run only (inside `single_node_ray_environment`, until
    ray.shutdown): `workers` CPUs, a small object store (jobs and results are small), no
    dashboard, every process on 127.0.0.1."""
    ray.init(num_cpus=workers, object_store_memory=80 * 1024 ** 2, include_dashboard=False,
             _node_ip_address="127.0.0.1", log_to_driver=False, configure_logging=False)


def require_ray():
    """The `ray` module, or InputError saying how to install it."""
    try:
        import ray
    except ImportError:
        import sys
        raise InputError(RAY_MISSING.format(python=sys.executable)) from None
    return ray
