"""The project's own C helpers, compiled on first use into the cache and loaded with ctypes.

Index: `compiled_library` (loaded with ctypes), `checked_library` (its signatures set, a struct checked), `compiled_extension` (a CPython extension module, for
calls made every step), `fast_module` (the step loop's own), `crash_marked` (a plant's FMU call outside the step
loop, or a controller's reset, named if it crashes), `fmi_headers` (fmpy's FMI headers, which it includes).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import sysconfig
import tempfile
from pathlib import Path

from .errors import CosimError, FMUError


def c_compiler() -> str:
    """The C compiler Python was built with ($CC first), else ``cc``."""
    cc = (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()[0]
    return cc if shutil.which(cc) else "cc"


def _compiled(name: str, source: Path, *, flags: tuple[str, ...], headers: tuple[Path, ...]) -> Path:
    """`source` compiled (``-O2 -shared -fPIC``) into ``<cache>/<name>/<name>-<hash>.so``: its path.

    The hash covers the source, the compiler, `flags` and the `headers` it includes
    (name and content), so an edited source or header is compiled again; the cache
    entry is made under a file lock (`cosim.build.locked_cache_entry`): two processes
    never compile it twice.
    """
    from .build import cache_entry_intact, locked_cache_entry, seal_cache_entry

    cc = c_compiler()
    h = hashlib.sha256(source.read_bytes() + cc.encode() + "\0".join(flags).encode())
    for header in headers:
        h.update(header.name.encode() + b"\0" + header.read_bytes())
    key = h.hexdigest()[:16]
    with locked_cache_entry(name, f"{name}-{key}") as root:
        lib_path = root / f"{name}-{key}.so"
        seal = root / f"{name}-{key}.sealed"
        if not cache_entry_intact(seal):
            fd, tmp = tempfile.mkstemp(dir=root, suffix=".so")
            os.close(fd)
            proc = subprocess.run([cc, "-O2", "-shared", "-fPIC", *flags, "-o", tmp, str(source), "-lm"],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                os.unlink(tmp)
                raise CosimError(f"compiling {source.name} failed:\n{proc.stderr[-2000:]}", where=str(source),
                                 fix="install a C compiler (gcc), as for building FMUs")
            seal.unlink(missing_ok=True)
            os.replace(tmp, lib_path)
            seal_cache_entry(seal, [lib_path])
    return lib_path


def compiled_library(name: str, source: Path, *, flags: tuple[str, ...] = (),
                     headers: tuple[Path, ...] = ()) -> ctypes.CDLL:
    """`source` compiled into the cache (`_compiled`) and loaded with ctypes."""
    return ctypes.CDLL(str(_compiled(name, source, flags=flags, headers=headers)))


def compiled_extension(name: str, source: Path, *, flags: tuple[str, ...] = (), headers: tuple[Path, ...] = ()):
    """`source`, a CPython extension module whose init function is ``PyInit_<name>``, compiled into
    the cache (`_compiled`, against Python's own C headers) and imported.

    For a C function called every step: a METH_FASTCALL function costs about 0.1 us a
    call, where a ctypes call costs 1-2 us of argument conversion and GIL hand-off. The
    module's ``__file__`` is a plain shared library too: ctypes can load it to reach its
    other C functions.
    """
    import importlib.machinery
    import importlib.util

    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise CosimError(f"Python's C headers are not in {include}: cosim compiles {source.name} against them",
                         fix="install them (Debian: apt install python3-dev)")
    path = _compiled(name, source, flags=("-I", include, *flags), headers=headers)
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(name, str(path), loader=loader))
    loader.exec_module(module)
    return module


@functools.cache
def checked_library(name: str, source: Path, signatures: tuple, *, layout: tuple | None = None) -> ctypes.CDLL:
    """`compiled_library` with each function's ctypes signature set and, with `layout`, its context
    struct's size checked against the ctypes mirror (a controller's C step: a mismatch is a bug here,
    so RuntimeError); loaded once per process.

    Parameters
    ----------
    signatures : tuple of (function name, tuple of argtypes, restype)
    layout : (name of a ``long f(void)`` returning ``sizeof`` the C struct, ctypes.Structure subclass)
    """
    lib = compiled_library(name, source)
    if layout is not None:
        size_of, struct = layout
        getattr(lib, size_of).restype = ctypes.c_long
        if getattr(lib, size_of)() != ctypes.sizeof(struct):
            raise RuntimeError(f"{source.name}'s context is {getattr(lib, size_of)()} bytes, {struct.__name__} "
                               f"{ctypes.sizeof(struct)}: the two layouts differ")
    for function, argtypes, restype in signatures:
        fn = getattr(lib, function)
        fn.argtypes, fn.restype = list(argtypes), restype
    return lib


_FAST_SOURCE = Path(__file__).with_name("_fast.c")


def fmi_headers() -> Path:
    """The folder of the FMI 2.0 and 3.0 headers fmpy ships (fmi3FunctionTypes.h and friends)."""
    from fmpy import build as fmpy_build

    folder = Path(fmpy_build.__file__).parent / "c-code"
    if not (folder / "fmi3FunctionTypes.h").is_file() or not (folder / "fmi2FunctionTypes.h").is_file():
        raise FMUError(f"fmpy's FMI headers are not in {folder}",
                       fix="reinstall fmpy (pip install --force-reinstall fmpy)")
    return folder


_fast = None


def fast_module():
    """cosim/_fast.c (`compiled_extension`): the step loop's per-step C calls, the plant step and
    divergence check of cosim/_stepper.c, the constant-delay links of cosim/_links.c and each
    controller's call (inputs gathered, step called, outputs stored into Y).

    ``fast_module().__file__`` is loaded with ctypes too, by cosim/stepper.py and
    cosim/links.py, to set their structs up.
    """
    global _fast
    if _fast is None:
        fmi, here = fmi_headers(), _FAST_SOURCE.parent
        _fast = compiled_extension("_fast", _FAST_SOURCE, flags=("-I", str(fmi), "-I", str(here)),
                                   headers=(here / "_stepper.c", here / "_crash.c", here / "_links.c", *sorted(fmi.glob("fmi[23]*.h"))))
    return _fast


_crash_mark = None


@contextlib.contextmanager
def crash_marked(name: str, call: str, *, controller: bool = False):
    """Within the block, a fatal signal (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT) is reported as
    plant `name`'s crash in its FMU, in `call` ("instantiate", "terminate"), or with `controller`
    as controller `name`'s, in `call` ("reset"), before the process ends by it (cosim/_crash.c's
    cosim_crash_mark: the step loop marks its own calls in C)."""
    global _crash_mark
    if _crash_mark is None:
        mark = ctypes.CDLL(fast_module().__file__).cosim_crash_mark
        mark.argtypes, mark.restype = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_int], None
        _crash_mark = mark
    _crash_mark(name.encode(errors="replace"), call.encode(errors="replace"), int(controller))
    try:
        yield
    finally:
        _crash_mark(None, None, 0)
