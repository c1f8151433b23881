"""Build the FMI 2.0 co-simulation FMUs of RoboFish from C with gcc.

Each model folder under ``fmu_src/`` (one with a ``model.toml``) becomes
``fmus/<Model>.fmu``: the variables are read from ``model.toml``, ``variables.h`` and
``modelDescription.xml`` are generated from them, ``fmu_src/common/fmi2_wrapper.c`` and
the model's C files (``model.c``, and e.g. ncpg's ``ncpg_core.c``) are compiled against
the FMI headers that the installed fmpy ships, and the archive holds
``binaries/linux64/``, ``sources/`` and
``documentation/``.  Where Debian's MinGW-w64 cross compiler is installed
(``gcc-mingw-w64-x86-64``; ``make win64-tools``) the same sources are also
cross-compiled into ``binaries/win64/<Model>.dll`` (not for the sanitizer build); without
it the build says so and the FMU carries linux64 alone.  Any compiler warning, any
problem that ``fmpy.validate_fmu`` reports, or a DLL that exports anything but the FMI
2.0 functions or needs a DLL Windows does not ship, stops the build.  A build of all the
models also compiles the master's stepping kernel into ``fmus/native/`` (native_kernel.py).

    python build_fmus.py [--sanitize] [--win64 auto|on|off] [--out DIR] [--fmi-version 2|3|both] [MODEL ...]

``--fmi-version 3`` (or ``both``) builds the FMI 3.0 twins on ``fmu_src/common/fmi3_wrapper.c``
into ``<out>/fmi3/<Model>.fmu`` (binaries/x86_64-linux, and x86_64-windows as for win64), beside the FMI 2.0 FMUs, whose
paths do not change (docs/interop.md, "FMI 3.0 twins").

``--model-dir DIR`` builds a user's models instead (`robofish new-fmu NAME` writes one):
``DIR`` itself when it holds a ``model.toml``, else each subfolder that does, with the same
flags and the same ``fmu_src/common/`` wrapper, each into its model folder's ``fmus/``
(``DIR/fmus/`` for a single model) unless ``--out`` names one folder for all.

    python build_fmus.py --model-dir DIR [--sanitize] [--win64 auto|on|off] [--out DIR] [MODEL ...]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
from pathlib import Path

from .compile import CROSS_CC, ENV_WIN64, compile_model, compile_win64, win64_mode, win64_wanted
from .documentation import documentation
from .header import fmi3_variables_header, variables_header
from .model_xml import model_description
from .model_xml3 import PLATFORM_TUPLES, instantiation_token, model_description3
from .native_kernel import build_kernel
from .pack import pack
from .errors import BuildError
from .schema import load_model
from .sources import DEFAULT_OUT, ROOT, SRC, archive_sources, model_folders, source_date
from .validate import check_win64_binary, validate_archive

NO_CROSS_COMPILER = (f"note: {CROSS_CC} not found: the FMUs carry binaries/linux64 only "
                     "(install Debian's gcc-mingw-w64-x86-64, e.g. `make win64-tools`, for binaries/win64)")


#: Where the FMI 3.0 twins go, below the output folder of the FMI 2.0 FMUs (whose paths
#: stay ``<out>/<Model>.fmu``): ``fmus/fmi3/NCPG.fmu``, ``fmus/sanitize/fmi3/NCPG.fmu``.
FMI3_SUBDIR = "fmi3"
#: ``--fmi-version``'s choices, and the versions each builds.
FMI_VERSIONS = {"2": (2,), "3": (3,), "both": (2, 3)}


def build_model(folder: Path, out_dir: Path, sanitize: bool = False, validate: bool = True,
                win64: bool | None = None, fmi_version: int = 2) -> Path:
    """Build one model folder into ``out_dir/<Model>.fmu`` and return its path.

    ``win64``: also cross-compile ``binaries/win64`` (True), not (False), or where the
    cross compiler is found and ``$ROBOFISH_WIN64`` allows (None; never for ``sanitize``).
    The linux64 binary is compiled the same way either way.  The archive is written
    beside the target as ``<Model>.fmu.part`` and only replaces the previous FMU once it
    has been validated.  ``fmi_version`` 3: the FMI 3.0 twin on ``fmi3_wrapper.c``
    (binaries/x86_64-linux, and binaries/x86_64-windows for ``win64``)."""
    model = load_model(folder)
    win64 = win64_wanted(sanitize) if win64 is None else (win64 and not sanitize)
    if fmi_version == 3:
        return _build_fmi3(model, out_dir, sanitize, validate, win64)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = out_dir / f"{model.name}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"build_{model.name}_") as tmp:
        gen = Path(tmp) / "gen"
        gen.mkdir()
        (gen / "variables.h").write_text(variables_header(model))
        lib = Path(tmp) / f"{model.name}.so"
        compile_model(model, gen, lib, sanitize)
        libs = {"linux64": lib}
        if win64:
            dll = Path(tmp) / f"{model.name}.dll"
            compile_win64(model, gen, dll)
            check_win64_binary(dll, model.name)
            libs["win64"] = dll
        sources = archive_sources(model.folder, gen / "variables.h")
        part = fmu.with_suffix(".fmu.part")
        pack(part, model, model_description(model, list(sources), source_date(model.folder)), libs, sources,
             documentation(model))
        _validate_into_place(part, fmu, model.name, validate)
    return fmu


def _build_fmi3(model, out_dir: Path, sanitize: bool, validate: bool, win64: bool) -> Path:
    """The FMI 3.0 twin of ``model`` into ``out_dir/<Model>.fmu`` (see `build_model`)."""
    model = dataclasses.replace(model, guid=instantiation_token(model.guid))
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = out_dir / f"{model.name}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"build3_{model.name}_") as tmp:
        gen = Path(tmp) / "gen"
        gen.mkdir()
        (gen / "variables.h").write_text(variables_header(model))
        (gen / "variables3.h").write_text(fmi3_variables_header(model))
        lib = Path(tmp) / f"{model.name}.so"
        compile_model(model, gen, lib, sanitize, fmi_version=3)
        libs = {"linux64": lib}
        if win64:
            dll = Path(tmp) / f"{model.name}.dll"
            compile_win64(model, gen, dll, fmi_version=3)
            check_win64_binary(dll, model.name, fmi_version=3)
            libs["win64"] = dll
        sources = archive_sources(model.folder, gen / "variables.h", gen / "variables3.h")
        part = fmu.with_suffix(".fmu.part")
        pack(part, model, model_description3(model, model.guid, source_date(model.folder)), libs,
             sources, documentation(model, fmi_version=3), platform_folders=PLATFORM_TUPLES)
        _validate_into_place(part, fmu, model.name, validate)
    return fmu


def _validate_into_place(part: Path, fmu: Path, name: str, validate: bool) -> None:
    if validate:
        try:
            validate_archive(part, name)
        except BuildError:
            part.unlink()
            raise
    os.replace(part, fmu)


def fmi_out(out_dir: Path, fmi_version: int) -> Path:
    """The folder an FMU of ``fmi_version`` is built into, for ``out_dir`` of the FMI 2.0 ones."""
    return out_dir / FMI3_SUBDIR if fmi_version == 3 else out_dir


def build_all(out_dir: Path = DEFAULT_OUT, sanitize: bool = False, models: list[str] | None = None,
              win64: bool | None = None, fmi_versions: tuple[int, ...] = (2,)) -> list[Path]:
    """Build every model (or the named ones) into ``out_dir`` (``win64`` as for `build_model`),
    for each of ``fmi_versions`` (the FMI 3.0 twins into `fmi_out`), and with all the FMI 2.0
    ones (not for the sanitizer build) the master's stepping kernel."""
    folders = model_folders()
    if not folders:
        raise BuildError(f"no model folders (*/model.toml) under {SRC}: build from a source checkout")
    built = [build_model(f, fmi_out(out_dir, v), sanitize, win64=win64, fmi_version=v)
             for v in fmi_versions for f in _named(folders, models)]
    if not models and not sanitize and 2 in fmi_versions:
        built.append(build_kernel(out_dir))
    return built


