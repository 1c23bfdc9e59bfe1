"""Finding, importing and building controller plugins.

A controller spec is one of

- ``path/to/file.py``: the one controller class defined in the file, or
  its ``make_controller()`` factory;
- ``path/to/file.py:ClassName`` (or a factory function's name);
- ``package.module:ClassName``;
- the name of an entry point in the group ``rcam_bench.controllers``;
- ``path/to/controller.fmu``: an FMI 2.0 or 3.0 co-simulation FMU
  (:mod:`rcam_bench.plugins.fmu`, extra ``fmu``);
- ``path/to/policy.onnx``: an ONNX policy (:mod:`rcam_bench.plugins.onnx_policy`,
  extra ``onnx``).

``params`` (from ``--param key=value``) are passed to the constructor.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import json
import math
import numbers
import os
import sys
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rcam_bench.controller import DEFAULT_SAMPLE_TIME, claimed_sample_time
from rcam_bench.errors import ControllerError, PluginLoadError, digits_text, look_up, shown_path, shown_text
from rcam_bench.plugins.sandbox import printable

ENTRY_POINT_GROUP = "rcam_bench.controllers"
MODEL_FILES = {".fmu": "rcam_bench.plugins.fmu", ".onnx": "rcam_bench.plugins.onnx_policy"}
"""Controllers that are files of another toolchain, by suffix: the module that adapts them."""


@dataclass(frozen=True)
class ControllerIdentity:
    """Who the controller is, for the record.

    Attributes
    ----------
    spec: the spec it was loaded from.
    name: its ``name`` attribute, else its class name.
    version: its ``version`` attribute, else the distribution version of
        its entry point, else None.
    source: path of its source file (None if unknown).
    sha256: SHA-256 of that file (None if unknown).
    qualname: module and class, ``module:Class``.
    params: constructor arguments.
    sample_time: its sample time. [s]
    doc: its docstring (first paragraph).
    """

    spec: str
    name: str
    version: str | None
    source: str | None
    sha256: str | None
    qualname: str
    params: dict = field(default_factory=dict)
    sample_time: float = DEFAULT_SAMPLE_TIME
    doc: str = ""
    claimed: tuple[str, ...] = ()
    """Fields that the plugin stated about itself, unverified (under
    --isolate: name, version, qualname, sample_time, doc). ``source`` and
    ``sha256`` are then computed by the scorer from the file it was given."""

    def to_dict(self) -> dict:
        # A claimed sample time that is no number is refused before any flight; as JSON it is null.
        ts = claimed_sample_time(self.sample_time)
        return {
            "spec": self.spec, "name": self.name, "version": self.version, "source": self.source,
            "sha256": self.sha256, "qualname": self.qualname, "params": self.params,
            "sample_time": ts if isinstance(ts, float) else None, "doc": self.doc, "claimed": list(self.claimed),
        }


NAME_CHARS, VERSION_CHARS, QUALNAME_CHARS, DOC_CHARS = 200, 100, 300, 2000
"""The most characters of a controller's name, version, qualname and doc that are recorded."""


def claimed_text(value, limit: int, lines: bool = False) -> str:
    """What a plugin says of itself, made safe to record and print: a str,
    int or float as text (anything else as ""), no control characters
    (newlines only where ``lines``), at most ``limit`` characters. The same
    in process and under --isolate, so a run's identity does not depend on
    its isolation (a 3 MB name was 3 MB of results.json in process and too
    large a message isolated)."""
    if value is None:
        return ""
    text = str(value) if isinstance(value, (str, int, float)) else ""
    return printable(text[:limit], "\n\t" if lines else "")


