"""Build the ahead-of-time module (firmware_py.jit.AOT_MODULE) of every compiled function whose Python callers'
argument types are declared (`@njit(aot=...)`), with everything they call: `python -m fcsim.aot` (make runs
it). It takes 30-60 s and a C compiler (numba.pycc; without one it says so and the processes use numba's JIT).

The module goes beside the interpreter's packages (the virtual environment's site-packages) with a manifest,
AOT_MODULE.json: the SHA-256 of every source file of firmware_py and fcsim that the compiled modules import, so a
process runs the build only with the sources it was made from (firmware_py.jit checks them at the first compiled
function), and the versions it was built with. Each function's return type is numba's inference for the declared
arguments (compiled first, which also fills numba's cache).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import re
import shutil
import sys
import sysconfig
import tempfile
import time
import warnings
from pathlib import Path

from firmware_py import jit

PACKAGES = ("firmware_py", "fcsim")


def compiled_module_names() -> list[str]:
    """Modules of PACKAGES that take njit from firmware_py.jit."""
    names = []
    for package in PACKAGES:
        for path in sorted((jit.ROOT / package).rglob("*.py")):
            if re.search(r"^from firmware_py\.jit import njit$", path.read_text(), re.MULTILINE):  # not this file
                names.append(".".join(path.relative_to(jit.ROOT).with_suffix("").parts))
    return names


def _project_sources() -> list[str]:
    sources = set()
    for name, module in list(sys.modules.items()):
        origin = getattr(module, "__file__", None)
        if name.partition(".")[0] in PACKAGES and origin:
            path = Path(origin).resolve()
            if path.is_relative_to(jit.ROOT) and path != Path(__file__).resolve():  # not the builder's own
                sources.add(path.relative_to(jit.ROOT).as_posix())
    return sorted(sources)


def build(output_dir: Path, *, verbose: bool = False) -> Path:
    """Compile the declared functions into output_dir/AOT_MODULE.<ext> with its manifest; returns the module's path.
    The files are written elsewhere first and moved in place, so a process never finds half a build."""
    if jit.registry():
        raise RuntimeError("build in a process of its own (compiled modules are imported already)")
    os.environ[jit.MODE_ENV] = "0"  # numba's dispatchers for every function: the build compiles them
    for name in compiled_module_names():
        importlib.import_module(name)
    import numba
    import numpy as np
    from numba.core import sigutils

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", numba.NumbaPendingDeprecationWarning)
        from numba.pycc import CC

    declared = [entry for entry in jit.registry() if entry.aot is not None]
    with tempfile.TemporaryDirectory(prefix="fcsim-aot-") as scratch:
        cc = CC(jit.AOT_MODULE)
        cc.output_dir = scratch
        cc.verbose = verbose
        for entry in declared:
            parameters = inspect.signature(entry.py_func).parameters
            if len(parameters) != len(entry.arguments or ()):
                raise ValueError(f"{entry.name}: aot= declares {len(entry.arguments or ())} arguments for "
                                 f"{len(parameters)} parameters")
            arguments, _ = sigutils.normalize_signature(f"({entry.aot},)")
            dispatcher = entry.dispatcher
            dispatcher.compile(arguments)
            cc.export(entry.export_name, dispatcher.overloads[tuple(arguments)].signature)(entry.py_func)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cc.compile()
        built = Path(scratch) / Path(cc.output_file).name
        sources = _project_sources()
        manifest = {
            "exports": [entry.name for entry in declared],
            "sources": jit.source_digests(sources),
            "numba": numba.__version__,
            "numpy": np.__version__,
            "python": sys.version.split()[0],
        }
        output_dir.mkdir(parents=True, exist_ok=True)
        target = output_dir / built.name
        manifest_path = output_dir / f"{jit.AOT_MODULE}.json"
        staged = output_dir / f".{built.name}.{os.getpid()}"
        shutil.copyfile(built, staged)
        manifest_path.unlink(missing_ok=True)  # no manifest: no process takes the module while it is replaced
        os.replace(staged, target)
        manifest_path.write_text(json.dumps(manifest, indent=1) + "\n")
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fcsim.aot", description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, default=Path(sysconfig.get_paths()["platlib"]),
                        help="where the module and its manifest go (default: %(default)s)")
    parser.add_argument("--verbose", action="store_true", help="show the C compiler's commands")
    args = parser.parse_args(argv)
    print(f"compiling fcsim's per-tick functions ahead of time into {args.output_dir} (30-60 s) ...",
          file=sys.stderr)
    start = time.monotonic()
    try:
        target = build(args.output_dir, verbose=args.verbose)
    except Exception as exc:  # no compiler, a numba without pycc: the processes keep numba's JIT
        reason = " ".join(str(exc).split())  # one line: numba's own messages span several
        print(f"ahead-of-time build failed ({type(exc).__name__}: {reason}); numba's JIT stays in use", file=sys.stderr)
        return 1
    print(f"built {target.name} in {time.monotonic() - start:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
