"""The compiled functions of firmware_py and fcsim: built ahead of time where that build is present, numba's JIT
otherwise, with the same results to the bit either way (tests/test_aot.py).

Every compiled function is written once, in Python, under `@njit(cache=True)`. The few that Python code calls (the
flight's per-tick entry points; compiled code calls all the others) also declare the argument types their callers
pass, `@njit(cache=True, aot="f8[::1], f8[:, ::1], i8")`: numba's signature syntax, restricted to float64, int64 and
bool scalars (f8, i8, b1) and C-contiguous arrays of them (f8[::1], f8[:, ::1], f8[:, :, ::1]). fcsim.aot
compiles those, with everything they call, into one extension module (AOT_MODULE, which `make` builds beside the
interpreter's packages). A process that finds it, built from the very sources it imports, runs it and never imports
numba: importing numba, its lowering registries and loading its cached code cost 0.4-0.6 s of every command's and
SITL process's start (docs/environment.md), and a call into the built module costs less than a call through numba's
dispatcher. Without the build (none made, sources changed since: said once on stderr, or FCSIM_AOT=0) every
function is numba's, as before.

The built functions trust their callers: they take the declared types and check nothing (an array of another layout
or type is read as if it had the declared one). FCSIM_AOT=check puts a check of every call's arguments in front of
them, which tests/test_aot.py runs over flights of every kind. A function without a built form that Python calls
anyway (a test, a user's script) switches the process to numba at that call (use_numba): numba needs its own
dispatchers in the modules' globals to compile it.

Importing this module also loads SciPy's BLAS alone (import_blas_alone: compiled `@` and np.dot call it, and numba
checks for it by importing scipy.linalg.cython_blas, which would import the whole scipy.linalg package first, 0.3 s),
and numba, when it is imported, loads cached functions without refreshing its typing registries
(defer_typing_refresh).
"""

from __future__ import annotations

import enum
import functools
import hashlib
import importlib
import importlib.util
import json
import os
import re
import sys
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["njit", "Mode", "ArgType", "parse_arguments", "registry", "mode", "use_numba", "switched_by",
           "import_blas_alone", "defer_typing_refresh", "AOT_MODULE", "MODE_ENV", "ROOT", "source_digests"]

AOT_MODULE = "firmware_py_aot"
MODE_ENV = "FCSIM_AOT"  # "0": numba only; "check": the built functions behind an argument check; unset: the build
ROOT = Path(__file__).resolve().parent.parent  # holds firmware_py/ and fcsim/; manifests name sources relative to it
BLAS_MODULE = "scipy.linalg.cython_blas"



class Mode(enum.Enum):
    """What a process's compiled functions are."""

    AOT = "aot"  # the built module's
    CHECK = "check"  # the built module's, behind a check of every call's arguments (FCSIM_AOT=check)
    JIT = "jit"  # numba's (no build, a stale one, FCSIM_AOT=0, or after use_numba)


_DTYPES = {"f8": "float64", "i8": "int64", "b1": "bool"}
_ARGUMENT = re.compile(r"\s*(f8|i8|b1)\s*(\[[^\]]*\])?\s*(,|$)")
_DIMENSIONS = re.compile(r"\[(?:\s*:\s*,)*\s*::1\s*\]")


@dataclass(frozen=True)
class ArgType:
    """One declared argument: a scalar (ndim 0) or a C-contiguous array of `ndim` dimensions, of numpy dtype
    `dtype` (float64, int64 or bool)."""

    dtype: str
    ndim: int

    def accepts(self, value: Any) -> bool:
        """Whether `value` is what the built function reads this argument as (numbers: a float for f8 may be an int,
        as numba would convert it; no bool for a number)."""
        import numpy as np

        if self.ndim == 0:
            if isinstance(value, (bool, np.bool_)):
                return self.dtype == "bool"
            if self.dtype == "float64":
                return isinstance(value, (float, int, np.floating, np.integer))
            return self.dtype == "int64" and isinstance(value, (int, np.integer))
        return (isinstance(value, np.ndarray) and value.dtype == np.dtype(self.dtype) and value.ndim == self.ndim
                and value.flags.c_contiguous)

    def __str__(self) -> str:
        if self.ndim == 0:
            return self.dtype
        return f"{self.dtype} array, {self.ndim}-d, C-contiguous"


