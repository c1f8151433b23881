"""``modelDescription.xml`` (FMI 3.0 co-simulation) from a checked `Model`.

The same variables as the FMI 2.0 description (`model_xml`), typed Float64 / Int32 /
Boolean, with a model.toml variable of ``size = n`` as one array variable (``<Dimension
start="n"/>``; its one ``min``/``max``/``unit`` hold for every element, its start values
are listed), and the independent variable ``time`` at value reference 0 (FMI 3.0 requires
one).  The value references differ from FMI 2.0's: `schema.fmi3_variables`.
"""
from __future__ import annotations

import hashlib
import uuid
from datetime import datetime, timezone
from xml.sax.saxutils import quoteattr

from .schema import DISPLAY_UNITS, FMI3_TIME_VR, FMI3_TYPES, UNITS, Fmi3Variable, Model, fmi3_variables

#: What fmi3_wrapper.c logs: fmi2_wrapper.c's categories (fmi3SetDebugLogging takes the same names).
LOG_CATEGORIES = {
    "logEvents": "Events: initialization, parameter changes, the model's own (e.g. where the pike's joint rates come from)",
    "logStatusWarning": "Calls that return fmi3Warning (a run leaves the validated envelope, inconsistent inputs)",
    "logStatusDiscard": "Kept for the FMI 2.0 twin's names: under FMI 3.0 a refused value returns fmi3Error "
                        "(logStatusError), nothing set, the instance usable as before",
    "logStatusError": "Calls that return fmi3Error (always logged)",
    "logAll": "Everything",
}

#: FMI 3.0 platform tuples (FMI 3.0 section 2.5.1.1) of the binaries built.
PLATFORM_TUPLES = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}


def instantiation_token(guid: str) -> str:
    """The FMI 3.0 twin's instantiationToken: a GUID derived from the FMI 2.0 GUID, so it
    changes with the sources as that does, but differs from it (a state or binary of one
    standard's build is never taken for the other's)."""
    digest = hashlib.sha256(f"fmi3:{guid}".encode()).digest()
    return "{" + str(uuid.UUID(bytes=digest[:16], version=4)) + "}"


def _number(s_type: str, x) -> str:
    if s_type == "Boolean":
        return str(bool(x)).lower()
    return str(int(x)) if s_type == "Integer" else repr(float(x))


def _description(v: Fmi3Variable, model: Model) -> str:
    text = v.first.description
    if v.is_array:
        text = (f"Element i of {len(v.scalars)}: "
                + v.first.base_description.replace("{i+1}", "i+1").replace("{i}", "i"))
    return text + "".join(f" (constraint: {c.expression})" for c in model.constraints if v.name in c.names())


def _variable(v: Fmi3Variable, model: Model) -> list[str]:
    s = v.first
    attrs = [f"name={quoteattr(v.name)}", f'valueReference="{v.vr}"', f"description={quoteattr(_description(v, model))}",
             f'causality="{s.causality}"', f'variability="{s.variability}"']
    if s.initial and s.causality not in ("input", "independent"):
        attrs.append(f'initial="{s.initial}"')
    if s.unit and s.type == "Real":
        attrs.append(f'unit="{s.unit}"')
        if s.unit in DISPLAY_UNITS:
            attrs.append(f'displayUnit="{DISPLAY_UNITS[s.unit][0]}"')
    if s.start is not None and s.initial != "calculated":
        attrs.append(f'start="{" ".join(_number(s.type, e.start) for e in v.scalars)}"')
    if s.min is not None:
        attrs.append(f'min="{_number(s.type, s.min)}"')
    if s.max is not None:
        attrs.append(f'max="{_number(s.type, s.max)}"')
    tag = FMI3_TYPES[s.type]
    if not v.is_array:
        return [f"    <{tag} {' '.join(attrs)}/>"]
    return [f"    <{tag} {' '.join(attrs)}>", f'      <Dimension start="{len(v.scalars)}"/>', f"    </{tag}>"]