def _named(folders: list[Path], models: list[str] | None) -> list[Path]:
    """The folders of the ``models`` named (all without names), in the order named."""
    if not models:
        return folders
    by_name = {load_model(f).name: f for f in folders}
    missing = [m for m in models if m not in by_name]
    if missing:
        raise BuildError(f"unknown model(s) {missing}: expected some of {sorted(by_name)}")
    return [by_name[m] for m in models]


def model_dir_folders(model_dir: Path) -> list[Path]:
    """The model folders of a folder outside ``fmu_src/`` (``--model-dir``): the folder
    itself when it holds a ``model.toml``, else each of its subfolders that does, sorted."""
    if not model_dir.is_dir():
        raise BuildError(f"--model-dir {model_dir}: no such folder: expected a model folder (one with a model.toml, "
                         "e.g. from `robofish new-fmu NAME`) or a folder of them")
    if (model_dir / "model.toml").is_file():
        return [model_dir]
    folders = sorted(p.parent for p in model_dir.glob("*/model.toml"))
    if not folders:
        raise BuildError(f"--model-dir {model_dir}: holds no model.toml, nor does any of its subfolders: expected a "
                         "model folder (e.g. from `robofish new-fmu NAME`) or a folder of them")
    return folders


def model_out(folder: Path) -> Path:
    """Where ``--model-dir`` builds a model folder's FMU without ``--out``: the folder's own
    ``fmus/`` (``DIR/fmus/`` when ``DIR`` is the model folder, ``DIR/NAME/fmus/`` for each of
    a folder of them), where the scenario `robofish new-fmu` writes beside it finds it."""
    return folder / "fmus"


