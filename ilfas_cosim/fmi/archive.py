"""What an FMU archive may hold before it is unpacked: relative members that stay inside.

An FMU is a zip; a member named ``/etc/x``, ``../../x`` or ``binaries\\..\\x`` would write
outside the folder it is unpacked into (zip-slip), and a backslash is no separator in a zip
(APPNOTE 4.4.17) though some tools write one. Such archives are refused, by the loader and
by ``fmus validate`` alike.
"""

from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath


def member_problems(path: Path) -> list[str]:
    """One line per member of the zip at ``path`` that is absolute, climbs out of the
    archive, or uses backslashes; [] for a clean archive."""
    problems = []
    with zipfile.ZipFile(path) as z:
        for name in z.namelist():
            p = PurePosixPath(name)
            if "\\" in name:
                problems.append(f"archive member '{name}' uses backslashes; a zip's separator "
                                "is '/': repack the FMU")
            elif p.is_absolute() or (len(name) > 1 and name[1] == ":"):
                problems.append(f"archive member '{name}' is an absolute path; an FMU's "
                                "members are relative: repack the FMU")
            elif ".." in p.parts:
                problems.append(f"archive member '{name}' climbs out of the archive ('..'): "
                                "repack the FMU")
    return problems
