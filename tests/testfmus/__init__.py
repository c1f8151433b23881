"""Small FMI 2.0 co-simulation FMUs written for tests, and the helper that builds them.

    path = build_test_fmu(FLAGCHECK / "flagcheck.c", FLAGCHECK / "modelDescription.xml", tmp_path)

compiles the C file against fmpy's FMI 2.0 headers and fmi2_common.h (gcc -std=c99 -Wall
-Wextra -Werror)
into a shared library named after the model description's modelIdentifier and zips it
with the model description (and the source, under sources/) into
`<out_dir>/<modelIdentifier>.fmu`.  Sources and model descriptions may also be given as
text (a str), so that a test can write a variant inline.

flagcheck/: one Real input u, one Real output y = integral of u; can get and set its
state; refuses fmi2SetFMUstate to a state older than the last fmi2DoStep called with
noSetFMUStatePriorToCurrentPoint = fmi2True.

typed/: a variable of every FMI 2.0 type (Real, Integer, Enumeration, Boolean, String)
as inputs, state outputs and direct-feedthrough outputs, a String parameter, and
fmi2Discard (terminated) from the step that would pass its parameter discard_at
(typed/typed.c says what each variable is).  `typed_fmu` builds it, or a variant that
declares canGetAndSetFMUstate = false (and refuses fmi2GetFMUstate if asked anyway) or
canHandleVariableCommunicationStepSize = false.

typed3/: the FMI 3.0 sibling of typed/ (fmiVersion 3.0, built against fmpy's FMI 3.0
headers, its binary under binaries/x86_64-linux/): Float64, Int32, Boolean, String and
Binary inputs and outputs, Float64 and Int32 arrays, direct feedthrough, fmi3Discard at
discard_at, FMU states that serialize (typed3/typed3.c says what each variable is).
`typed3_fmu` builds it.
"""
from __future__ import annotations

import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
FLAGCHECK = HERE / "flagcheck"
TYPED = HERE / "typed"
COMMON_HEADER = "fmi2_common.h"  # the FMI calls both test FMUs answer alike (#include'd by each)


def fmpy_headers() -> Path:
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


def _text(src: str | Path) -> str:
    return src.read_text() if isinstance(src, Path) else src


def build_test_fmu(c_source: str | Path, model_description_xml: str | Path, out_dir: str | Path | None = None,
                   extra_cflags: tuple[str, ...] = ()) -> Path:
    """Compile `c_source` (a file, or C text) and pack it with `model_description_xml`
    (a file, or XML text) into out_dir/<modelIdentifier>.fmu; returns its path."""
    from fmpy import platform, platform_tuple
    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="testfmu-"))
    xml, c = _text(model_description_xml), _text(c_source)
    root = ET.fromstring(xml.encode())
    if root.get("fmiVersion") == "3.0":  # FMI 3.0 binaries are under the platform tuple
        platform = platform_tuple
    cs = root.find("CoSimulation")
    if cs is None:
        raise ValueError("the model description has no <CoSimulation> element")
    ident = cs.attrib["modelIdentifier"]
    build = out / f"{ident}.build"
    (build / "sources").mkdir(parents=True, exist_ok=True)
    (build / "binaries" / platform).mkdir(parents=True, exist_ok=True)
    src = build / "sources" / f"{ident}.c"
    src.write_text(c)
    lib = build / "binaries" / platform / f"{ident}.so"
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC", *extra_cflags,
                        f"-I{fmpy_headers()}", f"-I{HERE}", str(src), "-o", str(lib), "-lm"], capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"gcc failed on {ident}:\n{r.stderr}")
    fmu = out / f"{ident}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        z.write(lib, f"binaries/{platform}/{ident}.so")
        z.write(src, f"sources/{ident}.c")
        if f'#include "{COMMON_HEADER}"' in c:
            z.write(HERE / COMMON_HEADER, f"sources/{COMMON_HEADER}")
    return fmu


def flagcheck_fmu(out_dir: str | Path | None = None) -> Path:
    return build_test_fmu(FLAGCHECK / "flagcheck.c", FLAGCHECK / "modelDescription.xml", out_dir)


def typed_fmu(out_dir: str | Path | None = None, state: bool = True, variable_step: bool = True) -> Path:
    """The typed test FMU; `state=False`: declares canGetAndSetFMUstate = false (and its
    fmi2GetFMUstate / fmi2SetFMUstate return fmi2Error); `variable_step=False`: declares
    canHandleVariableCommunicationStepSize = false."""
    xml = (TYPED / "modelDescription.xml").read_text()
    if not state:
        xml = xml.replace('canGetAndSetFMUstate="true"', 'canGetAndSetFMUstate="false"')
    if not variable_step:
        xml = xml.replace('canHandleVariableCommunicationStepSize="true"', 'canHandleVariableCommunicationStepSize="false"')
    return build_test_fmu(TYPED / "typed.c", xml, out_dir, () if state else ("-DNO_STATE",))


TYPED3 = HERE / "typed3"


def typed3_fmu(out_dir: str | Path | None = None) -> Path:
    """The FMI 3.0 typed test FMU (typed3/)."""
    return build_test_fmu(TYPED3 / "typed3.c", TYPED3 / "modelDescription.xml", out_dir)