def build_model_dir(model_dir: Path, out_dir: Path | None = None, sanitize: bool = False,
                    models: list[str] | None = None, win64: bool | None = None,
                    fmi_versions: tuple[int, ...] = (2,)) -> list[Path]:
    """Build the models of ``model_dir`` (`model_dir_folders`; or the named ones) into
    ``out_dir`` (default: each into `model_out`, ``sanitize/`` below it for the sanitizer
    build), with the project's flags and shared wrapper (the FMI 3.0 twins into `fmi_out`)."""
    folders = _named(model_dir_folders(model_dir), models)
    return [build_model(f, fmi_out(out_dir if out_dir is not None else
                                   (model_out(f) / "sanitize" if sanitize else model_out(f)), v),
                        sanitize, win64=win64, fmi_version=v)
            for v in fmi_versions for f in folders]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="build_fmus.py", description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", help="model names (default: all under fmu_src/, or of --model-dir)")
    ap.add_argument("--sanitize", action="store_true", help="build with ASan + UBSan into <out>/sanitize/")
    ap.add_argument("--win64", choices=["auto", "on", "off"], default=None,
                    help=f"binaries/win64 with {CROSS_CC}: auto (where it is found), on (required), off; "
                         f"default: ${ENV_WIN64} (1 on, 0 off, unset auto)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default: fmus/ of the checkout; with --model-dir: each model folder's fmus/)")
    ap.add_argument("--model-dir", type=Path, default=None,
                    help="build the models of this folder instead of fmu_src/'s: the folder itself if it holds a "
                         "model.toml, else each subfolder that does (e.g. from `robofish new-fmu NAME`)")
    ap.add_argument("--fmi-version", choices=sorted(FMI_VERSIONS), default="2",
                    help="FMI 2.0 FMUs (2, the default: <out>/<Model>.fmu), their FMI 3.0 twins (3: "
                         f"<out>/{FMI3_SUBDIR}/<Model>.fmu) or both")
    args = ap.parse_args(argv)
    versions = FMI_VERSIONS[args.fmi_version]
    if shutil.which("gcc") is None:
        print("error: gcc not found on PATH", file=sys.stderr)
        return 2
    if args.out is not None:
        out = args.out
    elif args.model_dir is None:
        out = DEFAULT_OUT
    else:
        out = None   # each model folder's own fmus/ (build_model_dir)
    if out is not None and args.sanitize:
        out = out / "sanitize"
    try:
        win64 = win64_wanted(args.sanitize, args.win64)
        if not args.sanitize and not win64 and win64_mode(args.win64) == "auto":
            print(NO_CROSS_COMPILER, file=sys.stderr)
        built = (build_model_dir(args.model_dir, out, args.sanitize, args.models, win64=win64, fmi_versions=versions)
                 if args.model_dir is not None else
                 build_all(out, args.sanitize, args.models, win64=win64, fmi_versions=versions))
        for p in built:
            print(f"built {p.relative_to(ROOT) if p.is_relative_to(ROOT) else p}")
    except BuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0