def parse_params(pairs) -> dict[str, Any]:
    """``["k=v", ...]`` to a dict; values are read as JSON when they parse
    (numbers, true/false, lists), else kept as strings."""
    params, given = {}, {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise PluginLoadError(f"--param {shown_text(pair)}: expected key=value, e.g. --param gain=0.5")
        key = key.strip()
        if key in given:
            raise PluginLoadError(f"--param {shown_path(key)} is given twice ({shown_text(given[key])} and "
                                  f"{shown_text(value)}); give it once")
        given[key] = value
        params[key] = param_value(value, key)
    return params


def param_value(text: str, name: str) -> Any:
    """A --param value: JSON where it parses (numbers, true/false, lists), else the text itself; an error
    for JSON nested deeper than Python's parser goes (50 000 brackets had ended in its RecursionError)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text
    except ValueError:  # an integer too long to read (Python's limit on digits) had been a traceback
        raise PluginLoadError(f"--param {name}: its value is {digits_text()}; give a number of fewer digits "
                              "(1e300, say)") from None
    except RecursionError:
        raise PluginLoadError(f"--param {name}: its value nests deeper than rcam-bench reads JSON; give a number, "
                              "true/false, a word, or a list of them") from None


def _value_problem(sig, params: dict, name: str) -> str | None:
    """Why a --param value cannot be what its parameter's default is (a
    number or true/false given a word, NaN, or infinity for a finite default), with the fix, or None. Only
    what the default shows is checked: a parameter without one takes anything."""
    for key, value in params.items():
        param = sig.parameters.get(key)
        default = None if param is None else param.default
        if isinstance(default, bool):
            if not isinstance(value, (bool, np.bool_)):
                return (f"--param {key}={shown_text(value)}: controller {name!r} defaults {key} to "
                        f"{json.dumps(default)}, a true/false; give --param {key}=true or --param {key}=false")
        elif isinstance(default, (int, float)):
            if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)):  # numpy's numbers too
                return (f"--param {key}={shown_text(value)}: controller {name!r} defaults {key} to {default!r}, "
                        f"a number (values are read as JSON: 0.5, 1e-3, true, [1, 2]; anything else is a word); "
                        f"give a number, e.g. --param {key}={default!r}")
            if value != value:
                return f"--param {key}=NaN: {key} must be a number (its default is {default!r}); give a number"
            if math.isinf(value) and not math.isinf(default):  # 1e999 reads as infinity
                return (f"--param {key}={shown_text(value)}: {key} must be a finite number (its default is "
                        f"{default!r}); give a finite number")
    return None


def _params_problem(factory, params: dict) -> str | None:
    """Why ``params`` (from --param) cannot be the arguments of ``factory``, with
    the fix, or None (also when its signature cannot be read)."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return None
    name = getattr(factory, "__qualname__", repr(factory))
    try:
        sig.bind(**params)
    except TypeError:
        pass
    else:
        return _value_problem(sig, params, name)
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    known = [p.name for p in sig.parameters.values() if p.kind in kinds]
    takes = f"its parameters: {', '.join(known)}" if known else "it takes none"
    open_ended = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
    unknown = [k for k in params if k not in known and not open_ended]
    if unknown:
        drop = ", ".join(f"--param {k}" for k in unknown)
        return (f"--param {unknown[0]}: controller {name!r} takes no parameter {unknown[0]!r} ({takes}); "
                f"drop {drop}" + ("" if not known else " or name one of its parameters"))
    missing = [p.name for p in sig.parameters.values() if p.kind in kinds and p.default is inspect.Parameter.empty
               and p.name not in params]
    if missing:
        return (f"controller {name!r} needs a value for {', '.join(missing)} ({takes}); "
                f"give it with --param {missing[0]}=...")
    return f"controller {name!r} cannot take the parameters {sorted(params)} ({takes})"


def is_controller_class(obj) -> bool:
    return inspect.isclass(obj) and callable(getattr(obj, "reset", None)) and callable(getattr(obj, "step", None))


def _missing_methods(obj) -> list[str]:
    return [m for m in ("reset", "step") if not callable(getattr(obj, m, None))]


def _sha256(path) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _check_file(path: Path) -> None:
    name = shown_path(path)
    is_dir, is_file = look_up(path, "controller file", "give the path of a .py, .fmu or .onnx file", PluginLoadError)
    if is_dir:
        raise PluginLoadError(
            f"controller file {name!r} is a directory, not a file; give the path of the .py file that "
            "defines the controller class (or of a .fmu or .onnx file)"
        )
    if not is_file and path.is_symlink():  # a loop (resolve() had raised RuntimeError) or a missing target
        raise PluginLoadError(f"controller file {name!r} is a symbolic link to no file (a loop, or its target is "
                              "missing); give the path of the file itself")
    if not is_file:
        raise PluginLoadError(
            f"controller file {name!r} not found (looked at {path.absolute()}); "
            "give the path of a .py, .fmu or .onnx file, package.module:Class or an entry point name"
        )


