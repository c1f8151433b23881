"""Random FMI 3.0 call sequences (tests/c/fuzz3.c) against the sanitizer builds of the four
FMI 3.0 twins in one process: seeded and reproducible.  Every fmi3Error comes with a logged
message, fmi3GetFloat64 hands out finite numbers only, a refused fmi3SetFloat64 changes
nothing, another model's serialized state is never taken, and ASan/UBSan report nothing."""
from __future__ import annotations

import re
import zipfile

from fmpy import read_model_description

from fmi3_builds import MODELS, fmi3_sanitized  # noqa: F401 (the fixture)
from fmu_harness import build_driver, run_driver, sanitizer_clean

SEED = 20261222
SEQUENCES = 1500
CAUSALITY = {"parameter": "p", "input": "i", "output": "o"}


def write_meta(fmu, out) -> None:
    """One FMI 3.0 variable a line: vr type size causality min max (fuzz3.c's META)."""
    md = read_model_description(str(fmu))
    lines = []
    for v in md.modelVariables:
        size = int(v.dimensions[0].start) if v.dimensions else 1
        lo = v.min if v.min is not None else "-inf"
        hi = v.max if v.max is not None else "inf"
        lines.append(f"{v.valueReference} {v.type[0]} {size} {CAUSALITY.get(v.causality, 'x')} {lo} {hi}")
    out.write_text("\n".join(lines) + "\n")


def test_random_fmi3_call_sequences_break_nothing(fmi3_sanitized, tmp_path):
    exe = build_driver("fuzz3", tmp_path)
    args = []
    for m in MODELS:
        fmu = fmi3_sanitized[m]
        with zipfile.ZipFile(fmu) as z:
            z.extractall(tmp_path / m)
        write_meta(fmu, tmp_path / f"{m}.meta")
        args += [str(tmp_path / m / "binaries" / "x86_64-linux" / f"{m}.so"),
                 read_model_description(str(fmu)).instantiationToken, str(tmp_path / f"{m}.meta")]
    r = run_driver(exe, [str(SEED), str(SEQUENCES), *args], timeout=600)
    assert r.returncode == 0 and sanitizer_clean(r), r.stdout[-3000:] + r.stderr[-6000:]
    m = re.search(r"fuzz3 OK: seed \d+, (\d+) sequences, (\d+) calls, (\d+) resealed states refused", r.stdout)
    assert m and int(m.group(1)) == SEQUENCES and int(m.group(2)) > 20 * SEQUENCES, r.stdout
    assert int(m.group(3)) > 0, r.stdout   # the content checks behind a valid checksum ran
    print(m.group(0))
