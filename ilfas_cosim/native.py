"""Small C kernels of the hot paths, compiled on first use like the FMUs.

A kernel is one self-contained C file next to the Python module that calls it. The shared
library is cached in the private cache (:mod:`ilfas_cosim.cache`) by a hash of the source, so
an edit recompiles and concurrent processes build it once (file lock); it is loaded only if
its bytes hash to what was recorded when it was built.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from functools import cache
from pathlib import Path

from .cache import check_digest, file_hash, file_lock, private_folder, record_digest
from .errors import BuildError


def find_compiler() -> str:
    """The C compiler that builds the kernels and the FMUs: $CC, else cc, gcc or clang."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return cand
    raise BuildError("no C compiler found (looked for $CC, cc, gcc, clang): install one, "
                     "e.g. `apt-get install gcc` or `xcode-select --install`")


@cache
def load_kernel(source: Path) -> ctypes.CDLL:
    """The compiled ``source`` (a C99 file), building it if needed."""
    digest = file_hash(source)[:16]
    root = private_folder("lib")
    lib = root / f"{source.stem}-{digest}.so"
    if not check_digest(lib):
        with file_lock(root / f"{source.stem}.lock"):
            if not check_digest(lib):
                tmp = lib.with_suffix(".tmp")
                proc = subprocess.run([find_compiler(), "-O2", "-std=c99", "-fPIC", "-shared",
                                       str(source), "-lm", "-o", str(tmp)],
                                      capture_output=True, text=True)
                if proc.returncode != 0:
                    last = (proc.stderr.strip().splitlines() or ["(no compiler output)"])[-1]
                    raise BuildError(f"compiling {source} failed: {last}")
                os.replace(tmp, lib)
                record_digest(lib)
    return ctypes.CDLL(str(lib))
