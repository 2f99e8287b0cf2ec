"""``tomllib`` on Python 3.11+, the ``tomli`` backport before; and :func:`read_toml`, the
one way the project reads its TOML files, so that any bad one is one clear line."""

import sys
from pathlib import Path

from .errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["read_toml", "text_of", "tomllib"]


def text_of(path: Path, what: str = "file") -> str:
    """A text file's contents, or one ConfigError line: missing, a folder, not UTF-8."""
    try:
        return path.read_text(encoding="utf-8")
    except IsADirectoryError:
        raise ConfigError(f"{what} {path} is a folder; give the file's path") from None
    except FileNotFoundError:
        raise ConfigError(f"{what} {path} does not exist") from None
    except PermissionError:
        raise ConfigError(f"{what} {path} cannot be read (permission denied)") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{what} {path} is not UTF-8 text (byte {e.start}); save it as "
                          "UTF-8") from None


def read_toml(path: Path, what: str = "file", text: str | None = None) -> dict:
    """``path`` (or its ``text``) parsed as TOML, or one ConfigError line naming it: also a
    syntax error (with the line) and nesting too deep to read."""
    source = text_of(path, what) if text is None else text
    try:
        return tomllib.loads(source)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: TOML syntax error: {e}; fix the line it names") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deep to read; flatten its arrays or "
                          "tables") from None
