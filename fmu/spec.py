"""An FMU's variables, written once: the modelDescription.xml and the C header
of value references (vars.h) are both generated from a spec."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

UNITS = {  # unit name -> SI base exponents (kg, m, s, rad), for <UnitDefinitions>
    "1": {},
    "rpm": {"s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s2": {"kg": 1, "m": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"s": -1, "rad": 1},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}


@dataclass(frozen=True)
class Var:
    """One Real variable; causality input, output or parameter."""

    name: str
    causality: str
    unit: str
    start: float
    description: str = ""

    def __post_init__(self) -> None:
        if self.causality not in ("input", "output", "parameter"):
            raise ValueError(f"{self.name}: causality {self.causality!r}")
        if self.unit not in UNITS:
            raise ValueError(f"{self.name}: unit {self.unit!r} not in UNITS")


@dataclass(frozen=True)
class FmuSpec:
    identifier: str
    description: str
    source: str  # the model's C file, in fmu/models/
    variables: tuple[Var, ...] = field(default_factory=tuple)
    defines: tuple[tuple[str, int], ...] = ()  # further integer #defines of vars.h

    def vr(self, name: str) -> int:
        for k, v in enumerate(self.variables):
            if v.name == name:
                return k
        raise KeyError(name)

    def guid(self, source_text: str) -> str:
        text = self.identifier + repr(self.variables) + repr(self.defines) + source_text
        h = hashlib.sha256(text.encode())
        d = h.hexdigest()
        return f"{{{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"


def c_name(name: str) -> str:
    """The C define of a variable: rpm_cmd[1] -> VR_RPM_CMD_1."""
    flat = name.replace("[", "_").replace("]", "").replace(".", "_")
    return "VR_" + "".join(ch if ch.isalnum() else "_" for ch in flat).upper()


def vars_header(spec: FmuSpec, guid: str) -> str:
    """vars.h: MODEL_IDENTIFIER, MODEL_GUID, N_REALS, one VR_ define a variable and
    model_defaults() setting the start values."""
    lines = [
        f"/* generated from fmu/models (spec of {spec.identifier}): do not edit */",
        f"#define MODEL_IDENTIFIER {spec.identifier}",
        f'#define MODEL_GUID "{guid}"',
        f"#define N_REALS {len(spec.variables)}",
        *(f"#define {name} {value}" for name, value in spec.defines),
    ]
    lines += [f"#define {c_name(v.name)} {k}" for k, v in enumerate(spec.variables)]
    lines.append("static void model_defaults(double *r) {  /* the start values */")
    lines += [f"    r[{k}] = {v.start!r};" for k, v in enumerate(spec.variables)]
    lines.append("}")
    return "\n".join(lines) + "\n"


def model_description(spec: FmuSpec, guid: str) -> str:
    """FMI 2.0 co-simulation modelDescription.xml."""
    units = sorted({v.unit for v in spec.variables})
    unit_xml = []
    for u in units:
        exps = " ".join(f'{k}="{e}"' for k, e in UNITS[u].items())
        unit_xml.append(f'    <Unit name="{escape(u)}"><BaseUnit {exps}/></Unit>')
    sv = []
    outputs = []
    for k, v in enumerate(spec.variables):
        variability = "fixed" if v.causality == "parameter" else "continuous"
        initial = ' initial="exact"' if v.causality != "input" else ""
        sv.append(
            f'    <ScalarVariable name="{escape(v.name)}" valueReference="{k}" '
            f'causality="{v.causality}" variability="{variability}"{initial} '
            f'description="{escape(v.description)}">\n'
            f'      <Real unit="{escape(v.unit)}" start="{v.start!r}"/>\n'
            "    </ScalarVariable>"
        )
        if v.causality == "output":
            outputs.append(f'      <Unknown index="{k + 1}" dependencies=""/>')
    return "\n".join(
        [
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<fmiModelDescription fmiVersion="2.0" '
            f'modelName="{spec.identifier}" guid="{guid}" '
            f'description="{escape(spec.description)}" generationTool="aerocarry fmu" '
            'variableNamingConvention="structured" numberOfEventIndicators="0">',
            f'  <CoSimulation modelIdentifier="{spec.identifier}" '
            'canHandleVariableCommunicationStepSize="true" '
            'canBeInstantiatedOnlyOncePerProcess="false"/>',
            "  <UnitDefinitions>",
            *unit_xml,
            "  </UnitDefinitions>",
            '  <DefaultExperiment startTime="0" stepSize="0.001"/>',
            "  <ModelVariables>",
            *sv,
            "  </ModelVariables>",
            "  <ModelStructure>",
            "    <Outputs>",
            *outputs,
            "    </Outputs>",
            "  </ModelStructure>",
            "</fmiModelDescription>",
            "",
        ]
    )
