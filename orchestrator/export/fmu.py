"""The controller FMU (issue 21): the exported C controller as an FMI 3.0 and FMI 2.0
co-simulation FMU, built by the plant's own FMU build (:func:`onoff_cosim.plant_fmu.build_fmu`:
the shared FMI glue, FMPy's CMake project, FMPy's validation).

A model folder is written from the export: ``config.h`` (value references, the plan's
sizes), the fixed ``csrc/fmu/model.c``, the two model descriptions, and the export's C
files. Its variables:

======================  ==========  =====================================================
name                    causality   meaning
======================  ==========  =====================================================
``measurement_valid``   input       the sensor was read at this step (start false)
``y`` / ``y[i]``        input       the measured output(s) at this step
``u``                   output      the ON/OFF command of this step
``u_level``             output      its input level (volts)
``updated``             output      this step re-planned the tail (eq. 7)
``tail_cost``           output      the predicted cost of the last re-planned tail
``step``                output      the control step k whose command is out
``missed``              output      scheduled measurements not given so far
``nodes``               output      head nodes of this step's exact tail solve
``rejected``            output      measurements rejected so far (not finite, or beyond the gate)
``budget_hit``          output      this step's tail solve stopped at its node budget
``tail_gap``            output      then the tail's cost less its lower bound (else 0)
``step_time``           output      the seconds ``onoff_step`` took (a monotonic clock)
``xhat[i]``             output      the estimate after this step's correction (eq. 4)
``P[i,j]``              output      its error covariance P(k/k) (eq. 20); P(k/k-1) where a
                                    scheduled measurement was missed or rejected
======================  ==========  =====================================================

The controller inside is the export's C in its precision (``--precision single``: float
throughout; the FMI variables stay Float64). libcosim (FMI Library 2.x) crashes on the FMI
3.0 file: use the ``-fmi2`` one there.
"""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path
from xml.sax.saxutils import quoteattr

from onoff_cosim.controller.kalman import covariance_history
from onoff_cosim.controller.model import DesignModel

from .tails import CSRC

__all__ = ["controller_variables", "plan_annotation", "read_plan_annotation", "variable_names", "write_model_folder"]


def controller_variables(model: DesignModel) -> list[dict]:
    """The FMU's variables in value-reference order (0 is time)."""
    p, n = max(1, model.n_outputs), model.n_states
    v = [dict(name="time", type="Float64", causality="independent", variability="continuous", what="Simulation time")]
    v.append(
        dict(name="measurement_valid", type="Boolean", causality="input", start="false", what="the sensor was read")
    )
    for i in range(p):
        name = "y" if p == 1 else f"y[{i + 1}]"
        v.append(dict(name=name, type="Float64", causality="input", start="0", what="measured output"))
    v.append(dict(name="u", type="Boolean", causality="output", what="ON/OFF command of this step"))
    v.append(dict(name="u_level", type="Float64", causality="output", what="input level of the command", unit="V"))
    v.append(dict(name="updated", type="Boolean", causality="output", what="this step re-planned the tail"))
    v.append(dict(name="tail_cost", type="Float64", causality="output", what="predicted cost of the last tail"))
    v.append(dict(name="step", type="Int32", causality="output", what="control step of the command"))
    v.append(dict(name="missed", type="Int32", causality="output", what="scheduled measurements not given"))
    v.append(dict(name="nodes", type="Int32", causality="output", what="nodes of this step's tail solve"))
    v.append(dict(name="rejected", type="Int32", causality="output", what="measurements rejected (not finite, gate)"))
    v.append(dict(name="budget_hit", type="Boolean", causality="output", what="the tail solve hit its node budget"))
    v.append(dict(name="tail_gap", type="Float64", causality="output", what="cost less bound of a budget-hit tail"))
    v.append(dict(name="step_time", type="Float64", causality="output", what="seconds onoff_step took", unit="s"))
    v += [dict(name=f"xhat[{i + 1}]", type="Float64", causality="output", what="state estimate") for i in range(n)]
    v += [
        dict(name=f"P[{i + 1},{j + 1}]", type="Float64", causality="output", what="estimate error covariance")
        for i in range(n)
        for j in range(n)
    ]
    for vr, var in enumerate(v):
        var["vr"] = vr
        var.setdefault("variability", "discrete")
    return v


def variable_names(model: DesignModel, prefix: str) -> list[str]:
    """The names of the variables ``prefix`` or ``prefix[...]`` (``y``, ``xhat``, ``P``), in order."""
    return [v["name"] for v in controller_variables(model) if v["name"].split("[")[0] == prefix]


#: model.c's value-reference macros: the first variable of each name (arrays follow it).
_REFS = {
    "VR_TIME": "time",
    "VR_VALID": "measurement_valid",
    "VR_Y": "y",
    "VR_U": "u",
    "VR_LEVEL": "u_level",
    "VR_UPDATED": "updated",
    "VR_TAIL_COST": "tail_cost",
    "VR_STEP": "step",
    "VR_MISSED": "missed",
    "VR_NODES": "nodes",
    "VR_REJECTED": "rejected",
    "VR_BUDGET_HIT": "budget_hit",
    "VR_TAIL_GAP": "tail_gap",
    "VR_STEP_TIME": "step_time",
    "VR_XHAT": "xhat",
    "VR_P": "P",
}


