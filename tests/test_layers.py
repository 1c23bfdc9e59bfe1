"""The package's layers (docs/architecture.md): a module imports only its own
layer or lower ones, at the top of the file or inside a function alike."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "rcam_bench"

LAYERS = ("base", "model", "environment", "contract", "plugins", "simulator", "evaluation", "analysis", "report",
          "interface")
"""Lowest first."""

_MODULES = {
    "rcam_bench.errors": "base", "rcam_bench.interrupts": "base", "rcam_bench.cache": "model",
    "rcam_bench.controller": "contract", "rcam_bench.flightplan": "contract",
    "rcam_bench.evaluation.simulator": "simulator", "rcam_bench.evaluation.advance": "simulator",
    "rcam_bench.design": "analysis", "rcam_bench.campaign": "evaluation", "rcam_bench.sweep": "report",
    "rcam_bench": "interface", "rcam_bench.cli": "interface", "rcam_bench.gym": "interface",
}
_PACKAGES = {"model", "environment", "plugins", "evaluation", "analysis", "report"}

UPWARD = {("rcam_bench.evaluation.evaluate", "rcam_bench.report.files")}
"""The one call up: Results.write, the API's convenience, documented where it is."""


def layer(module: str) -> str:
    parts = module.split(".")
    for k in range(len(parts), 0, -1):
        name = ".".join(parts[:k])
        if name in _MODULES:
            return _MODULES[name]
        if k == 2 and parts[1] in _PACKAGES:
            return parts[1]
    raise AssertionError(f"{module} belongs to no layer: add it to tests/test_layers.py and docs/architecture.md")


def _imports(path: Path, module: str):
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("rcam_bench"):
                    yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base
                                                                                                  else []))
            if base == "rcam_bench":  # from rcam_bench import interrupts, __version__
                for a in node.names:
                    sub = PACKAGE / a.name
                    yield node.lineno, (f"rcam_bench.{a.name}" if sub.is_dir() or sub.with_suffix(".py").is_file()
                                        else "rcam_bench.errors" if a.name == "__version__" else base)
            elif base.startswith("rcam_bench"):
                yield node.lineno, base


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        yield path, ".".join(parts)


def test_every_import_goes_down_the_layers():
    rank = {name: k for k, name in enumerate(LAYERS)}
    upward = []
    for path, module in _modules():
        mine = layer(module)
        for line, target in _imports(path, module):
            if rank[layer(target)] > rank[mine] and (module, target) not in UPWARD:
                upward.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {module} ({mine}) imports {target} "
                              f"({layer(target)})")
    assert not upward, "\n".join(upward)


def test_the_walk_sees_function_level_imports():
    """The check would be empty if it missed imports inside functions: it finds the CLI's lazy ones."""
    cli = PACKAGE / "cli.py"
    lazy = [t for line, t in _imports(cli, "rcam_bench.cli")]
    assert "rcam_bench.evaluation.evaluate" in lazy and "rcam_bench.evaluation.check" in lazy
    assert layer("rcam_bench.evaluation.check") == "evaluation" and layer("rcam_bench.model.trim") == "model"


def test_drawing_leaves_matplotlib_global_state_alone():
    """The figures are drawn on matplotlib Figures with an Agg canvas: importing the report and drawing a
    figure leave the user's backend (a notebook's, here svg) as it was."""
    import os
    import subprocess
    import sys

    code = ("import matplotlib; import rcam_bench.report.evaluation, rcam_bench.report.compare; "
            "from rcam_bench.analysis.plots import png_base64, subplots; fig, ax = subplots(figsize=(2, 2)); "
            "ax.plot([0, 1]); assert png_base64(fig); "
            "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend(); print('ok')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False,
                          env={**os.environ, "MPLBACKEND": "svg"})
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr[-2000:]
