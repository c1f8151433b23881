# make demo: build the FMUs and run the default job.   make test: the whole test suite.
# Both create .venv on first use; torch 2.13.0 (the CPU build on this machine's disk)
# is installed before anything else so that no CUDA build is ever pulled in.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# each set-up step says what it does and, when done, how long it took (tools/step.sh)
STEP := bash tools/step.sh

.PHONY: demo test fmus bytecode venv clean win64-gcc wine win64-tools firmware-tools

$(STAMP): pyproject.toml
	@test -x $(PY) || $(STEP) 'create $(VENV)' $(PYTHON) -m venv $(VENV)
	@$(STEP) 'upgrade pip' $(PY) -m pip install -q --upgrade pip
	@$(STEP) 'install torch 2.13.0 (the CPU build)' $(PY) -m pip install -q torch==2.13.0
	@$(STEP) 'install the project with its test, ray, tune, sb3 and console extras' $(PY) -m pip install -q -e '.[test,ray,tune,sb3,console]'
	@touch $(STAMP)

venv: $(STAMP)

# binaries/win64: Debian's MinGW-w64 cross compiler, installed with apt where it is
# missing and apt can (root or password-less sudo; tools/apt_ensure.sh bounds the time and
# never fails).  Without it the build packs binaries/linux64 alone and says so.
# ROBOFISH_WIN64=0 skips both the install and the win64 build.  wine (for
# tests/test_win64.py, which runs the DLLs under it) only for `make test`.
win64-gcc:
	@if [ "$${ROBOFISH_WIN64:-}" != 0 ]; then $(STEP) 'MinGW-w64 for the win64 binaries' bash tools/apt_ensure.sh 'x86_64-w64-mingw32-gcc=gcc-mingw-w64-x86-64'; fi

wine:
	@if [ "$${ROBOFISH_WIN64:-}" != 0 ]; then $(STEP) 'wine for the win64 tests' bash tools/apt_ensure.sh 'wine64|wine|/usr/lib/wine/wine64=wine64'; fi

win64-tools: win64-gcc wine

# The robot's firmware (robofish export-firmware, docs/firmware.md): Debian's Cortex-M
# cross compiler with newlib's math.h/libm, and QEMU to run the equivalence vectors on a
# Cortex-M4F (tests/test_firmware_arm.py; it skips, saying so, where they are missing).
# ROBOFISH_FIRMWARE=0 skips the install.
firmware-tools:
	@if [ "$${ROBOFISH_FIRMWARE:-}" != 0 ]; then APT_TIMEOUT=$${APT_TIMEOUT:-480} APT_BUDGET=$${APT_BUDGET:-900} $(STEP) 'the Cortex-M cross compiler and QEMU' bash tools/apt_ensure.sh 'arm-none-eabi-gcc=gcc-arm-none-eabi' \
		'/usr/lib/arm-none-eabi/newlib=libnewlib-arm-none-eabi' 'qemu-system-arm=qemu-system-arm'; fi

# Locating an FMU never builds one: build here (into ROBOFISH_FMU_DIR if set, else fmus/);
# the test session (tests/conftest.py) also rebuilds whatever is missing or stale.
fmus: $(STAMP) win64-gcc
	@$(STEP) 'build the FMUs' $(VENV)/bin/robofish build
	@$(STEP) 'build the FMUs under ASan + UBSan' $(VENV)/bin/robofish build --sanitize

# the project's own modules as bytecode: an editable install writes none, and where
# PYTHONDONTWRITEBYTECODE is set (as on these machines) every command would compile them
# again at start-up (about a third of a second of `robofish run`); stale files are ignored
bytecode: $(STAMP)
	@$(PY) -m compileall -q robofish_cosim agents fmu_build studies

demo: fmus bytecode
	$(VENV)/bin/robofish plot cpg --out out/demo
	$(VENV)/bin/robofish run scenarios/calm.toml --out out/demo

# two pytest-xdist workers (the machines have 2 cores), each test file on one worker so that
# its module fixtures are built once; the FMUs are built above, before the workers start
test: wine firmware-tools fmus bytecode
	$(PY) -m pytest -q -n 2 --dist loadfile

clean:
	rm -rf fmus out .pytest_cache