def parse_arguments(text: str) -> tuple[ArgType, ...]:
    """The argument types of an `aot=` declaration; ValueError naming the first part it cannot read."""
    found: list[ArgType] = []
    position = 0
    while position < len(text):
        match = _ARGUMENT.match(text, position)
        if match is None or match.end() == position:
            raise ValueError(f"aot={text!r}: cannot read {text[position:].strip()!r} (f8, i8, b1 or f8[::1], "
                             "f8[:, ::1], ...)")
        code, brackets, _ = match.groups()
        if brackets is None:
            ndim = 0
        elif _DIMENSIONS.fullmatch(brackets):
            ndim = brackets.count(",") + 1
        else:
            raise ValueError(f"aot={text!r}: {brackets!r} is not a C-contiguous array ([::1], [:, ::1], ...)")
        found.append(ArgType(_DTYPES[code], ndim))
        position = match.end()
    if not found:
        raise ValueError("aot='': no argument types")
    return tuple(found)


@dataclass(eq=False)
class CompiledFunction:
    """A function under @njit: its Python source, the declared argument types of its Python callers (None: only
    compiled code calls it), what the decorator bound in its module, and numba's dispatcher once made."""

    py_func: Callable[..., Any]
    cache: bool
    aot: str | None
    arguments: tuple[ArgType, ...] | None
    bound: Any = None
    dispatcher: Any = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return f"{self.py_func.__module__}.{self.py_func.__qualname__}"

    @property
    def export_name(self) -> str:
        """Its name in the built module (a C identifier)."""
        return self.name.replace(".", "__")


_REGISTRY: list[CompiledFunction] = []
_UNRESOLVED = object()
_built: Any = _UNRESOLVED  # the built module, None without one: resolved at the first decoration
_switched_by: str | None = None


def registry() -> tuple[CompiledFunction, ...]:
    """Every function decorated so far in this process (the modules imported)."""
    return tuple(_REGISTRY)


def mode() -> Mode:
    """What this process's compiled functions are (after use_numba: JIT for the functions numba compiles then; the
    built ones already bound elsewhere stay built)."""
    if _switched_by is not None or _built_module() is None:
        return Mode.JIT
    return Mode.CHECK if os.environ.get(MODE_ENV) == Mode.CHECK.value else Mode.AOT


def switched_by() -> str | None:
    """The function whose call from Python switched the process to numba (use_numba), if one did."""
    return _switched_by


def source_digests(paths: list[str]) -> dict[str, str]:
    """SHA-256 of each source file (paths relative to ROOT; '' for a missing one)."""
    digests = {}
    for rel in paths:
        try:
            digests[rel] = hashlib.sha256((ROOT / rel).read_bytes()).hexdigest()
        except OSError:
            digests[rel] = ""
    return digests


def _stale_reason(manifest_path: Path) -> str | None:
    try:
        manifest = json.loads(manifest_path.read_text())
        sources = dict(manifest["sources"])
    except (OSError, ValueError, KeyError, TypeError):
        return f"{manifest_path} is missing or unreadable"
    for rel, digest in source_digests(sorted(sources)).items():
        if digest != sources[rel]:
            return f"{rel} changed since the ahead-of-time build"
    return None


def _built_module() -> Any:
    global _built
    if _built is _UNRESOLVED:
        _built = None
        if os.environ.get(MODE_ENV, "") != "0":
            spec = importlib.util.find_spec(AOT_MODULE)
            if spec is not None and spec.origin:
                reason = _stale_reason(Path(spec.origin).with_name(AOT_MODULE + ".json"))
                if reason is None:
                    try:
                        _built = importlib.import_module(AOT_MODULE)
                    except ImportError as exc:  # built for another interpreter or numpy, damaged
                        reason = f"{spec.origin} does not load ({exc})"
                if reason is not None:
                    print(f"fcsim: {reason}: numba compiles instead (make rebuilds it: python -m fcsim.aot)",
                          file=sys.stderr)
    return _built


def njit(py_func: Callable[..., Any] | None = None, *, cache: bool = False, aot: str | None = None) -> Any:
    """numba.njit(cache=cache) (also as a bare @njit), or the function's ahead-of-time build when `aot` declares the
    argument types of its Python callers and the built module is present (see the module's docstring)."""
    arguments = parse_arguments(aot) if aot is not None else None

    def decorate(function: Callable[..., Any]) -> Any:
        entry = CompiledFunction(function, cache, aot, arguments)
        _REGISTRY.append(entry)
        entry.bound = _bind(entry)
        return entry.bound

    return decorate if py_func is None else decorate(py_func)


def _bind(entry: CompiledFunction) -> Any:
    built = _built_module()
    if built is None or _switched_by is not None:
        return _dispatcher(entry)
    compiled = getattr(built, entry.export_name, None) if entry.arguments is not None else None
    if compiled is None:
        return _StandIn(entry)
    if os.environ.get(MODE_ENV) == Mode.CHECK.value:
        return _checked(entry, compiled)
    return compiled


