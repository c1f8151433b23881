"""The transcribed measurements in docs/data/ (docs/validation.md): every CSV parses, every
row says where its number comes from (a source listed in sources.csv) and how it was
obtained (a known method), every number has a unit, and every source is cited in
docs/validation.md."""
from __future__ import annotations

import csv
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "docs" / "data"
SOURCES = DATA / "sources.csv"
#: studies/results.py's per-seed table of the optimisers, not a measurement
GENERATED = {DATA / "results_seeds.csv"}
MEASUREMENT_FILES = sorted(p for p in DATA.glob("*.csv") if p != SOURCES and p not in GENERATED)

MEASUREMENT_COLUMNS = ["source_id", "quantity", "value", "low", "high", "unit", "condition", "method",
                       "uncertainty", "evidence"]
SOURCE_COLUMNS = ["source_id", "citation", "doi_or_id", "what_was_measured", "reached_via"]
#: how a number was obtained
METHODS = {
    "quoted",                 # stated in the source's own text (abstract or body)
    "quoted-secondary",       # stated by another publication or report that cites the source
    "computed-from-quoted",   # arithmetic on quoted numbers; the formula is in `evidence`
    "figure",                 # read from a figure; `uncertainty` says how well
    "raw-dataset",            # computed from a public raw data set; `evidence` names it
}


def _rows(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def _number(s: str) -> float | None:
    return None if s.strip() == "" else float(s)


def test_there_are_measurements_from_at_least_two_independent_sources():
    assert MEASUREMENT_FILES, "no measurement CSV in docs/data"
    ids = {r["source_id"] for p in MEASUREMENT_FILES for r in _rows(p)[1]}
    assert len(ids - {"seed"}) >= 2


def test_sources_parse_and_are_complete():
    header, rows = _rows(SOURCES)
    assert header == SOURCE_COLUMNS
    ids = [r["source_id"] for r in rows]
    assert len(ids) == len(set(ids)), "duplicate source_id"
    for r in rows:
        for key in SOURCE_COLUMNS:
            assert r[key] and r[key].strip(), f"sources.csv {r['source_id']}: empty {key}"
        assert len(r["citation"]) > 40, f"{r['source_id']}: a full citation, please"


@pytest.mark.parametrize("path", MEASUREMENT_FILES, ids=lambda p: p.name)
def test_every_row_has_a_source_a_method_and_a_unit(path):
    header, rows = _rows(path)
    assert header == MEASUREMENT_COLUMNS, f"{path.name}: columns {header}"
    assert rows, f"{path.name}: no rows"
    known = {r["source_id"] for r in _rows(SOURCES)[1]}
    for i, r in enumerate(rows, start=2):
        where = f"{path.name}:{i}"
        assert None not in r and all(v is not None for v in r.values()), f"{where}: wrong number of fields"
        assert r["source_id"] in known, f"{where}: source {r['source_id']!r} not in sources.csv"
        assert r["method"] in METHODS, f"{where}: method {r['method']!r} not one of {sorted(METHODS)}"
        assert r["unit"].strip(), f"{where}: no unit (dimensionless numbers say 1)"
        assert r["quantity"].strip() and r["condition"].strip(), f"{where}: say what and under which conditions"
        assert r["evidence"].strip(), f"{where}: the quote or the formula"
        assert r["uncertainty"].strip(), f"{where}: uncertainty (or 'none stated')"
        if r["method"] == "figure":
            assert r["uncertainty"] != "none stated", f"{where}: a number read from a figure needs its uncertainty"
        value, low, high = (_number(r[k]) for k in ("value", "low", "high"))
        assert value is not None or (low is not None and high is not None), f"{where}: no number"
        for x in (value, low, high):
            assert x is None or math.isfinite(x)
        if low is not None and high is not None:
            assert low <= high, f"{where}: low > high"
            if value is not None:
                assert low <= value <= high


def test_every_source_is_used_and_cited_in_the_document():
    text = (ROOT / "docs" / "validation.md").read_text()
    used = {r["source_id"] for p in MEASUREMENT_FILES for r in _rows(p)[1]}
    for r in _rows(SOURCES)[1]:
        assert r["source_id"] in used, f"{r['source_id']} lists no number"
        if r["source_id"] != "seed":
            surname = r["citation"].split(",")[0]
            assert surname in text, f"{surname} ({r['source_id']}) not cited in docs/validation.md"


def test_computed_rows_agree_with_the_quoted_ones():
    """The arithmetic of the computed-from-quoted rows, redone."""
    rows = {(r["source_id"], r["quantity"]): float(r["value"]) for p in MEASUREMENT_FILES
            for r in _rows(p)[1] if r["value"].strip()}
    assert rows["zhu2019", "stride_bl_per_beat_at_fmax"] == pytest.approx(
        rows["zhu2019", "speed_bl_at_fmax"] / rows["zhu2019", "max_tail_beat_frequency"], rel=5e-3)
    assert rows["zhu2019", "speed_at_fmax"] == pytest.approx(
        rows["zhu2019", "speed_bl_at_fmax"] * rows["zhu2019", "body_length"], rel=5e-3)
    assert rows["xiong2022", "body_length"] == pytest.approx(
        rows["xiong2022", "speed"] / rows["xiong2022", "speed_bl"], rel=5e-3)
    assert rows["berlinger2021", "body_length"] == pytest.approx(
        rows["berlinger2021", "top_speed"] / rows["berlinger2021", "top_speed_bl"], rel=5e-3)


def test_tail_tip_geometry_from_the_fmu_parameters():
    spec = importlib.util.spec_from_file_location("docs_validation", ROOT / "studies" / "validation.py")
    validation = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(validation)
    g = validation.pike_geometry()
    assert g["body_length"] == pytest.approx(g["head_length"] + sum(g["links"]) + g["chord"])
    straight = validation.tail_tip(np.array([1.0]), np.array([2.0]), np.array([math.pi / 2]), np.zeros((1, 4)), g)
    # heading +y: the tail tip lies behind the head origin, at -y
    behind = g["body_length"] - g["head_length"] / 2
    assert straight[0] == pytest.approx([1.0, 2.0 - behind], abs=1e-12)


def test_servo_envelope_is_the_standard_presets():
    """The servo-load metric's envelope comes from the preset, not a copied number."""
    from robofish_cosim.cosim.servo_system import SERVO_PRESETS
    spec = importlib.util.spec_from_file_location("docs_validation", ROOT / "studies" / "validation.py")
    validation = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(validation)
    standard = SERVO_PRESETS["standard"]
    assert validation.SERVO_STALL_NM == standard["stall_torque"]
    assert validation.SERVO_OMEGA0 == standard["no_load_speed"]
