"""Co-simulation FMUs (FMI 2.0 and 3.0) as controllers, through fmpy.

The convention (docs/toolchains.md has the user's account):

- **inputs** (causality ``input``, type Real / Float64, scalar) are named
  as the contract's measurements and references (``q``, ``VA``, ...,
  ``e_vert``, ``chi_ref``, ...) in the contract's units; an FMU declares
  only those it uses. Optional inputs ``dA_trim`` ... ``TH2_trim`` (or
  parameters of those names) are set to the aircraft's trim controls
  [rad] during initialisation.
- **outputs** ``dA, dT, dR, TH1, TH2`` (causality ``output``, Real /
  Float64): the increments over trim, in rad.
- a unit declared on any of these must be the contract's ("rad", "m/s",
  "-" or "1" for none); an undeclared unit is taken as the contract's.
- **parameters** (causality ``parameter``) are set with ``--param
  name=value`` before initialisation.
- the sample time is the FMU's ``DefaultExperiment stepSize``, else 0.02 s.

Per controller sample at time t the adapter sets every aircraft's inputs
to the measurements and references at t, calls ``doStep(t, sample time)``
and reads the outputs: the increments held from t to the next sample (a
discrete controller computed at t). FMUs are scalar: one instance per
aircraft, all of one loaded library.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import weakref
from pathlib import Path

import numpy as np

from rcam_bench.controller import (
    DEFAULT_SAMPLE_TIME,
    INCREMENTS,
    MEASUREMENTS,
    REFERENCES,
    TRIM_INPUTS,
    contract_unit,
)
from rcam_bench.errors import PluginLoadError
from rcam_bench.plugins.extras import first_line, require

_REAL = {"Real", "Float64"}
_DIMENSIONLESS = {"-", "1", ""}
_FUNCTIONS = {
    "2.0": ("fmi2Instantiate", "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
            "fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2Terminate", "fmi2FreeInstance"),
    "3.0": ("fmi3InstantiateCoSimulation", "fmi3EnterInitializationMode", "fmi3ExitInitializationMode",
            "fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep", "fmi3Terminate", "fmi3FreeInstance"),
}
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


def _unit(var) -> str | None:
    unit = var.unit if var.unit is not None else getattr(var.declaredType, "unit", None)
    return None if unit is None else str(unit)


def _unit_fits(declared: str | None, contract: str) -> bool:
    if declared is None:
        return True
    if contract == "-":
        return declared.strip() in _DIMENSIONLESS
    return declared.replace(" ", "") == contract


class FMUController:
    """A co-simulation FMU as a batch controller (see the module docstring).

    Parameters
    ----------
    path: the .fmu file.
    **params: values of the FMU's parameters, by name.

    Raises
    ------
    PluginLoadError: the FMU does not follow the convention, cannot be
        loaded on this platform, or fails its trial step (the message names
        the variable, the function or the status).
    """

    def __init__(self, path, **params):
        require("fmpy", "fmu", "an FMU controller")
        from fmpy import extract
        from fmpy.model_description import read_model_description

        self.path = Path(path)
        where = f"FMU {str(path)!r}"
        try:
            # Our own handle, closed here: fmpy leaves its own open when validation fails.
            with open(self.path, "rb") as f:
                md = read_model_description(f)
        except Exception as exc:  # not a zip, no modelDescription.xml, invalid XML
            problems = getattr(exc, "problems", None)
            if problems:
                what = "its modelDescription.xml is invalid: " + "; ".join(map(str, problems[:3]))
            elif isinstance(exc, (AttributeError, TypeError, KeyError)):  # fmpy met a document it cannot read
                what = "its modelDescription.xml is not an FMI model description (no fmiVersion)"
            else:
                what = first_line(exc)
            raise PluginLoadError(f"{where} cannot be read: {what}; give an FMI 2.0 or 3.0 co-simulation FMU") \
                from None
        if md.fmiVersion not in _FUNCTIONS:
            raise PluginLoadError(f"{where} is FMI {md.fmiVersion}; rcam-bench runs FMI 2.0 and 3.0 co-simulation "
                                  "FMUs: export it as one of those")
        if md.coSimulation is None:
            raise PluginLoadError(f"{where} has no co-simulation interface (model exchange only); export it for "
                                  "co-simulation")
        self.fmi_version = md.fmiVersion
        by_name = {v.name: v for v in md.modelVariables}
        self._inputs, self._trims = self._check_inputs(where, md.modelVariables)
        self._outputs = self._check_outputs(where, by_name)
        self._params = self._check_params(where, by_name, params)

        self.name = md.modelName or self.path.stem
        self.version = md.version
        self.__doc__ = md.description or f"FMI {md.fmiVersion} co-simulation FMU {self.path.name}"
        step = getattr(md.defaultExperiment, "stepSize", None)
        self.sample_time = float(step) if step not in (None, "") else DEFAULT_SAMPLE_TIME

        self._dir = tempfile.mkdtemp(prefix="rcam-bench-fmu-")
        self._instances: list = []
        self._keep: list = []
        self._slave = None
        self._box: list = [None]  # the loaded library, for the finalizer
        weakref.finalize(self, _release, self._instances, self._box, self._dir)
        try:
            extract(str(self.path), self._dir)
        except Exception as exc:
            raise PluginLoadError(f"{where} cannot be extracted: {first_line(exc)}") from None
        self._slave = self._load(where, md)
        self._box[0] = self._slave
        self._probe(where)

    # --- checks of the convention ---------------------------------------------

    @staticmethod
    def _check_inputs(where, variables):
        known = set(MEASUREMENTS) | set(REFERENCES)
        inputs, trims = [], []
        for v in variables:
            if v.causality == "input" or (v.causality == "parameter" and v.name in TRIM_INPUTS):
                if v.name not in known and v.name not in TRIM_INPUTS:
                    raise PluginLoadError(
                        f"{where}: input {v.name!r} is none of the contract's measurements "
                        f"({', '.join(MEASUREMENTS)}), references ({', '.join(REFERENCES)}) or trim inputs "
                        f"({', '.join(TRIM_INPUTS)}); rename it, or make it a parameter")
                _check_real(where, "input", v)
                (trims if v.name in TRIM_INPUTS else inputs).append(v)
            elif v.name in known and v.causality not in ("output", "local", "calculatedParameter", "independent"):
                raise PluginLoadError(f"{where}: variable {v.name!r} has causality {v.causality!r}; the contract's "
                                      f"{v.name} reaches an FMU as an input")
        return inputs, trims

    @staticmethod
    def _check_outputs(where, by_name):
        outputs = []
        for k in INCREMENTS:
            v = by_name.get(k)
            if v is None:
                raise PluginLoadError(f"{where} has no output {k!r}: the increments {', '.join(INCREMENTS)} over trim "
                                      "[rad] are outputs of these names")
            if v.causality != "output":
                raise PluginLoadError(f"{where}: variable {k!r} has causality {v.causality!r}; the increment {k} must "
                                      "be an output")
            _check_real(where, "output", v)
            outputs.append(v)
        return outputs

    @staticmethod
    def _check_params(where, by_name, params):
        names = sorted(v.name for v in by_name.values() if v.causality == "parameter" and v.name not in TRIM_INPUTS)
        out = []
        for key, value in params.items():
            v = by_name.get(key)
            if v is None or v.causality != "parameter" or key in TRIM_INPUTS:
                import difflib

                close = difflib.get_close_matches(key, names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                listed = ", ".join(names) if names else "none"
                raise PluginLoadError(f"{where} has no parameter {key!r}{hint} (its parameters: {listed})")
            if v.variability not in ("fixed", "tunable") and v.variability is not None:
                raise PluginLoadError(f"{where}: parameter {key!r} is {v.variability}, not settable")
            kind = v.type
            try:
                if kind in ("Real", "Float64", "Float32"):
                    if isinstance(value, bool):
                        raise TypeError
                    value = float(value)
                elif kind == "Boolean":
                    if not isinstance(value, bool):
                        raise TypeError
                elif kind == "String":
                    value = str(value)
                elif kind == "Integer" or kind.startswith(("Int", "UInt")):
                    if isinstance(value, bool) or float(value) != int(value):
                        raise TypeError
                    value = int(value)
                else:
                    raise PluginLoadError(f"{where}: parameter {key!r} is of type {kind}, which --param cannot set")
            except (TypeError, ValueError):
                raise PluginLoadError(f"{where}: parameter {key!r} is {kind}; --param {key}={value!r} is not one") \
                    from None
            out.append((v, value))
        return out

    # --- loading -----------------------------------------------------------------

    def _load(self, where, md):
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        cls = FMU2Slave if md.fmiVersion == "2.0" else FMU3Slave
        try:
            slave = cls(guid=md.guid, modelIdentifier=md.coSimulation.modelIdentifier, unzipDirectory=self._dir,
                        instanceName=self.name)
        except AttributeError as exc:  # a function of the standard missing from the library
            missing = str(exc).split(":")[-1].strip()
            raise PluginLoadError(f"{where}: its library lacks {missing}; an FMI {md.fmiVersion} co-simulation FMU "
                                  "exports every function of the standard") from None
        except Exception as exc:
            raise PluginLoadError(f"{where} cannot be loaded here: {first_line(exc)} (an FMU needs a binary for this "
                                  "platform in binaries/)") from None
        for name in _FUNCTIONS[md.fmiVersion]:
            if name not in slave._functions:
                raise PluginLoadError(f"{where}: its library lacks {name}")
        return slave

    def _probe(self, where):
        """Instantiate, initialise and step one instance once: a broken FMU is
        a load error, reported before any flight."""
        try:
            self.reset(1, None)
            x = np.zeros((len(self._inputs), 1))
            self._exchange(0.0, x, 1)
        except FMUError as exc:
            raise PluginLoadError(f"{where}: the trial step failed: {exc}") from None
        finally:
            self._free()

    # --- the controller ---------------------------------------------------------

    def _call(self, what: str, i: int, func, *args):
        from fmpy.fmi1 import FMICallException

        try:
            return func(*args)
        except FMICallException as exc:
            self._failed(exc.function, exc.status, i, what)

    def _free(self):
        _free_instances(self._slave, self._instances)
        self._keep.clear()

    def reset(self, n, info):
        """One initialised instance per aircraft, told its trim."""
        self._free()
        s = self._slave
        trims = np.zeros((len(INCREMENTS), n)) if info is None else np.asarray(info.trim_controls, float)
        trim_rows = [TRIM_INPUTS.index(v.name) for v in self._trims]
        fmi3 = self.fmi_version == "3.0"
        for i in range(n):
            try:
                s.instantiate()
            except Exception as exc:
                raise FMUError(f"instantiating aircraft {i}'s instance failed: {first_line(exc)}") from None
            c = s.component
            self._instances.append(c)
            if fmi3:
                self._keep.append((s.logMessage, s.intermediateUpdate))
            for v, value in self._params:
                self._call("setting parameter " + v.name, i, self._setter(v), [v.valueReference], [value])
            if fmi3:
                self._call("initialisation", i, s.enterInitializationMode, None, 0.0)
            else:
                self._call("initialisation", i, s.setupExperiment, None, 0.0)
                self._call("initialisation", i, s.enterInitializationMode)
            if self._trims:
                values = [float(trims[r, i]) for r in trim_rows]
                self._call("setting the trim", i, self._setter(None), [v.valueReference for v in self._trims],
                           values)
            self._call("initialisation", i, s.exitInitializationMode)
        k = len(self._inputs)
        self._x = np.zeros((n, max(k, 1)))
        self._y = np.zeros((n, len(INCREMENTS)))
        dbl = ctypes.POINTER(ctypes.c_double)
        self._px = [self._x[i].ctypes.data_as(dbl) for i in range(n)]
        self._py = [self._y[i].ctypes.data_as(dbl) for i in range(n)]
        vr = ctypes.c_uint32 if fmi3 else ctypes.c_uint
        self._vr_in = (vr * max(k, 1))(*[v.valueReference for v in self._inputs])
        self._vr_out = (vr * len(INCREMENTS))(*[v.valueReference for v in self._outputs])
        self._sel = np.array([(MEASUREMENTS + REFERENCES).index(v.name) for v in self._inputs], dtype=int)

    def _setter(self, v):
        s = self._slave
        kind = "Real" if v is None else v.type
        if self.fmi_version == "2.0":
            return {"Real": s.setReal, "Integer": s.setInteger, "Boolean": s.setBoolean,
                    "String": s.setString}[kind]
        name = {"Real": "Float64", "Boolean": "Boolean", "String": "String"}.get(kind, kind)
        return getattr(s, "set" + name)

    def step(self, t, measurements, references):
        x = np.concatenate([measurements.array, references.array])[self._sel]
        self._exchange(t, x, measurements.n)
        return self._y.T.copy()

    def _exchange(self, t, x, n):
        """Inputs in, one doStep, outputs out, for every aircraft: the library's
        functions as fmpy bound them (argument types set), called directly,
        their status checked here; thousands of calls per sample."""
        k = len(self._inputs)
        self._x[:, :k] = x.T
        h = ctypes.c_double(self.sample_time)
        now = ctypes.c_double(t)
        dll, px, py, vin, vout = self._slave.dll, self._px, self._py, self._vr_in, self._vr_out
        if self.fmi_version == "3.0":
            set_in, do_step, get_out = dll.fmi3SetFloat64, dll.fmi3DoStep, dll.fmi3GetFloat64
            flags = [ctypes.c_bool() for _ in range(3)]
            last = ctypes.c_double()
            refs = [ctypes.byref(f) for f in flags] + [ctypes.byref(last)]
            for i, c in enumerate(self._instances[:n]):
                if k:
                    status = set_in(c, vin, k, px[i], k)
                    if status > 1:
                        self._failed("fmi3SetFloat64", status, i, "setting the inputs")
                status = do_step(c, now, h, True, *refs)
                if status > 1:
                    self._failed("fmi3DoStep", status, i, "stepping")
                if flags[1].value:
                    raise FMUError(f"fmi3DoStep asked to terminate the simulation for aircraft {i}")
                status = get_out(c, vout, 5, py[i], 5)
                if status > 1:
                    self._failed("fmi3GetFloat64", status, i, "reading the outputs")
        else:
            set_in, do_step, get_out = dll.fmi2SetReal, dll.fmi2DoStep, dll.fmi2GetReal
            for i, c in enumerate(self._instances[:n]):
                if k:
                    status = set_in(c, vin, k, px[i])
                    if status > 1:
                        self._failed("fmi2SetReal", status, i, "setting the inputs")
                status = do_step(c, now, h, 1)
                if status > 1:
                    self._failed("fmi2DoStep", status, i, "stepping")
                status = get_out(c, vout, 5, py[i])
                if status > 1:
                    self._failed("fmi2GetReal", status, i, "reading the outputs")

    @staticmethod
    def _failed(function: str, status: int, i: int, what: str):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        raise FMUError(f"{function} returned status {label} for aircraft {i} ({what})")


class FMUError(RuntimeError):
    """An FMI call of the FMU failed: the message names the function, the status and the aircraft."""


def _free_instances(slave, instances) -> None:
    if slave is None:
        instances.clear()
        return
    for c in instances:
        try:
            (slave.fmi3FreeInstance if hasattr(slave, "fmi3FreeInstance") else slave.fmi2FreeInstance)(c)
        except Exception:
            pass
    instances.clear()


def _release(instances, box, folder) -> None:
    """Free the instances and the library, remove the extracted FMU."""
    slave = box[0]
    _free_instances(slave, instances)
    if slave is not None:
        try:
            slave.freeLibrary()
        except Exception:
            pass
    shutil.rmtree(folder, ignore_errors=True)


def _check_real(where, role, v) -> None:
    if v.type not in _REAL:
        raise PluginLoadError(f"{where}: {role} {v.name!r} is of type {v.type}; it must be Real (FMI 2.0) or Float64 "
                              "(FMI 3.0)")
    if getattr(v, "dimensions", None):
        raise PluginLoadError(f"{where}: {role} {v.name!r} is an array; the contract's signals are scalars")
    unit, contract = _unit(v), contract_unit(v.name)
    if not _unit_fits(unit, contract):
        raise PluginLoadError(f"{where}: {role} {v.name!r} is declared in {unit!r}; the contract gives it in "
                              f"{contract!r}" + (" (no unit)" if contract == "-" else ""))


def load(path, params: dict):
    """An :class:`FMUController` for ``path`` (the loader's entry)."""
    return FMUController(path, **params)
