"""Source FMUs: cached builds, rebuild on change, concurrent builds, standalone .fmu (issue 2, item 2)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import zipfile

import pytest

import cosim.build as build
from cosim.cli import main


@pytest.fixture
def private_cache(private_mass1d, tmp_path, monkeypatch):
    """An empty cache and a private copy of the FMU sources (`private_mass1d`), so edits touch nothing shared."""
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))
    return private_mass1d


def test_built_fmu_passes_fmpy_validation():
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(build.build_fmu("mass1d").fmu_path)) == []


def test_cache_hit_does_not_rebuild_and_a_change_does(private_cache):
    first = build.build_fmu("mass1d")
    mtime = first.fmu_path.stat().st_mtime_ns
    again = build.build_fmu("mass1d")
    assert again.fmu_path == first.fmu_path and again.fmu_path.stat().st_mtime_ns == mtime
    # a source change gives a new key and a new binary
    model = private_cache / "mass1d" / "sources" / "model.c"
    model.write_text(model.read_text() + "\n/* changed */\n")
    changed = build.build_fmu("mass1d")
    assert changed.key != first.key and changed.fmu_path.is_file()
    # so does a change of the shared glue
    glue = private_cache / "common" / "cosim_fmi2.c"
    glue.write_text(glue.read_text() + "\n/* changed */\n")
    assert build.build_fmu("mass1d").key not in (first.key, changed.key)


@pytest.mark.parametrize("damage", ["cut", "changed", "unsealed"])
def test_a_cached_binary_cut_short_or_changed_is_built_again_not_loaded(private_cache, damage):
    # loading a shared library cut short kills the process (SIGBUS): each cache entry is sealed with
    # its files' sizes and SHA-256 and checked at every use; one that fails is made again
    first = build.build_fmu("mass1d")
    (so,) = first.unzipdir.glob("binaries/*/*.so")
    whole = so.read_bytes()
    if damage == "cut":
        so.write_bytes(whole[:1000])
    elif damage == "changed":
        so.write_bytes(whole[:-1] + bytes([whole[-1] ^ 1]))
    else:
        (first.fmu_path.parent / f"mass1d-{first.key}.sealed").unlink()
    again = build.build_fmu("mass1d")
    assert again.key == first.key and so.stat().st_size == len(whole)
    assert build.cache_entry_intact(again.fmu_path.parent / f"mass1d-{again.key}.sealed")
    proc = subprocess.run([sys.executable, "-c", "import sys, fmpy; fmpy.simulate_fmu(sys.argv[1], stop_time=0.01)",
                           str(again.unzipdir)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_a_cached_c_helper_cut_short_is_compiled_again(tmp_path, monkeypatch):
    from cosim import native

    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))
    source = tmp_path / "twice.c"
    source.write_text("double twice(double x) { return 2.0 * x; }\n")
    path = native._compiled("twice", source, flags=(), headers=())
    whole = path.read_bytes()
    path.write_bytes(whole[:500])
    assert native._compiled("twice", source, flags=(), headers=()) == path and path.stat().st_size == len(whole)
    code = ("import ctypes, sys; f = ctypes.CDLL(sys.argv[1]).twice; f.restype = ctypes.c_double; "
            "f.argtypes = [ctypes.c_double]; assert f(1.5) == 3.0")
    assert subprocess.run([sys.executable, "-c", code, str(path)]).returncode == 0


def test_a_relative_cache_path_is_taken_from_the_current_folder(private_cache, tmp_path, monkeypatch):
    # COSIM_CACHE=relative/cache failed in CMake ("building mass1d failed"): the cache is made absolute
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COSIM_CACHE", "relative/cache")
    assert build.cache_dir() == tmp_path / "relative" / "cache"
    built = build.build_fmu("mass1d")
    assert built.fmu_path.is_file() and built.fmu_path.is_relative_to(tmp_path / "relative" / "cache")


@pytest.mark.parametrize("where", ["a file", "below a file", "not UTF-8"])
def test_a_cache_that_cannot_be_kept_is_one_message_naming_the_variable(tmp_path, where):
    # a file, a path below a file or one that is not UTF-8 in $COSIM_CACHE were tracebacks (mkdir,
    # lxml); now one message for the run (not one per plant), exit 2
    import os

    file = tmp_path / "file"
    file.write_text("x")
    cache = {"a file": os.fsencode(file), "below a file": os.fsencode(file / "cache"),
             "not UTF-8": os.fsencode(tmp_path) + b"/\xff"}[where]
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(build._ROOT / "scenarios" / "teleop_1dof.yaml"),
                        "--no-record", "--no-progress"], env={**os.environb, b"COSIM_CACHE": cache},
                       capture_output=True, timeout=120)
    err = r.stderr.decode(errors="replace")
    assert r.returncode == 2 and "Traceback" not in err, err
    assert err.count("error:") == 1 and "cosim's cache cannot be kept" in err and "($COSIM_CACHE)" in err, err
    assert "fix: set COSIM_CACHE to a folder you can write" in err


def test_two_processes_building_at_once_both_succeed(private_cache, tmp_path):
    code = ("import cosim.build as b, sys; from pathlib import Path; "
            f"b.FMUS_DIR = Path({str(private_cache)!r}); b.COMMON_DIR = b.FMUS_DIR / 'common'; "
            "print(b.build_fmu('mass1d').fmu_path)")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120)[0].strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0] == outs[1]
    with zipfile.ZipFile(outs[0]) as zf:
        assert zf.testzip() is None
        names = zf.namelist()
    assert "modelDescription.xml" in names and any(n.startswith("binaries/linux64/") for n in names)
    assert not list((tmp_path / "cache" / "fmus").glob(".mass1d-*"))  # no staging folder left behind


def test_threads_checking_the_cache_folder_at_once_all_succeed(tmp_path, monkeypatch):
    # build_fmus builds in threads, and each checks that it can write the cache with a probe file.
    # The probe was named by the process id alone, so one thread removed another's and that one's
    # unlink failed: "cosim's cache cannot be kept in ...: No such file or directory" (seen in CI)
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))
    errors, start = [], threading.Barrier(8)

    def check():
        start.wait()
        for _ in range(300):
            try:
                build._cache_folder("fmus")
            except build.CacheError as exc:
                errors.append(exc)
                return

    threads = [threading.Thread(target=check) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors, errors[0].message()
    assert not list((tmp_path / "cache" / "fmus").iterdir())     # no probe left behind


def test_build_fmus_reconfigures_one_folder_and_goes_on_past_a_failure(private_cache, monkeypatch):
    # "double": mass1d with twice the acceleration, built first; then a request that fails (mass1d
    # takes no build options), then mass1d, in the worker's folder, which CMake reconfigures without
    # its compiler checks. Each binary is its own: x(1 s) = 0.5 m for double, mass1d's 0.25 m
    # (1 N on 2 kg, closed form), so nothing of the first build is reused in the second.
    from fmpy import simulate_fmu

    shutil.copytree(private_cache / "mass1d", private_cache / "double")
    model = private_cache / "double" / "sources" / "model.c"
    assert "/ m->r[VR_M];" in model.read_text()
    model.write_text(model.read_text().replace("/ m->r[VR_M];", "/ m->r[VR_M] * 2.0;", 1))
    configures = []
    run = subprocess.run

    def recorded(cmd, *args, **kw):
        proc = run(cmd, *args, **kw)
        if cmd[:2] == ["cmake", "-S"]:
            configures.append(proc.stdout)
        return proc

    monkeypatch.setattr(build.subprocess, "run", recorded)
    with pytest.raises(build.FMUError) as info:
        build.build_fmus([("double", None), ("mass1d", {"bogus": "1"}), ("mass1d", None)], jobs=1)
    assert "FMU 'mass1d' takes no build options" in info.value.what
    assert len(configures) == 2
    assert "compiler identification" in configures[0] and "compiler identification" not in configures[1]
    built = build.build_fmus([("mass1d", None), ("double", {})])      # both cached now
    assert [b.name for b in built] == ["mass1d", "double"] and len(configures) == 2
    for b, x in zip(built, (0.25, 0.5)):
        res = simulate_fmu(str(b.fmu_path), stop_time=1.0, output_interval=0.1, start_values={"F_ext": 1.0})
        assert res["x"][-1] == pytest.approx(x, rel=1e-12), b.name
    assert not list((private_cache.parent / "cache" / "fmus").glob(".*"))   # no build folder left behind


def test_the_key_is_the_content_so_equal_builds_share_one_binary(tmp_path):
    # the robot FMU's folder holds the PUMA 560's generated files: robot and robot {model: puma560}
    # are one build; a URDF's path is not in the key, only what it generates
    from test_robot import URDF

    def key(options):
        return build._cache_key("robot", build._resources_for("robot", options))

    assert key({}) == key({"model": "puma560"}) != key({"model": "d2m2"})
    paths = [tmp_path / d / "arm.urdf" for d in "ab"]
    for path in paths:
        path.parent.mkdir()
        path.write_text(URDF)
    assert key({"urdf": str(paths[0])}) == key({"urdf": str(paths[1])})
    assert key({"urdf": str(paths[0])}) != key({"urdf": str(paths[0]), "tool": "l3"})


def test_cosim_fmu_build_writes_a_standalone_fmu_other_tools_load(tmp_path, capsys):
    out = tmp_path / "mass1d.fmu"
    assert main(["fmu", "build", "mass1d", "--out", str(out)]) == 0
    assert "no problems" in capsys.readouterr().out
    from fmpy import simulate_fmu

    # fmpy, as an independent FMI 2.0 importer: 1 N on 2 kg for 1 s -> x = 0.25 m
    res = simulate_fmu(str(out), stop_time=1.0, output_interval=0.1, start_values={"F_ext": 1.0})
    assert res["x"][-1] == pytest.approx(0.25, rel=1e-12)
    assert res["F_b"][-1] == pytest.approx(0.0, abs=1e-12)  # eq. 9 with F = 0
    with zipfile.ZipFile(out) as zf:  # a source FMU too: its sources travel with it
        assert "sources/model.c" in zf.namelist() and "sources/cosim_fmi2.c" in zf.namelist()


def test_fmu_info_and_list(capsys):
    assert main(["fmu", "list"]) == 0
    assert "mass1d" in capsys.readouterr().out
    assert main(["fmu", "info", "mass1d"]) == 0
    out = capsys.readouterr().out
    for row in (["F_b", "output", "continuous", "Real", "N"], ["M", "parameter", "tunable", "Real", "kg", "2"],
                ["substeps", "parameter", "fixed", "Integer", "-", "1"]):
        assert any(all(c in line.split() for c in row) for line in out.splitlines()), row


def test_unknown_fmu_name_lists_the_valid_ones(capsys):
    assert main(["fmu", "info", "mass3d"]) == 2
    err = capsys.readouterr().err
    assert "no project FMU named 'mass3d'" in err and "mass1d" in err


def test_compile_error_is_reported(private_cache):
    model = private_cache / "mass1d" / "sources" / "model.c"
    model.write_text(model.read_text() + "\nthis is not C;\n")
    with pytest.raises(build.FMUError) as info:
        build.build_fmu("mass1d")
    assert "building mass1d failed" in info.value.what and "model.c" in info.value.what


def _zip(members) -> bytes:
    import io

    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members:
            zf.writestr(name, data)
    return out.getvalue()


def _claiming(data: bytes, size: int) -> bytes:
    """`data` with every central-directory entry claiming `size` bytes uncompressed (a zip bomb's headers)."""
    import struct

    out, at = bytearray(data), 0
    while (at := out.find(b"PK\x01\x02", at)) >= 0:
        struct.pack_into("<I", out, at + 24, size)
        at += 4
    return bytes(out)


def _flipped(data: bytes) -> bytes:
    out = bytearray(data)
    out[out.find(b"PK\x03\x04") + 40] ^= 0xFF        # inside the first member's deflated data
    return bytes(out)


@pytest.mark.parametrize("make, fragment", [
    (lambda: _zip([("../outside.txt", b"x")]), "its member '../outside.txt' would land outside the folder"),
    (lambda: _claiming(_zip([(f"m{i}", b"") for i in range(3)]), 0xFFFFFFF0), "would extract to 12 GiB (at most 4)"),
    (lambda: _flipped(_zip([("modelDescription.xml", b"<x/>" * 5000)])), "members read whole"),
    (lambda: b"PK\x03\x04 not really a zip", "it is not a zip archive"),
])
def test_an_fmu_archive_that_cannot_extract_safely_is_refused_before_the_run(tmp_path, capsys, make, fragment):
    (tmp_path / "bad.fmu").write_bytes(make())
    (tmp_path / "s.yaml").write_text("run: {stop_time: 0.01, step: 0.001}\nplants:\n  - {name: p, fmu: bad.fmu}\n")
    assert main(["run", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "t.mcap")]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "bad.fmu" in err and "Traceback" not in err, err
    assert not (tmp_path / "outside.txt").exists() and not (tmp_path / "t.mcap").exists()
