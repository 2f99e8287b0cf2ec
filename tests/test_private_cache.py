"""The cache of built kernels and unpacked FMUs is private: a folder another user could
write into, a library swapped after it was built, or an FMU whose members would unpack
outside its folder are refused with one line (or rebuilt), and nothing is left behind."""

import os
import zipfile

import pytest

from ilfas_cosim import cache
from ilfas_cosim.cli import main
from ilfas_cosim.errors import ConfigError, ModelError
from ilfas_cosim.fmi.build import ensure_built
from ilfas_cosim.fmi.instance import ModelInstance
from ilfas_cosim.native import load_kernel
from ilfas_cosim.paths import fmus_dir, project_root

KERNEL = project_root() / "ilfas_cosim" / "cosim" / "geometry.c"
HULL = fmus_dir() / "hull_mmg.fmu"


@pytest.fixture
def private(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    monkeypatch.setenv("ILFAS_CACHE", str(root))
    return root


def test_the_cache_is_made_for_this_user_alone(private):
    folder = cache.private_folder("lib")
    assert folder == private / "lib"
    for p in (private, folder):
        assert p.stat().st_uid == os.getuid() and p.stat().st_mode & 0o077 == 0


def test_a_cache_folder_others_can_write_is_refused_before_anything_loads(private):
    load_kernel.__wrapped__(KERNEL)  # built and loaded: the folder is fine
    (private / "lib").chmod(0o777)
    with pytest.raises(ConfigError, match=r"lib is writable by other users.*chmod 700"):
        load_kernel.__wrapped__(KERNEL)
    (private / "lib").chmod(0o700)
    link = private / "unzipped"
    link.symlink_to(private / "lib")
    with pytest.raises(ConfigError, match="is not a folder"):
        cache.private_folder("unzipped")


def test_a_library_swapped_after_its_build_is_not_loaded_but_built_again(private):
    load_kernel.__wrapped__(KERNEL)
    (lib,) = (private / "lib").glob("geometry-*.so")
    built = lib.read_bytes()
    lib.write_bytes(b"planted")  # same name, other bytes: the recorded hash disagrees
    load_kernel.__wrapped__(KERNEL)
    assert lib.read_bytes() == built
    lib.chmod(0o777)
    with pytest.raises(ConfigError, match="is not yours alone"):
        load_kernel.__wrapped__(KERNEL)


@pytest.mark.parametrize("member, words", [
    ("/tmp/evil.txt", "is an absolute path"),
    ("../../evil.txt", "climbs out of the archive"),
    ("binaries\\evil.txt", "uses backslashes"),
])
def test_an_fmu_with_a_member_outside_its_folder_is_refused(private, tmp_path, capsys,
                                                            member, words):
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(ensure_built(HULL)) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item))
        dst.writestr(member, "x")
    with pytest.raises(ModelError, match=f"bad.fmu: archive member .* {words}"):
        ModelInstance(bad, "bad")
    assert not list((private / "unzipped").iterdir())  # no half-unpacked .extract-* left
    assert main(["fmus", "validate", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "bad.fmu: 1 problem(s)" in out and words in out