def _split_spec(spec: str) -> tuple[str, str | None]:
    """(file or module part, attribute or None) of a spec."""
    text = spec.strip()
    path_part, sep, attr = text.rpartition(":") if ":" in text else (text, "", "")
    return (path_part, attr or None) if sep else (text, None)


def spec_of(controller):
    """A controller given as a path (``pathlib.Path``, any ``os.PathLike``) as the spec text it names;
    anything else as it is. evaluate(Path("mine.py")) had been taken for a controller object."""
    return os.fspath(controller) if isinstance(controller, os.PathLike) else controller


def pinned(spec):
    """``spec`` with its file made absolute (other specs and controller
    objects as they are). A run that loads its controller more than once
    (a campaign's chunks, a sweep's points) loads the file it was given
    first, even after a controller in process has changed directory."""
    if not isinstance(spec, str):
        return spec
    part, attr = _split_spec(spec)
    if not _is_file_spec(part):
        return spec
    return str(Path(part).absolute()) + (f":{attr}" if attr else "")


def _is_file_spec(part: str) -> bool:
    return Path(part).suffix == ".py" or _model_suffix(part) is not None


def _model_suffix(part: str) -> str | None:
    """".fmu" or ".onnx" for a file of another toolchain (any case: tools on
    other systems write FMU and ONNX), else None."""
    suffix = Path(part).suffix.lower()
    return suffix if suffix in MODEL_FILES else None


def _module_file(modname: str) -> str | None:
    """The source file of a module, found without importing it or its packages."""
    from importlib.machinery import PathFinder

    search, found = None, None
    parts = modname.split(".")
    for k in range(len(parts)):
        found = PathFinder.find_spec(".".join(parts[: k + 1]), search)
        if found is None:
            return None
        search = found.submodule_search_locations
    return found.origin if found is not None and found.has_location else None


