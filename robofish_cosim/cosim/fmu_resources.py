"""What an FMU object (FMI 2.0 or 3.0) holds outside Python, and freeing it once (`FMUResources`)."""
from __future__ import annotations

import ctypes
import os
import shutil

from fmpy.fmi2 import FMU2Slave


class FMUResources:
    """What an FMU object holds outside Python: the loaded library and instance, the FMU
    states handed out and not freed yet, the extracted folder.  `release` frees all of
    it once (FMU.close, or the FMU's finalizer at garbage collection or interpreter exit)."""

    def __init__(self, unzip_dir: str, own_unzip: bool):
        self.pid = os.getpid()  # a forked child leaves its parent's instance and folder alone
        self.unzip_dir = unzip_dir
        self.own_unzip = own_unzip
        self.slave: FMU2Slave | None = None
        self.callbacks = None       # kept alive while the instance lives (C holds pointers to it)
        self.log = None             # the instance's FMULog, which _ROUTES holds weakly
        self.instantiated = False
        self.states: dict[int, ctypes.c_void_p] = {}
        self.free_state = "fmi2FreeFMUstate"  # the entry point freeing a state (fmi3FreeFMUState for FMI 3.0)

    def release(self) -> None:
        if os.getpid() != self.pid:
            return
        s = self.slave
        try:
            if s is not None:
                if self.instantiated:
                    for state in list(self.states.values()):
                        getattr(s.dll, self.free_state)(s.component, ctypes.byref(state))
                    self.states.clear()
                    self.instantiated = False
                    s.freeInstance()  # fmi2FreeInstance (fmi3FreeInstance), then unload the library
                else:
                    s.freeLibrary()
                self.slave = None
        finally:
            if self.own_unzip:
                shutil.rmtree(self.unzip_dir, ignore_errors=True)
