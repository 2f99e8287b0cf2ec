"""Small C kernels of the hot paths, compiled on first use like the FMUs.

A kernel is one self-contained C file next to the Python module that calls it. The shared
library is cached under :func:`~ilfas_cosim.paths.cache_dir` by a hash of the source, so an
edit recompiles and concurrent processes build it once (file lock).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
from functools import cache
from pathlib import Path

from .errors import BuildError
from .fmi.build import _lock, find_compiler
from .paths import cache_dir


@cache
def load_kernel(source: Path) -> ctypes.CDLL:
    """The compiled ``source`` (a C99 file), building it if needed."""
    digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
    root = cache_dir() / "lib"
    lib = root / f"{source.stem}-{digest}.so"
    if not lib.is_file():
        with _lock(root / f"{source.stem}.lock"):
            if not lib.is_file():
                tmp = lib.with_suffix(".tmp")
                proc = subprocess.run([find_compiler(), "-O2", "-std=c99", "-fPIC", "-shared",
                                       str(source), "-lm", "-o", str(tmp)],
                                      capture_output=True, text=True)
                if proc.returncode != 0:
                    last = (proc.stderr.strip().splitlines() or ["(no compiler output)"])[-1]
                    raise BuildError(f"compiling {source} failed: {last}")
                os.replace(tmp, lib)
    return ctypes.CDLL(str(lib))
