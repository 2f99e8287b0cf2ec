"""One C call per communication step for a whole set of model instances.

Python's ctypes costs about a microsecond per call, so three FMI calls per ship per step
dominate a nine-ship co-simulation. :class:`Stepper` hands the resolved function pointers,
value references and :class:`~ilfas_cosim.fmi.instance.Port` buffers to a tiny C kernel
(``stepper.c``, compiled on first use like the FMUs) that performs a fixed-step Jacobi step:
copy routed outputs (time t) to inputs, then set inputs, ``fmi2DoStep``, get outputs for
every instance. Ports stay the Python-visible buffers, so reading states costs nothing.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path

from ..native import load_kernel
from .instance import ModelInstance, Port

_SOURCE = Path(__file__).with_name("stepper.c")
_FUNCTIONS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")


class _Slot(ctypes.Structure):
    _fields_ = [("component", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("do_step", ctypes.c_void_p), ("get_real", ctypes.c_void_p),
                ("in_vr", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("in_buf", ctypes.c_void_p), ("out_vr", ctypes.c_void_p),
                ("n_out", ctypes.c_size_t), ("out_buf", ctypes.c_void_p)]


class _Route(ctypes.Structure):
    _fields_ = [("src_slot", ctypes.c_int), ("src_index", ctypes.c_int),
                ("dst_slot", ctypes.c_int), ("dst_index", ctypes.c_int)]


def _library() -> ctypes.CDLL:
    dll = load_kernel(_SOURCE)
    for name in ("ilfas_step", "ilfas_run", "ilfas_run_groups"):
        getattr(dll, name).restype = ctypes.c_int
    return dll


class _Group(ctypes.Structure):
    _fields_ = [("slots", ctypes.c_void_p), ("n_slots", ctypes.c_int),
                ("routes", ctypes.c_void_p), ("n_routes", ctypes.c_int),
                ("t", ctypes.c_double)]


class Stepper:
    """Fixed-step Jacobi algorithm over ``members`` in one C call per step.

    ``members``: (instance, input port or None, output port or None), stepped in order.
    ``routes``: (source member, output index, destination member, input index) copies made
    at the start of each step from the outputs read at the end of the previous one.
    """

    def __init__(self, members: Sequence[tuple[ModelInstance, Port | None, Port | None]],
                 routes: Sequence[tuple[int, int, int, int]] = ()) -> None:
        self._dll = _library()
        self.instances = [m[0] for m in members]
        self._keep = []  # ctypes objects the C side points into
        slots = (_Slot * len(members))()
        for slot, (inst, inp, out) in zip(slots, members):
            dll = inst._slave.dll
            fns = [ctypes.cast(dll[f], ctypes.c_void_p).value for f in _FUNCTIONS]
            slot.component = inst._component.value
            slot.set_real, slot.do_step, slot.get_real = fns
            for prefix, port in (("in", inp), ("out", out)):
                n = len(port.names) if port is not None else 0
                setattr(slot, f"n_{prefix}", n)
                if n:
                    setattr(slot, f"{prefix}_vr", ctypes.cast(port._vr, ctypes.c_void_p).value)
                    setattr(slot, f"{prefix}_buf", ctypes.cast(port._buf, ctypes.c_void_p).value)
                    self._keep.append(port)
        for src, i, dst, j in routes:
            src_port, dst_port = members[src][2], members[dst][1]
            if src_port is None or dst_port is None or not (
                    0 <= i < len(src_port.names) and 0 <= j < len(dst_port.names)):
                raise ValueError(f"route {(src, i, dst, j)} does not name an output and an "
                                 "input of the members")
        self._routes = (_Route * max(1, len(routes)))(*[_Route(*r) for r in routes])
        self._n_routes = len(routes)
        self._slots = slots
        self._fn = ctypes.c_int()
        self._status = ctypes.c_int()
        self._done = ctypes.c_int()
        self._t = ctypes.c_double()
        self._h = ctypes.c_double()

    @property
    def time(self) -> float:
        return self.instances[0].time if self.instances else 0.0

    def _fail(self, rc: int) -> None:
        inst = self.instances[rc - 1]
        inst._raise(_FUNCTIONS[self._fn.value], self._status.value)

    def step(self, h: float) -> None:
        t = self.time
        rc = self._dll.ilfas_step(self._slots, len(self.instances), self._routes,
                                  self._n_routes, ctypes.c_double(t), ctypes.c_double(h),
                                  ctypes.byref(self._fn), ctypes.byref(self._status))
        if rc:
            self._fail(rc)
        for inst in self.instances:
            inst.time = t + h

    def run(self, n: int, h: float) -> None:
        """``n`` steps of ``h`` in one call (inputs held, routes applied every step)."""
        t = self.time
        rc = self._dll.ilfas_run(self._slots, len(self.instances), self._routes,
                                 self._n_routes, ctypes.c_double(t), ctypes.c_double(h), n,
                                 ctypes.byref(self._fn), ctypes.byref(self._status),
                                 ctypes.byref(self._done))
        for _ in range(self._done.value):
            t += h
        for inst in self.instances:
            inst.time = t
        if rc:
            self._fail(rc)


class StepperBatch:
    """Independent :class:`Stepper` s (one per episode of a vector environment), each at
    its own time, stepped in one C call: what each would do alone, float for float."""

    def __init__(self) -> None:
        self._dll = _library()
        self._steppers: list[Stepper] = []
        self._groups = (_Group * 1)()
        self._fn, self._status = ctypes.c_int(), ctypes.c_int()
        self._slot, self._done = ctypes.c_int(), ctypes.c_int()

    def _bind(self, steppers: Sequence[Stepper]) -> None:
        """Point the C groups at ``steppers`` (only when the set changed: a slot's new case)."""
        if len(steppers) == len(self._steppers) and all(
                a is b for a, b in zip(steppers, self._steppers)):
            return
        self._steppers = list(steppers)
        self._groups = (_Group * max(1, len(steppers)))()
        for g, st in zip(self._groups, steppers):
            g.slots = ctypes.cast(st._slots, ctypes.c_void_p).value
            g.n_slots = len(st.instances)
            g.routes = ctypes.cast(st._routes, ctypes.c_void_p).value
            g.n_routes = st._n_routes

    def run(self, steppers: Sequence[Stepper], n: int, h: float) -> None:
        """``n`` steps of ``h`` of every stepper (inputs held, routes applied every step)."""
        self._bind(steppers)
        for g, st in zip(self._groups, steppers):
            g.t = st.time
        rc = self._dll.ilfas_run_groups(self._groups, len(steppers), ctypes.c_double(h), n,
                                        ctypes.byref(self._fn), ctypes.byref(self._status),
                                        ctypes.byref(self._slot), ctypes.byref(self._done))
        failed = rc - 1 if rc else len(steppers)
        for k, (g, st) in enumerate(zip(self._groups, steppers)):
            if k > failed:
                break
            t = g.t
            for inst in st.instances:
                inst.time = t
        if rc:
            st = steppers[failed]
            st._fn.value = self._fn.value
            st._status.value = self._status.value
            st._fail(self._slot.value)