def _annotations(model: Model) -> list[str]:
    """The constraints between parameters, as the FMI 2.0 description's VendorAnnotations
    hold them, in FMI 3.0's Annotations."""
    if not model.constraints:
        return []
    x = ["  <Annotations>", '    <Annotation type="RoboFish">']
    for c in model.constraints:
        side = lambda fs: " ".join(f if isinstance(f, str) else repr(f) for f in fs)  # noqa: E731
        x.append(f"      <Constraint expression={quoteattr(c.expression)} left={quoteattr(side(c.left))}"
                 f" right={quoteattr(side(c.right))} description={quoteattr(c.description)}/>")
    return x + ["    </Annotation>", "  </Annotations>"]


def model_description3(model: Model, token: str, generated: datetime) -> str:
    """The FMI 3.0 XML text; ``token`` is the instantiationToken (`instantiation_token`)."""
    variables = fmi3_variables(model)
    units = sorted({s.unit for s in model.scalars if s.unit})
    description = model.description + "".join(
        f" Constraint: {c.expression} ({c.description})." for c in model.constraints)
    x = ['<?xml version="1.0" encoding="UTF-8"?>',
         '<fmiModelDescription fmiVersion="3.0"'
         f" modelName={quoteattr(model.name)} instantiationToken={quoteattr(token)}"
         f" description={quoteattr(description)} version={quoteattr(model.version)}"
         ' author="RoboFish developers" license="MIT" generationTool="RoboFish build_fmus.py"'
         f' generationDateAndTime="{generated.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}"'
         ' variableNamingConvention="structured">',
         f'  <CoSimulation modelIdentifier="{model.name}" needsExecutionTool="false"'
         ' canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="true" canSerializeFMUState="true"'
         ' providesDirectionalDerivatives="false" providesAdjointDerivatives="false"'
         ' providesPerElementDependencies="false" canHandleVariableCommunicationStepSize="true"'
         ' maxOutputDerivativeOrder="0" providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false"'
         ' canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"'
         ' providesEvaluateDiscreteStates="false"/>',
         "  <UnitDefinitions>"]
    for u in units:
        base = " ".join(f'{k}="{v}"' for k, v in UNITS[u].items())
        x.append(f'    <Unit name="{u}">' + (f"<BaseUnit {base}/>" if base else "<BaseUnit/>"))
        if u in DISPLAY_UNITS:
            dn, fac = DISPLAY_UNITS[u]
            x.append(f'      <DisplayUnit name="{dn}" factor="{fac!r}"/>')
        x.append("    </Unit>")
    x += ["  </UnitDefinitions>", "  <LogCategories>"]
    x += [f'    <Category name="{k}" description={quoteattr(v)}/>'
          for k, v in LOG_CATEGORIES.items()]
    dt = next(s.start for s in model.scalars if s.name == "dt")
    x += ["  </LogCategories>",
          f'  <DefaultExperiment startTime="0" stopTime="10" stepSize="{max(dt, 0.01)!r}"/>']
    x += ["  <ModelVariables>",
          f'    <Float64 name="time" valueReference="{FMI3_TIME_VR}" causality="independent" variability="continuous"'
          ' unit="s" description="Simulation time"/>']
    for v in variables:
        x += _variable(v, model)
    x += ["  </ModelVariables>", "  <ModelStructure>"]
    # Outputs are functions of the FMU's internal state only: no direct feedthrough.
    x += [f'    <Output valueReference="{v.vr}" dependencies=""/>' for v in variables
          if v.first.causality == "output"]
    x += [f'    <InitialUnknown valueReference="{v.vr}"/>' for v in variables
          if (v.first.causality == "output" and v.first.initial in ("approx", "calculated"))
          or v.first.causality == "calculatedParameter"]
    x += ["  </ModelStructure>", *_annotations(model), "</fmiModelDescription>", ""]
    return "\n".join(x)
