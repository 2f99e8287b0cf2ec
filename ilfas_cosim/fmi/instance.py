"""A model instance: one FMU instantiated through fmpy, stepped on its raw FMI layer.

fmpy's documented ``setReal``/``getReal`` build new ctypes arrays on every call, which
doubles the cost of a ship-step. Here value references are resolved once into a
:class:`Port`, whose ctypes buffer is shared with a numpy view; a step is then three raw
FMI calls and no allocation. Call order (as libcosim's slave):
``ModelInstance(...)`` → ``set_parameters`` → ``initialize`` → (``Port.write`` /
``do_step`` / ``Port.read``)… → ``close``. ``save_state``/``restore_state`` rewind an
instance bit for bit; ``reset`` returns it to instantiated for new parameters.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import shutil
import tempfile
import zipfile
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2FMUstate,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
)
from fmpy.fmi2 import defaultCallbacks as _fmpy_callbacks

from ..cache import check_private, file_hash, private_folder
from ..errors import ConfigError, ModelCallError, ModelError
from .archive import member_problems
from .build import ensure_built

log = logging.getLogger(__name__)

_STATUS_OK_OR_WARNING = 1


def _unzip_dir(fmu_path: Path) -> Path:
    """Extract once per FMU content into the private cache and share the folder between
    instances and processes; an archive with members outside it is refused, and a failed
    extraction leaves nothing behind."""
    digest = file_hash(fmu_path)[:16]
    root = private_folder("unzipped")
    target = root / f"{fmu_path.stem}-{digest}"
    if not (target / "modelDescription.xml").is_file():
        try:
            problems = member_problems(fmu_path)
        except (zipfile.BadZipFile, OSError) as e:
            raise ModelError(f"FMU {fmu_path} is not a readable zip archive ({e}); rebuild it "
                             "with 'ilfas-cosim fmus build' or give another file") from None
        if problems:
            raise ModelError(f"FMU {fmu_path}: {problems[0]}")
        tmp = Path(tempfile.mkdtemp(dir=root, prefix=".extract-"))
        try:
            try:
                extract(str(fmu_path), str(tmp))
            except Exception as e:  # fmpy raises bare Exceptions for bad archives
                raise ModelError(f"FMU {fmu_path} could not be unpacked ({e}); rebuild it "
                                 "with 'ilfas-cosim fmus build' or give another file") from None
            try:
                os.replace(tmp, target)
            except OSError:  # another process won the race; theirs is identical
                pass
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    check_private(target)
    return target


class Port:
    """A fixed set of variables of one instance with a reusable buffer.

    ``values`` is a numpy view of the ctypes buffer: write into it, then :meth:`write`;
    or :meth:`read` and look at it. No allocation happens per call.
    """

    def __init__(self, instance: ModelInstance, names: Sequence[str], integer: bool = False,
                 buffer: np.ndarray | None = None):
        self.instance = instance
        self.names = tuple(names)
        n = len(self.names)
        self._vr = (fmi2ValueReference * n)(*(instance.value_reference(x) for x in self.names))
        ctype = fmi2Integer if integer else fmi2Real
        if buffer is None:
            self._buf = (ctype * n)()
            self.values = np.ctypeslib.as_array(self._buf) if n else np.zeros(0)
        else:
            # caller-owned memory, e.g. one row of an (N, k) array holding every ship's state,
            # so the C algorithm writes where Python reads without a copy
            dtype = np.int32 if integer else np.float64
            if buffer.dtype != dtype or buffer.shape != (n,) or not buffer.flags.c_contiguous:
                raise ValueError(f"port buffer must be a contiguous ({n},) {dtype.__name__} "
                                 f"array, got {buffer.shape} {buffer.dtype}")
            self.values = buffer
            self._buf = buffer.ctypes.data_as(ctypes.POINTER(ctype))
        self._n = ctypes.c_size_t(n)
        self._get_name = "fmi2GetInteger" if integer else "fmi2GetReal"
        self._set_name = "fmi2SetInteger" if integer else "fmi2SetReal"
        self._get = instance._bare(self._get_name)
        self._set = instance._bare(self._set_name)

    def read(self) -> np.ndarray:
        status = self._get(self.instance._component, self._vr, self._n, self._buf)
        if status > _STATUS_OK_OR_WARNING:
            self.instance._raise(self._get_name, status)
        return self.values

    def write(self, values: Iterable[float] | None = None) -> None:
        if values is not None:
            self.values[:] = values
        status = self._set(self.instance._component, self._vr, self._n, self._buf)
        if status > _STATUS_OK_OR_WARNING:
            self.instance._raise(self._set_name, status)


class ModelInstance:
    """One FMI 2.0 Co-Simulation instance of the FMU at ``fmu_path``, named ``name``."""

    def __init__(self, fmu_path: str | Path, name: str, *, logging_on: bool = False) -> None:
        self.fmu_path = ensure_built(Path(fmu_path))
        self.name = name
        try:
            self.model_description = read_model_description(str(self.fmu_path))
        except Exception as e:  # fmpy raises bare exceptions for broken archives
            raise ModelError(f"FMU {self.fmu_path} cannot be read: {e}") from None
        md = self.model_description
        if md.coSimulation is None:
            raise ModelError(f"FMU {self.fmu_path} has no Co-Simulation interface; "
                             "ilfas-cosim steps Co-Simulation FMUs only")
        self.variables = {v.name: v for v in md.modelVariables}
        self.time = 0.0
        self.log_messages: deque[str] = deque(maxlen=32)
        self._logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = _fmpy_callbacks.allocateMemory
        self._callbacks.freeMemory = _fmpy_callbacks.freeMemory
        self._slave = FMU2Slave(guid=md.guid, unzipDirectory=str(_unzip_dir(self.fmu_path)),
                                modelIdentifier=md.coSimulation.modelIdentifier,
                                instanceName=name)
        self._slave.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        self._raw = self._slave._functions
        self._component = ctypes.c_void_p(self._slave.component)
        self._do_step = self._bare("fmi2DoStep")
        self._t_arg, self._h_arg, self._true = ctypes.c_double(), ctypes.c_double(), ctypes.c_int(1)
        self._initialized = False
        self._closed = False

    def _bare(self, function: str):
        """A fresh pointer to an FMI function without ctypes argument conversion.

        Hot-path callers pass ready-made ctypes objects, which saves ~0.3 us per call over
        fmpy's typed pointers.
        """
        fn = self._slave.dll[function]
        fn.restype = ctypes.c_int
        return fn

    # -- logging and errors -------------------------------------------------------------
    def _on_log(self, env: int | None, instance_name: bytes | None, status: int,
                category: bytes | None, message: bytes | None) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        self.log_messages.append(text)
        level = logging.DEBUG if status == 0 else logging.WARNING if status == 1 else logging.ERROR
        log.log(level, "[%s] %s", self.name, text)

    def last_log_message(self) -> str | None:
        return self.log_messages[-1] if self.log_messages else None

    def _raise(self, function: str, status: int) -> None:
        raise ModelCallError(self.name, function, status, self.time, self.last_log_message())

    def _check(self, function: str, status: int) -> None:
        if status > _STATUS_OK_OR_WARNING:
            self._raise(function, status)

    # -- variables ----------------------------------------------------------------------
    def value_reference(self, name: str) -> int:
        try:
            return self.variables[name].valueReference
        except KeyError:
            raise ModelError(f"FMU {self.fmu_path.name} (instance '{self.name}') has no variable "
                             f"'{name}'; map it in the config or use another FMU") from None

    def require(self, names: Iterable[str], role: str) -> None:
        """Fail with one line if the FMU lacks a variable its role needs."""
        missing = [n for n in names if n not in self.variables]
        if missing:
            raise ModelError(f"FMU {self.fmu_path.name} lacks variable(s) {', '.join(missing)} "
                             f"required of a {role} FMU (docs/design.md lists them)")

    def port(self, names: Sequence[str], buffer: np.ndarray | None = None) -> Port:
        """A reusable buffer for Real variables ``names`` (inputs to write, outputs to read);
        ``buffer`` lends the port caller-owned memory instead of its own."""
        return Port(self, names, buffer=buffer)

    def get(self, names: Sequence[str]) -> np.ndarray:
        """Convenience read (allocates): use a :class:`Port` in loops."""
        return self.port(names).read().copy()

    def set_parameters(self, parameters: Mapping[str, float | int]) -> None:
        """Set parameters (before :meth:`initialize`), checking names, types and ranges."""
        reals, ints = self.check_parameters(parameters)
        if reals:
            Port(self, list(reals)).write(list(reals.values()))
        if ints:
            Port(self, list(ints), integer=True).write(list(ints.values()))

    def check_parameters(self, parameters: Mapping[str, float | int]
                         ) -> tuple[dict[str, float], dict[str, int]]:
        """Check names, types and ranges without setting anything: (reals, integers)."""
        reals: dict[str, float] = {}
        ints: dict[str, int] = {}
        for name, value in parameters.items():
            var = self.variables.get(name)
            if var is None:
                known = sorted(v.name for v in self.variables.values()
                               if v.causality == "parameter")
                hint = f"; its parameters: {', '.join(known)}" if len(known) <= 12 else ""
                raise ConfigError(f"FMU {self.fmu_path.name} has no parameter '{name}' "
                                  f"(instance '{self.name}'); check the spelling in the config"
                                  + hint)
            if var.causality not in ("parameter", "input"):
                raise ConfigError(f"FMU {self.fmu_path.name}: '{name}' is an {var.causality}, "
                                  "not a parameter, and cannot be set")
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"FMU {self.fmu_path.name}: parameter '{name}' = {value!r} "
                                  "is not a number") from None
            lo = float(var.min) if var.min is not None else -math.inf
            hi = float(var.max) if var.max is not None else math.inf
            if math.isnan(x) or not lo <= x <= hi:
                raise ConfigError(f"FMU {self.fmu_path.name}: parameter '{name}' = {value!r} is "
                                  f"outside its range [{lo:g}, {hi:g}] (instance '{self.name}')")
            if var.type == "Real":
                reals[name] = x
            elif var.type in ("Integer", "Enumeration"):
                if x != int(x):
                    raise ConfigError(f"FMU {self.fmu_path.name}: parameter '{name}' = {value!r} "
                                      "must be an integer")
                ints[name] = int(x)
            else:
                raise ConfigError(f"FMU {self.fmu_path.name}: parameter '{name}' has type "
                                  f"{var.type}, which ilfas-cosim does not set")
        return reals, ints

    # -- life cycle -----------------------------------------------------------------------
    def initialize(self, start_time: float = 0.0) -> None:
        """Setup, enter and exit initialisation: parameters are checked by the FMU here."""
        self._check("fmi2SetupExperiment",
                    self._raw["fmi2SetupExperiment"](self._component, 0, 0.0, start_time, 0, 0.0))
        self._check("fmi2EnterInitializationMode",
                    self._raw["fmi2EnterInitializationMode"](self._component))
        self._check("fmi2ExitInitializationMode",
                    self._raw["fmi2ExitInitializationMode"](self._component))
        self.time = start_time
        self._initialized = True

    def do_step(self, h: float) -> None:
        """Advance by ``h`` seconds from the current time."""
        self._t_arg.value = self.time
        self._h_arg.value = h
        status = self._do_step(self._component, self._t_arg, self._h_arg, self._true)
        if status > _STATUS_OK_OR_WARNING:
            self._raise("fmi2DoStep", status)
        self.time += h

    def reset(self) -> None:
        """Back to the instantiated state with start values (then parameters, initialize)."""
        self._check("fmi2Reset", self._raw["fmi2Reset"](self._component))
        self.time = 0.0
        self._initialized = False

    def save_state(self) -> tuple[fmi2FMUstate, float]:
        state = fmi2FMUstate()
        self._check("fmi2GetFMUstate",
                    self._raw["fmi2GetFMUstate"](self._component, ctypes.byref(state)))
        return state, self.time

    def restore_state(self, saved: tuple[fmi2FMUstate, float]) -> None:
        state, t = saved
        self._check("fmi2SetFMUstate", self._raw["fmi2SetFMUstate"](self._component, state))
        self.time = t

    def free_state(self, saved: tuple[fmi2FMUstate, float]) -> None:
        state, _ = saved
        self._raw["fmi2FreeFMUstate"](self._component, ctypes.byref(state))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._initialized:
                self._raw["fmi2Terminate"](self._component)
        finally:
            self._slave.freeInstance()

    def __enter__(self) -> ModelInstance:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ModelInstance({self.fmu_path.name!r}, name={self.name!r}, t={self.time:g})"