def resolve_source(spec: str) -> tuple[str | None, str | None]:
    """(source path, sha256) of the file a spec names, read by the caller
    without importing anything of the plugin (the scorer's identity under
    --isolate).

    Raises
    ------
    PluginLoadError: a file spec whose file does not exist or is a directory.
    """
    part, _ = _split_spec(spec)
    if _is_file_spec(part):
        path = Path(part)
        _check_file(path)
        source = str(path.resolve())
    elif ":" in spec:
        source = _module_file(part)
    else:
        eps = {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
        source = _module_file(eps[part].module) if part in eps else None
    return source, (_sha256(source) if source else None)


def _import_file(path: Path):
    _check_file(path)
    name = f"rcam_bench_plugin_{hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:
        sys.modules.pop(name, None)
        # No line where the file is not text at all (null bytes): it is not Python source.
        where = f", line {exc.lineno}" if exc.lineno else ""
        fix = "" if exc.lineno else "; a .py controller file is Python source text"
        if "codec can't decode" in str(exc.msg):  # a string literal in another encoding (Latin-1, cp1252)
            fix = "; save the file as UTF-8, or declare its encoding on its first line (PEP 263)"
        raise PluginLoadError(
            f"syntax error in controller file {str(path)!r}{where}: {exc.msg}{fix}"
            + (f"\n    {exc.text.rstrip()}" if exc.text else "")
        ) from None
    except BaseException as exc:  # SystemExit and KeyboardInterrupt raised by the plugin are its errors too
        if _real_interrupt(exc):
            raise
        sys.modules.pop(name, None)
        raise PluginLoadError(
            f"importing controller file {str(path)!r} failed: {type(exc).__name__}: {exc}\n"
            + _plugin_traceback(exc)
        ) from None
    return module


def _real_interrupt(exc: BaseException) -> bool:
    """A KeyboardInterrupt from rcam-bench's own signal handler (the user's
    Ctrl-C), not one the plugin raised itself."""
    from rcam_bench import interrupts

    return isinstance(exc, KeyboardInterrupt) and interrupts.requested()


def _plugin_traceback(exc: BaseException) -> str:
    """The traceback without rcam-bench's own frames."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if "rcam_bench" not in f.filename
              or "rcam_bench_plugin_" in f.filename]
    return "".join(traceback.format_list(frames)) + f"{type(exc).__name__}: {exc}"


def _not_a_module_name(modname: str) -> str | None:
    if all(part.isidentifier() for part in modname.split(".")):
        return None
    return (f"controller module {modname!r} is not a module name; give path/to/file.py, file.py:Class, "  # '', 'a..b'
            "package.module:Class or an entry point name")


def _import_module(modname: str):
    if _not_a_module_name(modname):
        raise PluginLoadError(_not_a_module_name(modname))
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        raise PluginLoadError(f"cannot import controller module {modname!r}: {exc}") from None
    except BaseException as exc:
        if _real_interrupt(exc):
            raise
        raise PluginLoadError(
            f"importing controller module {modname!r} failed: {type(exc).__name__}: {exc}\n" + _plugin_traceback(exc)
        ) from None


def _pick(module, where: str, attr: str | None):
    if attr is not None:
        if not hasattr(module, attr):
            names = [k for k in vars(module) if not k.startswith("_")]
            close = difflib.get_close_matches(attr, names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise PluginLoadError(f"{where} has no attribute {attr!r}{hint}")
        obj = getattr(module, attr)
        if inspect.isclass(obj):
            missing = _missing_methods(obj)
            if missing:
                raise PluginLoadError(
                    f"{where}:{attr} is not a controller: it has no {' and no '.join(m + '()' for m in missing)} method; "
                    "a controller needs reset(n, info) and step(t, measurements, references)"
                )
        elif not callable(obj):
            raise PluginLoadError(f"{where}:{attr} is neither a controller class nor a factory function")
        return obj
    if callable(getattr(module, "make_controller", None)):
        return module.make_controller
    own = [obj for obj in vars(module).values() if is_controller_class(obj) and obj.__module__ == module.__name__]
    if len(own) == 1:
        return own[0]
    if not own:
        near = [k for k, obj in vars(module).items()
                if inspect.isclass(obj) and obj.__module__ == module.__name__]
        hint = ""
        if near:
            hint = "; " + ", ".join(
                f"{k} lacks {' and '.join(m + '()' for m in _missing_methods(vars(module)[k]))}" for k in near
            )
        raise PluginLoadError(
            f"no controller class in {where}: define a class with reset(n, info) and "
            f"step(t, measurements, references), or a make_controller() factory{hint}"
        )
    names = ", ".join(sorted(c.__name__ for c in own))
    raise PluginLoadError(
        f"{where} defines {len(own)} controller classes ({names}): name the one to use, "
        f"e.g. {where}:{sorted(c.__name__ for c in own)[0]}"
    )


def _resolve(spec: str):
    """(factory, source path, distribution version) for a spec."""
    text = spec.strip()
    path_part, attr = _split_spec(text)
    if _is_file_spec(path_part):
        module = _import_file(Path(path_part))
        return _pick(module, path_part, attr), module.__file__, None
    if attr is not None:
        module = _import_module(path_part)
        obj = _pick(module, path_part, attr)
        return obj, getattr(module, "__file__", None), None
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    by_name = {ep.name: ep for ep in eps}
    if text in by_name:
        ep = by_name[text]
        try:
            obj = ep.load()
        except BaseException as exc:
            if _real_interrupt(exc):
                raise
            raise PluginLoadError(
                f"loading entry point {text!r} ({ep.value}) failed: {type(exc).__name__}: {exc}"
            ) from None
        module = sys.modules.get(getattr(obj, "__module__", ""), None)
        version = ep.dist.version if ep.dist is not None else None
        return obj, getattr(module, "__file__", None), version
    raise PluginLoadError(_unknown_name(text, by_name))


def _unknown_name(text: str, by_name: dict) -> str:
    close = difflib.get_close_matches(text, list(by_name), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    installed = f" (installed: {', '.join(sorted(by_name))})" if by_name else " (none installed)"
    return (f"controller {text!r} is not a .py file, a module:Class or an entry point of group "
            f"{ENTRY_POINT_GROUP!r}{installed}{hint}")


def spec_problem(spec: str) -> str | None:
    """Why ``spec`` names nothing to load, found without importing any of
    it: a file that is not there (or a directory, a device), a module that
    cannot be found, a name that is no installed entry point. None when it
    names something, which may still fail to load (a controller's own
    faults: a syntax error, no controller class, a failing import inside)."""
    part, attr = _split_spec(spec)
    if _is_file_spec(part):
        try:
            _check_file(Path(part))
        except PluginLoadError as exc:
            return str(exc)
        return None
    if attr is not None:
        if _not_a_module_name(part):
            return _not_a_module_name(part)
        top = part.split(".")[0]  # found without importing it (a package's parts import their parents)
        return None if importlib.util.find_spec(top) is not None else \
            f"cannot import controller module {part!r}: no module named {top!r}"
    by_name = {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
    return None if spec.strip() in by_name else _unknown_name(spec.strip(), by_name)


def file_problem(spec: str) -> str | None:
    """:func:`spec_problem` of a file spec (a .py, .fmu or .onnx file); None for a module or an entry
    point, which the load itself checks."""
    return spec_problem(spec) if _is_file_spec(_split_spec(spec)[0]) else None


def load_controller(spec: str, params: dict | None = None):
    """Import and build a controller.

    Returns
    -------
    (controller, :class:`ControllerIdentity`).

    Raises
    ------
    PluginLoadError: the spec names nothing usable (the message says why).
    ControllerError: the constructor raised (phase "construct").
    """
    params = dict(params or {})
    part, attr = _split_spec(spec)
    if _model_suffix(part):
        return _load_model_file(spec, Path(part), attr, params)
    factory, source, dist_version = _resolve(spec)
    problem = _params_problem(factory, params)
    if problem:
        raise PluginLoadError(problem)
    try:
        controller = factory(**params)
    except BaseException as exc:
        if _real_interrupt(exc):
            raise
        raise ControllerError(
            f"controller constructor {getattr(factory, '__qualname__', factory)!r} raised "
            f"{type(exc).__name__}: {exc}",
            phase="construct",
            detail=_plugin_traceback(exc),
        ) from None
    missing = _missing_methods(controller)
    if missing:
        raise PluginLoadError(
            f"{spec}: the object built is not a controller: it has no "
            f"{' and no '.join(m + '()' for m in missing)} method"
        )
    cls = type(controller)
    src = source
    try:
        src = inspect.getsourcefile(cls) or source
    except TypeError:
        pass
    version = getattr(controller, "version", None)
    # Its own docstring, else its module's (a plugin file's docstring explains its design).
    own = cls.__dict__.get("__doc__") or getattr(sys.modules.get(cls.__module__), "__doc__", None) or ""
    doc = inspect.cleandoc(own)
    sample_time = getattr(controller, "sample_time", DEFAULT_SAMPLE_TIME)
    identity = ControllerIdentity(
        spec=spec,
        name=claimed_text(getattr(controller, "name", cls.__name__), NAME_CHARS) or cls.__name__,
        version=claimed_text(version, VERSION_CHARS) if version is not None else dist_version,
        source=str(src) if src else None,
        sha256=_sha256(src) if src else None,
        qualname=claimed_text(f"{cls.__module__}:{cls.__qualname__}", QUALNAME_CHARS),
        params=params,
        sample_time=claimed_sample_time(sample_time),
        doc=claimed_text(doc.split("\n\n")[0], DOC_CHARS, lines=True),
    )
    return controller, identity


def _load_model_file(spec: str, path: Path, attr: str | None, params: dict):
    """A controller from an FMU or an ONNX file, through its adapter module."""
    if attr is not None:
        raise PluginLoadError(f"{spec}: a {path.suffix} file holds one controller; drop ':{attr}'")
    _check_file(path)
    adapter = importlib.import_module(MODEL_FILES[_model_suffix(str(path))])
    try:
        controller = adapter.load(path, params)
    except PluginLoadError:
        raise
    except BaseException as exc:
        if _real_interrupt(exc):
            raise
        raise PluginLoadError(f"loading {str(path)!r} failed: {type(exc).__name__}: {exc}") from None
    cls = type(controller)
    doc = inspect.cleandoc(getattr(controller, "__doc__", "") or "")
    identity = ControllerIdentity(
        spec=spec, name=claimed_text(controller.name, NAME_CHARS) or path.stem,
        version=None if controller.version is None else claimed_text(controller.version, VERSION_CHARS),
        source=str(path.resolve()), sha256=_sha256(path), qualname=f"{cls.__module__}:{cls.__qualname__}",
        params=params, sample_time=float(controller.sample_time),
        doc=claimed_text(doc.split("\n\n")[0], DOC_CHARS, lines=True),
    )
    return controller, identity
