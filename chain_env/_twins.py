"""The kernels run by Python: every numba kernel's own source, interpreted, bit for bit the same.

:func:`interpreted` gives the pure-Python twin of a numba dispatcher: its ``py_func``'s code
with globals in which every other dispatcher is replaced by its twin, so that a call between
kernels goes to the Python body as well (the graph is followed through the module globals
the kernels name, lazily and once). There is no second source: a twin is the kernel's own
function object, rebound. What numba gives a kernel that Python does not:

* an ``@intrinsic`` (LLVM code) has a Python twin registered next to it
  (:func:`register_twin`; :mod:`chain_env._libm`'s bit casts and ``next_double``);
* ``math``'s functions raise where numba's return ``inf`` or ``nan``, and CPython's ``hypot``
  is its own algorithm, not the C library's that numba calls: the twins see :data:`_MATH`,
  ``math`` with ``sin``, ``cos`` and ``hypot`` from the C library (as numba calls them) and
  a ``sqrt`` that returns ``nan`` below zero;
* numba's error model ``"numpy"`` gives ``inf``/``nan`` without a word: the entry points run
  under ``np.errstate(all="ignore")``, and their float arguments are ``np.float64`` so that a
  division by zero is NumPy's, not Python's ``ZeroDivisionError``;
* numba boxes its results as Python ``int``/``float``/``bool``: so do the entry points.

Every float operation is an IEEE float64 operation in the same order either way (numba
compiles without fast-math: no fused multiply-add, no reassociation), so a twin's results
equal the compiled kernel's bit for bit; ``tests/chain_env/test_interpreted.py`` checks it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math
import threading
import types
from collections.abc import Callable
from typing import Any

import numpy as np
from numba.core.dispatcher import Dispatcher

__all__ = ["entry", "interpreted", "reachable", "register_twin"]


def _c_library() -> ctypes.CDLL:
    """The C library's math functions as the process has them (numba's resolve the same)."""
    try:
        process = ctypes.CDLL(None)  # Python links libm: no search (find_library runs ldconfig)
        process.hypot  # noqa: B018 - raises AttributeError where it is not in the process
    except (OSError, AttributeError, TypeError):
        return ctypes.CDLL(ctypes.util.find_library("m"))
    return process


_LIBM = _c_library()
_C_SIN = _LIBM.sin
_C_COS = _LIBM.cos
_C_HYPOT = _LIBM.hypot
for _function in (_C_SIN, _C_COS, _C_HYPOT):
    _function.restype = ctypes.c_double
_C_SIN.argtypes = _C_COS.argtypes = [ctypes.c_double]
_C_HYPOT.argtypes = [ctypes.c_double, ctypes.c_double]


def _hypot(x: float, y: float) -> float:
    # numba's math.hypot: inf if either is, else the C library's hypot.
    if math.isinf(x) or math.isinf(y):
        return math.inf
    return _C_HYPOT(x, y)


def _sqrt(x: float) -> float:
    return math.nan if x < 0.0 else math.sqrt(x)


_MATH = types.SimpleNamespace(**{k: v for k, v in vars(math).items() if not k.startswith("__")})
_MATH.sin = _C_SIN
_MATH.cos = _C_COS
_MATH.hypot = _hypot
_MATH.sqrt = _sqrt

_TWINS: dict[int, Callable[..., Any]] = {}  # id of an intrinsic -> its Python twin
_FUNCTIONS: dict[int, types.FunctionType] = {}  # id of a dispatcher -> its twin
_GLOBALS: dict[str, dict[str, Any]] = {}  # module name -> the twins' globals
_LOCK = threading.RLock()


def register_twin(intrinsic: object, twin: Callable[..., Any]) -> None:
    """Make ``twin`` (plain Python, the same bits) stand for ``intrinsic`` in every twin."""
    _TWINS[id(intrinsic)] = twin


def _globals_of(module: dict[str, Any]) -> dict[str, Any]:
    """The globals of module ``module``'s twins: the module's, kernels and ``math`` replaced."""
    name = module["__name__"]
    shadow = _GLOBALS.get(name)
    if shadow is None:
        shadow = _GLOBALS[name] = dict(module)  # registered first: kernels call each other
        for key, value in module.items():
            if isinstance(value, Dispatcher):
                shadow[key] = _twin(value)
            elif value is math:
                shadow[key] = _MATH
            elif id(value) in _TWINS:
                shadow[key] = _TWINS[id(value)]
    return shadow


def _twin(dispatcher: Dispatcher) -> types.FunctionType:
    found = _FUNCTIONS.get(id(dispatcher))
    if found is None:
        py_func = dispatcher.py_func
        shadow = _globals_of(py_func.__globals__)
        found = _FUNCTIONS.get(id(dispatcher))  # the module's globals may have made it
        if found is None:
            found = types.FunctionType(
                py_func.__code__, shadow, py_func.__name__, py_func.__defaults__
            )
            found.__qualname__ = py_func.__qualname__
            found.__doc__ = py_func.__doc__
            _FUNCTIONS[id(dispatcher)] = found
    return found


def reachable(dispatchers: list[Dispatcher]) -> list[Dispatcher]:
    """``dispatchers`` and every dispatcher in the globals of their modules, transitively."""
    seen: dict[int, Dispatcher] = {}
    stack = list(dispatchers)
    while stack:
        dispatcher = stack.pop()
        if id(dispatcher) not in seen:
            seen[id(dispatcher)] = dispatcher
            module = dispatcher.py_func.__globals__
            stack += [value for value in module.values() if isinstance(value, Dispatcher)]
    return list(seen.values())


def interpreted(dispatcher: Dispatcher) -> types.FunctionType:
    """The pure-Python twin of ``dispatcher`` (its callees' twins behind it); never compiles."""
    with _LOCK:
        return _twin(dispatcher)


def _box(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def entry(dispatcher: Dispatcher) -> Callable[..., Any]:
    """``dispatcher``'s twin as a call from Python: arguments and results as numba's.

    Python floats become ``np.float64`` (numba unboxes them as float64: a division by zero
    gives ``inf``), ints ``np.int64``; NumPy scalars in the results become Python's, as numba
    boxes them; the body runs with NumPy's floating-point warnings off (numba's error model).
    The twin is built at the first call, when every module it reads has finished importing.
    """
    twin: list[types.FunctionType] = []

    @functools.wraps(dispatcher.py_func)
    def call(*args: Any) -> Any:
        if not twin:
            twin.append(interpreted(dispatcher))
        args = tuple(
            np.float64(a) if type(a) is float else (np.int64(a) if type(a) is int else a)
            for a in args
        )
        with np.errstate(all="ignore"):
            result = twin[0](*args)
        if type(result) is tuple:
            return tuple(_box(v) for v in result)
        return _box(result)

    return call
