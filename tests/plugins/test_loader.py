"""Finding and building plugins: every way to name one, every way to get it wrong."""

from __future__ import annotations

from pathlib import Path

import hashlib
import sys
import textwrap

import pytest

from rcam_bench.errors import ControllerError, PluginLoadError
from rcam_bench.plugins.loader import load_controller, parse_params

REPO = Path(__file__).resolve().parents[2]
"""The repository: tests name its files from here, whatever the working folder."""

TEMPLATE = str(REPO / "controllers/template.py")


def test_file_with_one_class():
    controller, ident = load_controller(TEMPLATE)
    assert type(controller).__name__ == "WingsLevel"
    assert ident.name == "template-wings-level" and ident.version == "1.0"
    with open(TEMPLATE, "rb") as f:
        assert ident.sha256 == hashlib.sha256(f.read()).hexdigest()
    assert ident.sample_time == 0.02
    assert ident.doc.startswith("Template controller")


def test_file_with_class_name_and_params():
    controller, ident = load_controller(f"{TEMPLATE}:WingsLevel", {"k_phi": 2.0})
    assert controller.k_phi == 2.0 and ident.params == {"k_phi": 2.0}


def test_make_controller_factory(tmp_path):
    path = tmp_path / "factory.py"
    path.write_text(textwrap.dedent("""
        import numpy as np
        class A:
            def reset(self, n, info): self.n = n
            def step(self, t, m, r): return np.zeros((5, self.n))
        class B(A):
            pass
        def make_controller(gain=1.0):
            c = B(); c.gain = gain; c.name = "made"; return c
    """))
    controller, ident = load_controller(str(path), {"gain": 3.0})
    assert controller.gain == 3.0 and ident.name == "made" and ident.version is None


def test_module_colon_class(tmp_path, monkeypatch):
    pkg = tmp_path / "mypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "ctl.py").write_text("import numpy as np\nclass C:\n    version = '2.1'\n"
                                "    def reset(self, n, info): self.n = n\n"
                                "    def step(self, t, m, r): return np.zeros((5, self.n))\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    controller, ident = load_controller("mypkg.ctl:C")
    assert ident.version == "2.1" and ident.qualname == "mypkg.ctl:C"
    assert ident.source.endswith("ctl.py") and len(ident.sha256) == 64
    sys.modules.pop("mypkg.ctl", None)
    sys.modules.pop("mypkg", None)


def test_entry_point(monkeypatch):
    import importlib.metadata as md

    class FakeDist:
        version = "9.9.9"

    class FakeEP:
        name, value, group, dist = "fake", "x:y", "rcam_bench.controllers", FakeDist()

        def load(self):
            from rcam_bench.controller import BaseController

            class EP(BaseController):
                name = "from-entry-point"
                version = None

            return EP

    monkeypatch.setattr(md, "entry_points", lambda group=None: [FakeEP()] if group == "rcam_bench.controllers" else [])
    controller, ident = load_controller("fake")
    assert ident.name == "from-entry-point" and ident.version == "9.9.9"
    with pytest.raises(PluginLoadError, match=r"controller 'fkae' is not a .py file.*\(installed: fake\); did you mean 'fake'\?"):
        load_controller("fkae")


@pytest.mark.parametrize(
    "stem, attr, message",
    [
        ("missing", None, r"controller file '.*missing.py' not found \(looked at .*\)"),
        ("syntax_error", None, r"syntax error in controller file '.*syntax_error.py', line 2: expected ':'"),
        ("import_error", None, r"importing controller file '.*import_error.py' failed: ModuleNotFoundError: "
                               r"No module named 'rcam_bench_does_not_exist'"),
        ("no_class", None, r"no controller class in .*no_class.py: define a class with reset\(n, info\) and "
                           r"step\(t, measurements, references\), or a make_controller\(\) factory; Helper lacks"),
        ("two_classes", None, r"defines 2 controller classes \(Alpha, Beta\): name the one to use, "
                              r"e.g. .*two_classes.py:Alpha"),
        ("not_controller", "OnlyReset", r"not_controller.py:OnlyReset is not a controller: it has no step\(\) method"),
        ("two_classes", "Alpah", r"two_classes.py has no attribute 'Alpah'; did you mean 'Alpha'\?"),
    ],
)
def test_load_errors_name_the_problem(hostile, stem, attr, message):
    spec = hostile(stem) + (f":{attr}" if attr else "")
    with pytest.raises(PluginLoadError, match=message):
        load_controller(spec)


def test_a_file_that_is_not_text_is_a_syntax_error_without_a_line(tmp_path):
    path = tmp_path / "binary.py"
    path.write_bytes(b"\x00\x01\x7fELF")
    with pytest.raises(PluginLoadError) as err:
        load_controller(str(path))
    assert str(err.value) == (f"syntax error in controller file {str(path)!r}: source code string cannot contain "
                              "null bytes; a .py controller file is Python source text")


