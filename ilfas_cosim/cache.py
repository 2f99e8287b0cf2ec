"""The per-user cache of built kernels and extracted FMUs, private and checked.

What lies here is loaded into the process (``dlopen`` of a compiled kernel, an FMU's
binary), so another user must not be able to plant or swap a file in it:

- the folder is ``$XDG_CACHE_HOME/ilfas-cosim`` (``~/.cache/ilfas-cosim``), made with mode
  0700; ``$ILFAS_CACHE`` names another;
- before anything in it is used, the folder and every sub-folder on the way are checked to
  be owned by this user and writable by no one else (:func:`private_folder`), else one
  clear line says which and how to fix it;
- a compiled library is loaded only if its bytes hash to what was recorded when this user
  built it (:func:`record_digest`, :func:`check_digest`).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import ConfigError


def cache_dir() -> Path:
    """The cache's root (not yet made or checked: :func:`private_folder` does both)."""
    env = os.environ.get("ILFAS_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "ilfas-cosim"


def check_private(path: Path) -> None:
    """Raise unless ``path`` is a real folder owned by this user and writable by no one else."""
    st = path.lstat()
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"cache folder {path} is not a folder (a link or a file): remove it, "
                          "or set ILFAS_CACHE to a folder of your own")
    if st.st_uid != os.getuid():
        raise ConfigError(f"cache folder {path} belongs to user id {st.st_uid}, not to you "
                          f"({os.getuid()}): nothing in it is loaded; remove it, or set "
                          "ILFAS_CACHE to a folder of your own")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise ConfigError(f"cache folder {path} is writable by other users (mode "
                          f"{stat.S_IMODE(st.st_mode):o}): nothing in it is loaded; "
                          f"'chmod 700 {path}' or remove it")


def private_folder(*parts: str) -> Path:
    """``cache_dir() / parts``, made (mode 0700) where missing and checked to be this
    user's alone, from the cache's root down."""
    path = cache_dir()
    for name in ("", *parts):
        path = path / name if name else path
        try:
            path.mkdir(mode=0o700, parents=not name, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"cannot make the cache folder {path} ({e.strerror}): set "
                              "ILFAS_CACHE to a folder you can write") from None
        check_private(path)
    return path


@contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Serialise one build across processes (parallel tests, several nodes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _digest_file(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def file_hash(path: str | Path) -> str:
    """SHA-256 of a file, read in blocks (recordings and checkpoints can be large)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def record_digest(path: Path) -> None:
    """Note what ``path`` hashes to now, when this process has just built it."""
    _digest_file(path).write_text(file_hash(path) + "\n")


def check_digest(path: Path) -> bool:
    """Whether ``path`` is this user's, writable by no one else, and hashes to what was
    recorded when it was built (False: build it again)."""
    note = _digest_file(path)
    if not (path.is_file() and note.is_file()):
        return False
    for p in (path, note):
        st = p.lstat()
        if stat.S_ISLNK(st.st_mode) or st.st_uid != os.getuid() \
                or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
            raise ConfigError(f"cached file {p} is not yours alone (owner {st.st_uid}, mode "
                              f"{stat.S_IMODE(st.st_mode):o}): it is not loaded; remove it")
    return note.read_text().strip() == file_hash(path)