def _config_h(name: str, identifier: str, token: str, model: DesignModel, prior) -> str:
    first = {}
    for var in controller_variables(model):
        first.setdefault(var["name"].split("[")[0], var["vr"])
    refs = {macro: first[variable] for macro, variable in _REFS.items()}
    lines = [
        f"/* The controller FMU of {name} (written by onoff-cosim export-controller). */",
        "#ifndef CONTROLLER_FMU_CONFIG_H",
        "#define CONTROLLER_FMU_CONFIG_H",
        "#include <stdbool.h>",
        '#include "onoff_controller.h"',
        f'#include "{name}_plan.h"',
        f"#define MODEL_IDENTIFIER {identifier}",
        f'#define INSTANTIATION_TOKEN "{token}"',
        "#define GET_REAL",
        "#define SET_REAL",
        "#define GET_INTEGER",
        "#define GET_BOOLEAN",
        "#define SET_BOOLEAN",
        f"#define ONOFF_PLAN {name}_plan",
        f"#define CONTROL_PERIOD {model.Ts.hex()}",
        *(f"#define {k} {v}" for k, v in refs.items()),
        "/* P(k/k-1) of every step: the covariance where a measurement was missed or rejected */",
        f"static const double PRIOR_COVARIANCE[{prior.size}] = {{",
        "    " + ", ".join(float(v).hex() for v in prior.ravel()),
        "};",
        "typedef struct {",
        "    bool valid;",
        "    double y[ONOFF_OUTPUTS];",
        "    onoff_controller base; /* before the current step */",
        "    onoff_controller cur;  /* after it, with the inputs of the moment */",
        "    bool evaluated;",
        "    int bit;",
        "    double step_time; /* seconds onoff_step took */",
        "} ModelData;",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _variable_attributes(var: dict) -> tuple[str, str]:
    """A variable's attributes in both FMI versions: those of the variable, and those FMI 2.0
    puts on its type element (start, unit) and FMI 3.0 on the variable too."""
    attrs = f'name={quoteattr(var["name"])} valueReference="{var["vr"]}" causality="{var["causality"]}"'
    attrs += f' variability="{var["variability"]}" description={quoteattr(var["what"])}'
    if var["causality"] == "output":
        attrs += ' initial="calculated"'
    typed = f' start="{var["start"]}"' if "start" in var else ""
    typed += f' unit="{var["unit"]}"' if "unit" in var else ""
    return attrs, typed


def _fmi2_variable(var: dict) -> str:
    kind = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}[var["type"]]
    attrs, typed = _variable_attributes(var)
    return f"    <ScalarVariable {attrs}>\n      <{kind}{typed}/>\n    </ScalarVariable>"


def _fmi3_variable(var: dict) -> str:
    attrs, typed = _variable_attributes(var)
    return f"    <{var['type']} {attrs}{typed}/>"


def plan_annotation(plan_id: dict) -> str:
    """The plan an FMU was exported for, as an XML element (read back by the loop)."""
    attrs = " ".join(f"{k}={quoteattr(str(v))}" for k, v in plan_id.items())
    return f"<Plan {attrs}/>"


def _fmi2_parts(identifier: str, token: str, what: str, variables: list, plan: str) -> tuple[str, str, str, str]:
    """FMI 2.0's head, annotations, variables and structure (indices: position + 1; every
    output depends on the inputs, the step uses y)."""
    inputs = [v for v in variables if v["causality"] == "input"]
    deps = " ".join(str(v["vr"] + 1) for v in inputs)
    head = (
        f'<fmiModelDescription fmiVersion="2.0" modelName="{identifier}" guid="{token}" '
        f'description={quoteattr(what)} generationTool="onoff-cosim" variableNamingConvention="structured" '
        'numberOfEventIndicators="0">\n'
        f'  <CoSimulation modelIdentifier="{identifier}" canHandleVariableCommunicationStepSize="false" '
        'canGetAndSetFMUstate="true" canNotUseMemoryManagementFunctions="true"/>\n'
    )
    vendor = f'  <VendorAnnotations>\n    <Tool name="onoff-cosim">{plan}</Tool>\n  </VendorAnnotations>\n'
    outputs = [v for v in variables if v["causality"] == "output"]
    unknowns = "\n".join(f'      <Unknown index="{v["vr"] + 1}" dependencies="{deps}"/>' for v in outputs)
    structure = f"  <ModelStructure>\n    <Outputs>\n{unknowns}\n    </Outputs>\n"
    structure += f"    <InitialUnknowns>\n{unknowns}\n    </InitialUnknowns>\n  </ModelStructure>\n"
    return head, vendor, "\n".join(map(_fmi2_variable, variables)), structure


