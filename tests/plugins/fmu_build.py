"""Build the test FMUs: tests/data/fmu/pi_cascade.c compiled with the system C
compiler against the FMI headers that fmpy ships, zipped with a
modelDescription.xml written here (FMI 2.0 or 3.0).

``variables(...)`` is the table the XML is written from; the tests edit it
to make FMUs that break the convention.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[1] / "data" / "fmu" / "pi_cascade.c"
IDENTIFIER = "pi_cascade"

# name, causality, unit, start: in the order of the C source's value references.
_TABLE = [
    ("q", "input", "rad/s", 0.0), ("wV", "input", "m/s", 0.0), ("V", "input", "m/s", 80.0),
    ("VA", "input", "m/s", 80.0), ("chi", "input", "rad", 0.0), ("phi", "input", "rad", 0.0),
    ("beta", "input", "rad", 0.0), ("p", "input", "rad/s", 0.0), ("r", "input", "rad/s", 0.0),
    ("VA_ref", "input", "m/s", 80.0), ("e_vert", "input", "m", 0.0), ("e_lat", "input", "m", 0.0),
    ("chi_ref", "input", "rad", 0.0), ("gamma_ref", "input", "rad", 0.0), ("chi_dot_ref", "input", "rad/s", 0.0),
    ("TH1_trim", "input", "rad", 0.08),
    ("k_h", "parameter", None, 0.002), ("k_gamma", "parameter", None, 1.5), ("k_q", "parameter", None, 0.8),
    ("k_v", "parameter", None, 0.015), ("k_vi", "parameter", None, 0.0012), ("k_y", "parameter", None, 0.0016),
    ("k_chi", "parameter", None, 3.0), ("k_phi", "parameter", None, 2.0), ("k_p", "parameter", None, 0.6),
    ("k_r", "parameter", None, 1.2), ("fail_at", "parameter", "s", -1.0),
    ("dA", "output", "rad", None), ("dT", "output", "rad", None), ("dR", "output", "rad", None),
    ("TH1", "output", "rad", None), ("TH2", "output", "rad", None),
]
UNITS = ("rad", "rad/s", "m", "m/s", "s", "deg")


def variables() -> list[dict]:
    """The FMU's variables, each a dict (name, vr, causality, unit, start, type)."""
    return [{"name": n, "vr": i, "causality": c, "unit": u, "start": s, "type": None}
            for i, (n, c, u, s) in enumerate(_TABLE)]


def _attrs(v: dict, fmi3: bool) -> str:
    a = f'name="{v["name"]}" valueReference="{v["vr"]}" causality="{v["causality"]}"'
    if v.get("variability") or v["causality"] == "parameter":
        a += f' variability="{v.get("variability") or "fixed"}"'
    if fmi3:
        if v["start"] is not None:
            a += f' start="{v["start"]!r}"'
        if v["unit"]:
            a += f' unit="{v["unit"]}"'
    return a


def model_description(fmi_version: str, vars_: list[dict]) -> str:
    fmi3 = fmi_version == "3.0"
    units = "".join(f'<Unit name="{u}"/>' for u in UNITS)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="{fmi_version}" modelName="{IDENTIFIER}" '
             + ('instantiationToken' if fmi3 else 'guid') + '="{8c4e810f-3df3-4a00-8276-176fa3c9f000}" '
             'description="A cascaded PI autopilot and autothrottle (rcam-bench test FMU)" version="1.0"'
             + ('' if fmi3 else ' variableNamingConvention="flat" numberOfEventIndicators="0"') + '>',
             f'  <CoSimulation modelIdentifier="{IDENTIFIER}" canHandleVariableCommunicationStepSize="true"/>',
             f'  <UnitDefinitions>{units}</UnitDefinitions>',
             '  <DefaultExperiment stepSize="0.02"/>',
             '  <ModelVariables>']
    outputs = []
    for k, v in enumerate(vars_, start=1):
        kind = v["type"] or ("Float64" if fmi3 else "Real")
        if v["causality"] == "output":
            outputs.append(str(v["vr"]) if fmi3 else str(k))
        if fmi3:
            lines.append(f'    <{kind} {_attrs(v, True)}/>')
        else:
            inner = []
            if v["start"] is not None:
                inner.append(f'start="{v["start"]!r}"')
            if v["unit"] and kind == "Real":
                inner.append(f'unit="{v["unit"]}"')
            lines.append(f'    <ScalarVariable {_attrs(v, False)}><{kind} {" ".join(inner)}/></ScalarVariable>')
    if fmi3:
        lines.append('    <Float64 name="time" valueReference="1000" causality="independent" '
                     'variability="continuous"/>')
    lines.append('  </ModelVariables>')
    if fmi3:
        lines.append('  <ModelStructure>' + "".join(f'<Output valueReference="{o}"/>' for o in outputs)
                     + '</ModelStructure>')
    else:
        lines.append('  <ModelStructure><Outputs>' + "".join(f'<Unknown index="{o}"/>' for o in outputs)
                     + '</Outputs></ModelStructure>')
    lines.append('</fmiModelDescription>')
    return "\n".join(lines) + "\n"


def _stubs(fmi_version: str, implemented: set[str]) -> str:
    """Every other function of fmpy's binding, returning fmiError: fmpy binds
    all of the standard's functions when it loads a library."""
    import fmpy.fmi2
    import fmpy.fmi3

    cls = fmpy.fmi2.FMU2Slave if fmi_version == "2.0" else fmpy.fmi3.FMU3Slave
    prefix = "fmi2" if fmi_version == "2.0" else "fmi3"
    names = sorted(n for n in dir(cls) if n.startswith(prefix) and n not in implemented)
    return "".join(f"int {n}() {{ return 3; }}\n" for n in names)


def build(folder, fmi_version: str = "2.0", vars_: list[dict] | None = None, name: str | None = None,
          binary: bool = True) -> Path:
    """Compile and zip the FMU into ``folder``; returns the .fmu path."""
    import fmpy

    folder = Path(folder)
    fmi3 = fmi_version == "3.0"
    work = folder / f"build-{name or fmi_version}"
    shutil.rmtree(work, ignore_errors=True)
    platform = fmpy.platform_tuple if fmi3 else fmpy.platform
    libdir = work / "fmu" / "binaries" / platform
    libdir.mkdir(parents=True)
    src = SOURCE.read_text()
    implemented = set(re.findall(r"^[A-Za-z][\w *]*?\b(fmi[23]\w+)\(", src, re.M))
    (work / "stubs.c").write_text(_stubs(fmi_version, implemented))
    if binary:
        headers = Path(fmpy.__file__).parent / "c-code"
        cc = os.environ.get("CC", "gcc")
        cmd = [cc, "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-std=gnu99", f"-I{headers}", str(SOURCE),
               str(work / "stubs.c"), "-o", str(libdir / f"{IDENTIFIER}.so"), "-lm"]
        if fmi3:
            cmd.insert(1, "-DFMI3")
        subprocess.run(cmd, check=True, capture_output=True)
    (work / "fmu" / "modelDescription.xml").write_text(model_description(fmi_version, vars_ or variables()))
    out = folder / f"{name or IDENTIFIER + '-fmi' + fmi_version[0]}.fmu"
    with zipfile.ZipFile(out, "w") as z:
        for p in sorted((work / "fmu").rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(work / "fmu").as_posix())
    return out


if __name__ == "__main__":
    import sys

    target = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    target.mkdir(parents=True, exist_ok=True)
    for version in ("2.0", "3.0"):
        print(build(target, version))
