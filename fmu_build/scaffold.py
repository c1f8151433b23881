"""A new C FMU project from the template (``robofish new-fmu NAME [--out DIR]``).

`new_fmu` writes ``DIR/NAME/`` from ``fmu_build/template/``: ``model.toml``, ``model.c``,
``model_state.h``, ``doc.md`` (a first-order lag on one joint angle, built on the shared
wrapper ``fmu_src/common/``), ``README.md`` (how to build, couple and run it) and
``scenario.toml`` (the lag between the N-CPG and the pike on joint 4, through a
``[system]`` table).  ``robofish build --model-dir DIR/NAME`` (or ``--model-dir DIR``)
builds it into ``DIR/NAME/fmus/NAME.fmu``, where the scenario finds it.

The template's files hold placeholders (``@NAME@`` the model name, ``@INSTANCE@`` its
instance name in the scenario, ``@GUARD@`` the header guard's prefix).  The folder is
written whole into a temporary sibling and renamed into place, so that it appears complete
or not at all; an existing non-empty folder is refused and left as it was.
"""
from __future__ import annotations

import argparse
import keyword
import os
import re
import secrets
import shutil
import sys
from pathlib import Path

from .errors import BuildError
from .sources import PACKAGE, SRC

TEMPLATE = PACKAGE / "template"
TEMPLATE_FILES = ("model.toml", "model.c", "model_state.h", "doc.md", "README.md", "scenario.toml")
PLACEHOLDER = re.compile(r"@[A-Z_]+@")
#: Longest model name: it prefixes the C symbols and names the binary and the .fmu.
MAX_NAME = 64
#: C99's keywords (and Python's: the name becomes fmpy's ``modelIdentifier`` too, never a
#: Python name, but a keyword as a model name only invites trouble).
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "_Bool _Complex _Imaginary".split())
#: Macros and objects of the C headers the wrapper includes that a model name, pasted into
#: the model's C symbol names, would expand or shadow (the build's gcc catches any other).
C_RESERVED = frozenset("NAN INFINITY HUGE_VAL HUGE_VALF HUGE_VALL EOF NULL BUFSIZ errno stdin stdout stderr "
                       "assert bool true false".split())


class ScaffoldError(BuildError):
    """Why a new FMU project cannot be written (a bad name, an occupied folder)."""


def project_models() -> dict[str, str]:
    """The project's own model names by their lower-case form (``pike``: ``Pike``), from
    the folder names under ``fmu_src/`` and their ``[model] name``s, without parsing them
    any further (a broken one is the build's to report)."""
    import tomllib
    names = {}
    for toml in sorted(SRC.glob("*/model.toml")):
        names[toml.parent.name.lower()] = toml.parent.name
        try:
            name = tomllib.loads(toml.read_text())["model"]["name"]
        except (OSError, KeyError, TypeError, tomllib.TOMLDecodeError):
            continue
        if isinstance(name, str):
            names[name.lower()] = name
    return names


def check_name(name: str) -> str:
    """``name`` if it can name a model (a C identifier, not a keyword, not reserved, not
    one of the project's models in any case), else `ScaffoldError` saying why."""
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        raise ScaffoldError(f"model name {name!r}: expected a C identifier starting with a letter (letters, digits, "
                            "'_'; it names the .fmu, its binary and prefixes its C symbols)")
    if len(name) > MAX_NAME:
        raise ScaffoldError(f"model name {name!r}: expected at most {MAX_NAME} characters")
    if name in C_KEYWORDS or name in C_RESERVED or keyword.iskeyword(name):
        raise ScaffoldError(f"model name {name!r}: expected a name that is not a C or Python keyword or a standard "
                            "C macro")
    if name.lower().startswith("fmi"):
        raise ScaffoldError(f"model name {name!r}: expected a name not starting with 'fmi' (the FMI standard's prefix)")
    models = project_models()
    if name.lower() in models:
        raise ScaffoldError(f"model name {name!r}: expected a name that is not one of the project's own models "
                            f"({', '.join(sorted(set(models.values())))}) in any case (the scenario's instance "
                            f"'{name.lower()}' would be theirs)")
    return name


def render(text: str, name: str) -> str:
    """A template file's text for model ``name``; every placeholder must be known."""
    values = {"@NAME@": name, "@INSTANCE@": name.lower(), "@GUARD@": name.upper()}
    out = PLACEHOLDER.sub(lambda m: values.get(m.group(0), m.group(0)), text)
    left = sorted(set(PLACEHOLDER.findall(out)))
    if left:
        raise ScaffoldError(f"{TEMPLATE}: unknown placeholders {left}: expected only {sorted(values)}")
    return out


def new_fmu(name: str, out_dir: Path | str = Path(".")) -> Path:
    """Write the project of a new FMU ``name`` into ``out_dir/name/`` and return that folder.

    Refuses (`ScaffoldError`, nothing written) a bad name, or a folder that exists and is
    not empty; an empty one is replaced by the new project."""
    check_name(name)
    out_dir = Path(out_dir)
    target = out_dir / name
    if target.exists() or target.is_symlink():
        if not target.is_dir() or target.is_symlink():
            raise ScaffoldError(f"{target}: exists and is not a folder: expected a new or empty folder for the project")
        if any(target.iterdir()):
            raise ScaffoldError(f"{target}: folder exists and is not empty: expected a new or empty folder "
                                "(nothing was written)")
    texts = {f: render((TEMPLATE / f).read_text(), name) for f in TEMPLATE_FILES}
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ScaffoldError(f"{out_dir}: cannot create the folder: {e.strerror}") from None
    tmp = out_dir / f".{name}.{secrets.token_hex(6)}.part"
    try:
        tmp.mkdir()
        for f, text in texts.items():
            (tmp / f).write_text(text)
        # rename(2) replaces an empty folder and refuses one that was filled meanwhile
        os.replace(tmp, target)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ScaffoldError(f"{target}: cannot write the project: {e.strerror or e}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def main(argv: list[str] | None = None) -> int:
    """``new-fmu NAME [--out DIR]``: 0 when written, 2 (one line on stderr) when refused."""
    ap = argparse.ArgumentParser(prog="robofish new-fmu", description=__doc__.splitlines()[0])
    ap.add_argument("name", help="the model name (a C identifier, e.g. LowPass)")
    ap.add_argument("--out", type=Path, default=Path("."), help="folder to create NAME/ in (default: .)")
    args = ap.parse_args(argv)
    return run(args.name, args.out)


def run(name: str, out: Path) -> int:
    """What ``new-fmu`` does once its arguments are parsed: 0 when written, 2 (one line on
    stderr) when refused."""
    try:
        folder = new_fmu(name, out)
    except ScaffoldError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(written_message(folder))
    return 0


def written_message(folder: Path) -> str:
    """What was written, and the commands that build and run it."""
    return (f"wrote {folder}/ ({', '.join(TEMPLATE_FILES)})\n"
            f"next: robofish build --model-dir {folder}   then: robofish run {folder / 'scenario.toml'}")


if __name__ == "__main__":
    sys.exit(main())
