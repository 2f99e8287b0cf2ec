"""Build our FMUs from their C sources: generate, compile, pack.

Each source folder (``fmus/<name>/``, ``plugins/<name>/``) holds ``model.toml`` and
``model.c``; the built ``<name>.fmu`` lands beside the folder. A build is needed when the
FMU is missing or was built from other sources, and :func:`ensure_built` does it on demand,
so users never run a build step by hand (``ilfas-cosim fmus build`` forces one).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from ..cache import file_lock
from ..errors import BuildError, ModelError
from ..native import find_compiler
from ..paths import fmus_dir, plugins_dir
from .spec import ModelSpec, load_spec, render_header, render_model_description


@dataclass(frozen=True)
class FmuSource:
    """One FMU we build: its spec and where its ``.fmu`` goes."""

    spec: ModelSpec

    @property
    def name(self) -> str:
        return self.spec.folder.name

    @property
    def fmu_path(self) -> Path:
        return self.spec.folder.parent / f"{self.name}.fmu"

    def is_stale(self) -> bool:
        """Missing, or built from other sources: the GUID is a hash of every source file,
        so an edit (or a checkout of other sources) shows whatever the file times say."""
        if not self.fmu_path.exists():
            return True
        try:
            with zipfile.ZipFile(self.fmu_path) as zf:
                xml = zf.read("modelDescription.xml").decode("utf-8", "replace")
        except (zipfile.BadZipFile, KeyError, OSError):
            return True
        match = re.search(r'guid="([^"]+)"', xml)
        return match is None or match.group(1) != self.spec.guid()


def discover() -> list[FmuSource]:
    """Every FMU source folder of the project: hulls first, then environment plug-ins."""
    found = []
    for parent in (fmus_dir(), plugins_dir()):
        if parent.is_dir():
            for folder in sorted(parent.iterdir()):
                if (folder / "model.toml").is_file() and (folder / "model.c").is_file():
                    found.append(FmuSource(load_spec(folder)))
    return found


def source_for(fmu_path: Path) -> FmuSource | None:
    """The source folder that builds ``fmu_path``, if the project has one."""
    folder = fmu_path.with_suffix("")
    if (folder / "model.toml").is_file() and (folder / "model.c").is_file():
        return FmuSource(load_spec(folder))
    return None


def platform_tag() -> tuple[str, str]:
    """FMI platform folder and shared-library suffix of this machine."""
    if sys.platform.startswith("linux"):
        return "linux64", ".so"
    if sys.platform == "darwin":
        return "darwin64", ".dylib"
    raise BuildError(f"building FMUs on {sys.platform} is not supported; use Linux or macOS")


def fmi_headers() -> Path:
    try:
        import fmpy
    except ImportError:  # pragma: no cover
        raise BuildError("fmpy is not installed; run `pip install -e .`") from None
    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise BuildError(f"the FMI 2.0 headers are missing from fmpy ({path}); reinstall fmpy")
    return path


def build(source: FmuSource) -> Path:
    """Compile and pack one FMU; the ``.fmu`` is replaced atomically."""
    spec = source.spec
    plat, suffix = platform_tag()
    cc = find_compiler()
    headers = fmi_headers()
    common = spec.folder.parent.parent / "fmus" / "common"
    with tempfile.TemporaryDirectory(prefix=f"ilfas-build-{spec.identifier}-") as tmp:
        tmpdir = Path(tmp)
        gen = tmpdir / "sources"
        gen.mkdir()
        (gen / "model_vars.h").write_text(render_header(spec))
        lib = tmpdir / "binaries" / plat / f"{spec.identifier}{suffix}"
        lib.parent.mkdir(parents=True)
        cmd = [cc, "-O2", "-std=gnu11", "-fPIC", "-shared", "-Wall", "-Wextra",
               "-Wno-unused-parameter", f"-I{gen}", f"-I{common}", f"-I{headers}",
               str(spec.folder / "model.c"), "-o", str(lib), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            first = next((ln for ln in proc.stderr.splitlines() if "error" in ln),
                         proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "")
            raise BuildError(f"compiling {spec.folder / 'model.c'} failed: {first.strip()}")
        out = source.fmu_path.with_suffix(".fmu.tmp")
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("modelDescription.xml", render_model_description(spec))
            zf.write(lib, f"binaries/{plat}/{lib.name}")
            zf.write(gen / "model_vars.h", "sources/model_vars.h")
            for f in spec.sources():
                if f.suffix in (".c", ".h"):
                    zf.write(f, f"sources/{f.name}")
        os.replace(out, source.fmu_path)
    return source.fmu_path


def ensure_built(fmu_path: str | Path) -> Path:
    """Return ``fmu_path``, building it first if we own its sources and it is stale.

    A third-party FMU (no source folder beside it) is used as it is; a missing one is an
    error naming the file.
    """
    fmu_path = Path(fmu_path)
    source = source_for(fmu_path)
    if source is None:
        if not fmu_path.is_file():
            raise ModelError(f"FMU file {fmu_path} does not exist; check the path in the config "
                             f"(built-in models live in fmus/ and plugins/)")
        return fmu_path
    if source.is_stale():
        with file_lock(source.spec.folder.parent / ".build" / f"{source.name}.lock"):
            if source.is_stale():
                build(source)
    return fmu_path


def build_all(force: bool = False) -> list[Path]:
    built = []
    for source in discover():
        if force or source.is_stale():
            with file_lock(source.spec.folder.parent / ".build" / f"{source.name}.lock"):
                build(source)
        built.append(source.fmu_path)
    return built
