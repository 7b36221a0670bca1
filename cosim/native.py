"""The project's own C helpers, compiled on first use into the cache and loaded with ctypes.

Index: `compiled_library`.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sysconfig
import tempfile
from pathlib import Path

from .errors import CosimError


def c_compiler() -> str:
    """The C compiler Python was built with ($CC first), else ``cc``."""
    cc = (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()[0]
    return cc if shutil.which(cc) else "cc"


def compiled_library(name: str, source: Path, *, flags: tuple[str, ...] = (),
                     headers: tuple[Path, ...] = ()) -> ctypes.CDLL:
    """`source` compiled (``-O2 -shared -fPIC``) into ``<cache>/<name>/<name>-<hash>.so`` and loaded.

    The hash covers the source, the compiler, `flags` and the `headers` it includes
    (name and content), so an edited source or header is compiled again; the cache
    entry is made under a file lock (`cosim.build.locked_cache_entry`): two processes
    never compile it twice.
    """
    from .build import locked_cache_entry

    cc = c_compiler()
    h = hashlib.sha256(source.read_bytes() + cc.encode() + "\0".join(flags).encode())
    for header in headers:
        h.update(header.name.encode() + b"\0" + header.read_bytes())
    key = h.hexdigest()[:16]
    with locked_cache_entry(name, f"{name}-{key}") as root:
        lib_path = root / f"{name}-{key}.so"
        if not lib_path.is_file():
            fd, tmp = tempfile.mkstemp(dir=root, suffix=".so")
            os.close(fd)
            proc = subprocess.run([cc, "-O2", "-shared", "-fPIC", *flags, "-o", tmp, str(source), "-lm"],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                os.unlink(tmp)
                raise CosimError(f"compiling {source.name} failed:\n{proc.stderr[-2000:]}", where=str(source),
                                 fix="install a C compiler (gcc), as for building FMUs")
            os.replace(tmp, lib_path)
    return ctypes.CDLL(str(lib_path))