def test_a_string_in_another_encoding_says_to_save_the_file_as_utf8(tmp_path):
    path = tmp_path / "latin.py"
    path.write_bytes('NAME = "caf\u00e9"\n'.encode("latin-1"))
    with pytest.raises(PluginLoadError) as err:
        load_controller(str(path))
    first = str(err.value).splitlines()[0]
    assert first.startswith(f"syntax error in controller file {str(path)!r}, line 1: (unicode error) 'utf-8' codec")
    assert first.endswith("; save the file as UTF-8, or declare its encoding on its first line (PEP 263)")
    controller = b"class C:\n    def reset(self, n, info):\n        pass\n\n    def step(self, t, m, r):\n        pass\n"
    path.write_bytes(b"# -*- coding: latin-1 -*-\n" + path.read_bytes() + controller)
    assert type(load_controller(f"{path}:C")[0]).__name__ == "C"  # what the fix says works


def test_two_classes_with_a_name_given(hostile):
    controller, _ = load_controller(hostile("two_classes") + ":Beta")
    assert type(controller).__name__ == "Beta"


def test_constructor_raises(hostile):
    with pytest.raises(ControllerError, match=r"controller constructor 'Raises' raised RuntimeError: boom in the constructor") as err:
        load_controller(hostile("raises"), {"where": "construct"})
    assert err.value.phase == "construct" and "raises.py" in err.value.detail


def test_unknown_module():
    with pytest.raises(PluginLoadError, match=r"cannot import controller module 'no_such_pkg.mod'"):
        load_controller("no_such_pkg.mod:C")


def test_parse_params():
    assert parse_params(["a=1", "b=0.5", "c=true", "d=hello", "e=[1, 2]"]) == {
        "a": 1, "b": 0.5, "c": True, "d": "hello", "e": [1, 2]}
    with pytest.raises(PluginLoadError, match=r"--param 'gain': expected key=value"):
        parse_params(["gain"])
    with pytest.raises(PluginLoadError, match=r"^--param k is given twice \('1' and '2'\); give it once$"):
        parse_params(["k=1", "j=0", " k =2"])


def test_a_long_param_is_quoted_shortened():
    """A --param of thousands of characters had been echoed whole in the one error line."""
    long = "7" * 3000
    for pairs in ([f"x{long}"], [f"k=a{long}", "k=1"], [f"{long}=1", f"{long}=2"]):
        with pytest.raises(PluginLoadError) as caught:
            parse_params(pairs)
        assert len(str(caught.value)) < 700 and "7" * 150 in str(caught.value) and "..." in str(caught.value)


def _flag_controller(tmp_path):
    path = tmp_path / "flags.py"
    path.write_text(
        "import numpy as np\n"
        "class Flags:\n"
        "    def __init__(self, gain=0.5, steps=3, damper=True, mode=None):\n"
        "        self.args = (gain, steps, damper, mode)\n"
        "    def reset(self, n, info):\n"
        "        self.n = n\n"
        "    def step(self, t, m, r):\n"
        "        return np.zeros((5, self.n))\n")
    return str(path)


@pytest.mark.parametrize("given, says", [
    ("gain=abc", r"--param gain='abc': controller 'Flags' defaults gain to 0.5, a number .*give a number, "
                 r"e.g. --param gain=0.5$"),
    ("steps=[1, 2]", r"defaults steps to 3, a number"),
    ("gain=true", r"defaults gain to 0.5, a number"),
    ("damper=1", r"defaults damper to true, a true/false; give --param damper=true or --param damper=false$"),
    ("gain=NaN", r"^--param gain=NaN: gain must be a number \(its default is 0.5\); give a number$"),
    ("gain=1e999", r"^--param gain=inf: gain must be a finite number \(its default is 0.5\); give a finite number$"),
    ("steps=-Infinity", r"^--param steps=-inf: steps must be a finite number \(its default is 3\)"),
])
def test_a_value_that_cannot_be_what_its_default_is_is_refused_before_the_controller_is_built(tmp_path, given,
                                                                                             says):
    with pytest.raises(PluginLoadError, match=says):
        load_controller(_flag_controller(tmp_path), parse_params([given]))


def test_values_of_the_kind_of_their_default_and_parameters_without_one_are_passed_as_given(tmp_path):
    params = parse_params(["gain=2", "steps=4.5", "damper=false", "mode=fast"])
    controller, ident = load_controller(_flag_controller(tmp_path), params)
    assert controller.args == (2, 4.5, False, "fast") and ident.params == params
    controller, _ = load_controller(_flag_controller(tmp_path), parse_params(["mode=1e999"]))  # no default: as given
    assert controller.args[3] == float("inf")