def _checked(entry: CompiledFunction, compiled: Callable[..., Any]) -> Callable[..., Any]:
    arguments = entry.arguments or ()

    @functools.wraps(entry.py_func)
    def call(*args: Any) -> Any:
        if len(args) != len(arguments):
            raise TypeError(f"{entry.name}: called with {len(args)} arguments, built for {len(arguments)}")
        for i, (value, expected) in enumerate(zip(args, arguments, strict=True)):
            if not expected.accepts(value):
                got = (f"{value.dtype} array, {value.ndim}-d{', C-contiguous' if value.flags.c_contiguous else ''}"
                       if hasattr(value, "flags") else type(value).__name__)
                raise TypeError(f"{entry.name}: argument {i + 1} is {got}, built for {expected}")
        return compiled(*args)

    return call


class _StandIn:
    """In a process running the built module, a compiled function without a built form: compiled code calls it
    (inside the build); a call from Python switches the process to numba first (use_numba)."""

    def __init__(self, entry: CompiledFunction) -> None:
        self._entry = entry
        functools.update_wrapper(self, entry.py_func)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        use_numba(self._entry.name)
        return _dispatcher(self._entry)(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        use_numba(self._entry.name)
        return getattr(_dispatcher(self._entry), name)


def use_numba(reason: str) -> None:
    """Give every compiled function its numba dispatcher and bind it wherever a module of firmware_py or fcsim holds
    the built function or its stand-in, so that numba can compile what calls them; functions decorated afterwards
    are numba's. Objects that took a built function earlier keep it (same results)."""
    global _switched_by
    if _switched_by is not None:
        return
    _switched_by = reason
    print(f"fcsim: {reason} has no ahead-of-time build and was called from Python: numba compiles from here on",
          file=sys.stderr)
    replacement = {id(entry.bound): _dispatcher(entry) for entry in _REGISTRY}
    for name, module in list(sys.modules.items()):
        if module is None or name.partition(".")[0] not in ("firmware_py", "fcsim"):
            continue
        for attribute, value in list(vars(module).items()):
            dispatcher = replacement.get(id(value))
            if dispatcher is not None:
                setattr(module, attribute, dispatcher)
    for entry in _REGISTRY:
        entry.bound = entry.dispatcher


def _dispatcher(entry: CompiledFunction) -> Any:
    if entry.dispatcher is None:
        entry.dispatcher = _numba().njit(cache=entry.cache)(entry.py_func)
    return entry.dispatcher


@functools.cache
def _numba() -> types.ModuleType:
    import numba

    defer_typing_refresh()
    return numba


def import_blas_alone() -> None:
    """Import BLAS_MODULE without its package's __init__; nothing to do once either is imported (numba's own
    import of the module then costs nothing more), or without SciPy (numba says so itself at the first `@`)."""
    package_name = BLAS_MODULE.rpartition(".")[0]
    if BLAS_MODULE in sys.modules or package_name in sys.modules:
        return
    try:
        spec = importlib.util.find_spec(package_name)  # imports scipy itself (cheap), not scipy.linalg
    except ModuleNotFoundError:
        return
    if spec is None or spec.submodule_search_locations is None:
        return
    placeholder = types.ModuleType(package_name)
    placeholder.__path__ = list(spec.submodule_search_locations)
    sys.modules[package_name] = placeholder
    try:
        importlib.import_module(BLAS_MODULE)
    except ImportError:
        pass  # numba's own import reports it
    finally:
        del sys.modules[package_name]  # `import scipy.linalg` then runs the package's __init__ as ever


import_blas_alone()


def defer_typing_refresh() -> bool:
    """Let numba's cache loads (numba.core.caching.Cache.load_overload) refresh only the target context: its
    additional registries and the builtin lowering registry, as BaseContext.refresh does before it refreshes the
    typing context, which is left to the next compile (numba.core.compiler.CompilerBase refreshes both contexts
    before it types anything). Returns whether it applied: to numba's internals as this module knows them (numba
    0.68's; tests/test_jit.py checks them), with any others numba is left as it is."""
    from numba.core import caching, imputils

    cache = caching.Cache
    if getattr(cache.load_overload, "_fcsim_deferred", False):
        return True
    if not all(hasattr(cache, name) for name in ("_load_overload", "_guard_against_spurious_io_errors")):
        return False
    if not hasattr(imputils, "builtin_registry"):
        return False

    def load_overload(self, sig, target_context):  # numba's own, less the typing context's refresh
        target_context.load_additional_registries()
        target_context.install_registry(imputils.builtin_registry)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    load_overload._fcsim_deferred = True
    cache.load_overload = load_overload
    return True