def _fmi3_parts(identifier: str, token: str, what: str, variables: list, plan: str) -> tuple[str, str, str, str]:
    """FMI 3.0's head, variables and structure with its annotations (which come last)."""
    inputs = [v for v in variables if v["causality"] == "input"]
    deps = " ".join(str(v["vr"]) for v in inputs)
    head = (
        f'<fmiModelDescription fmiVersion="3.0" modelName="{identifier}" instantiationToken="{token}" '
        f'description={quoteattr(what)} generationTool="onoff-cosim" variableNamingConvention="structured">\n'
        f'  <CoSimulation modelIdentifier="{identifier}" canHandleVariableCommunicationStepSize="false" '
        'canGetAndSetFMUState="true" providesIntermediateUpdate="false" '
        'canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>\n'
    )
    outputs = [v for v in variables if v["causality"] == "output"]
    unknowns = [f'    <Output valueReference="{v["vr"]}" dependencies="{deps}"/>' for v in outputs]
    unknowns += [f'    <InitialUnknown valueReference="{v["vr"]}" dependencies="{deps}"/>' for v in outputs]
    structure = "  <ModelStructure>\n" + "\n".join(unknowns) + "\n  </ModelStructure>\n"
    structure += f'  <Annotations>\n    <Annotation type="onoff-cosim">{plan}</Annotation>\n  </Annotations>\n'
    return head, "", "\n".join(map(_fmi3_variable, variables)), structure


def _description(version: int, identifier: str, token: str, model: DesignModel, what: str, plan_id: dict) -> str:
    """The model description of the controller FMU for FMI ``version``, its elements in the
    schema's order."""
    parts = _fmi2_parts if version == 2 else _fmi3_parts
    variables, plan = controller_variables(model), plan_annotation(plan_id)
    head, vendor, body, structure = parts(identifier, token, what, variables, plan)
    units = '  <UnitDefinitions>\n    <Unit name="s"><BaseUnit s="1"/></Unit>\n'
    units += '    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>\n  </UnitDefinitions>\n'
    experiment = f'  <DefaultExperiment startTime="0" stopTime="{model.N * model.Ts!r}" stepSize="{model.Ts!r}"/>\n'
    listed = f"  <ModelVariables>\n{body}\n  </ModelVariables>\n"
    xml = '<?xml version="1.0" encoding="UTF-8"?>\n' + head + units + experiment + vendor + listed + structure
    return xml + "</fmiModelDescription>\n"


def instantiation_token(plan_digest: str, lut_fingerprint: str = "") -> str:
    """The controller FMU's instantiation token (FMI 2.0 ``guid``) for a plan: a UUID made of
    the plan's digest (its whole :func:`~onoff_cosim.controller.lut.schedule_fingerprint`) and
    the fingerprint of the lookup table it stores, if any. Its binary refuses to instantiate
    under another token, so the token identifies the plan the FMU runs; another plan's FMU has
    another, whatever its description says."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"onoff-cosim-plan:{plan_digest}:{lut_fingerprint}")) + "}"


def write_model_folder(
    folder: Path, export_dir: Path, name: str, model: DesignModel, what: str, plan_id: dict, token: str
) -> str:
    """The FMU's model folder from an export (its C files) and the plan's model; returns the
    model identifier. ``token``: :func:`instantiation_token` of the plan, so two exports of one
    plan build the same FMU and another plan's FMU has another token."""
    identifier = f"{name}_controller"
    folder.mkdir(parents=True)
    (folder / "fmi3").mkdir()
    for path in export_dir.iterdir():
        if path.suffix in (".c", ".h"):
            shutil.copyfile(path, folder / path.name)
    shutil.copyfile(CSRC / "fmu" / "model.c", folder / "model.c")
    times = [int(t) for t in str(plan_id.get("measurement_times", "")).split()]
    prior = covariance_history(model, times).prior[: model.N]
    (folder / "config.h").write_text(_config_h(name, identifier, token, model, prior), encoding="utf-8")
    (folder / "modelDescription.xml").write_text(
        _description(2, identifier, token, model, what, plan_id), encoding="utf-8"
    )
    (folder / "fmi3" / "modelDescription.xml").write_text(
        _description(3, identifier, token, model, what, plan_id), encoding="utf-8"
    )
    return identifier


def read_plan_annotation(path: Path) -> dict | None:
    """The ``<Plan>`` an onoff-cosim controller FMU carries in its description, with its
    instantiation token (``token``: FMI 2.0 ``guid``, FMI 3.0 ``instantiationToken``), or None.
    The ``<Plan>`` says what the FMU was exported for (for messages); the token is what
    identifies it (:func:`instantiation_token`)."""
    import zipfile
    from xml.etree import ElementTree

    try:
        with zipfile.ZipFile(path) as zf:
            info = zf.getinfo("modelDescription.xml")
            if info.file_size > 1 << 24:
                return None
            root = ElementTree.fromstring(zf.read(info))
    except (OSError, KeyError, zipfile.BadZipFile, ElementTree.ParseError, RuntimeError, ValueError):
        return None
    token = root.get("instantiationToken") or root.get("guid") or ""
    for where in (
        "VendorAnnotations/Tool[@name='onoff-cosim']/Plan",
        "Annotations/Annotation[@type='onoff-cosim']/Plan",
    ):
        found = root.find(where)
        if found is not None:
            return {**found.attrib, "token": token}
    return None
