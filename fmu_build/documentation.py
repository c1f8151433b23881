"""``documentation/index.html``: the model's ``doc.md`` (Markdown) and a table of its variables."""
from __future__ import annotations

import html

import markdown

from .schema import FMI3_TIME_VR, FMI3_TYPES, Model, fmi3_variables

# doc.md uses headings, paragraphs, lists, pipe tables, fenced code and inline code/bold.
MARKDOWN_EXTENSIONS = ["tables", "fenced_code", "sane_lists"]
STYLE = ("body{font-family:sans-serif;max-width:60em;margin:auto}table{border-collapse:collapse}"
         "td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}")
COLUMNS = ("name", "vr", "type", "causality", "variability", "start", "unit", "range", "description")


def markdown_to_html(text: str) -> str:
    return markdown.markdown(text, extensions=MARKDOWN_EXTENSIONS, output_format="html")


def _range(lo: float | None, hi: float | None) -> str:
    if lo is None and hi is None:
        return ""
    return f"[{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"


def documentation(model: Model, fmi_version: int = 2) -> str:
    """The page; ``fmi_version`` 3 lists the FMI 3.0 twin's variables (arrays, its value
    references and types) and names its calls."""
    doc = model.folder / "doc.md"
    body = markdown_to_html(doc.read_text()) if doc.exists() else f"<p>{html.escape(model.description)}</p>"
    rows = []
    for cells in (_rows3(model) if fmi_version == 3 else _rows2(model)):
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in COLUMNS)
    refusal = ("fmi3SetFloat64 with fmi3Error" if fmi_version == 3 else "fmi2SetReal with fmi2Error")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{model.name}</title>"
            f"<style>{STYLE}</style></head><body>"
            f"<h1>{model.name}.fmu</h1><p>GUID {model.guid}</p>{body}"
            f"<h2>Variables</h2><p>Real values that are not finite or lie outside the range are refused by "
            f"{refusal} and a logged message naming the variable.</p>"
            f"<table><tr>{head}</tr>{''.join(rows)}</table>{_constraints(model)}</body></html>")


def _rows2(model: Model) -> list[tuple]:
    return [(s.name, s.vr, s.type, s.causality, s.variability, "" if s.start is None else s.start,
             s.unit or "", _range(s.min, s.max), s.description) for s in model.by_vr()]


def _rows3(model: Model) -> list[tuple]:
    rows: list[tuple] = [("time", FMI3_TIME_VR, "Float64", "independent", "continuous", "", "s", "",
                          "Simulation time")]
    for v in fmi3_variables(model):
        s = v.first
        name = f"{v.name}[{len(v.scalars)}]" if v.is_array else v.name
        start = "" if s.start is None else " ".join(str(e.start) for e in v.scalars)
        description = (v.first.base_description.replace("{i+1}", "i+1").replace("{i}", "i") if v.is_array
                       else s.description)
        rows.append((name, v.vr, FMI3_TYPES[s.type], s.causality, s.variability, start, s.unit or "",
                     _range(s.min, s.max), description))
    return rows


def _constraints(model: Model) -> str:
    if not model.constraints:
        return ""
    items = "".join(f"<li><code>{html.escape(c.expression)}</code>: {html.escape(c.description)}</li>"
                    for c in model.constraints)
    return (f"<h2>Constraints</h2><p>Between parameters, beyond their ranges (an array parameter element by "
            f"element); fmi2ExitInitializationMode refuses a set that breaks one, and the scenario loader "
            f"refuses it first:</p><ul>{items}</ul>")
