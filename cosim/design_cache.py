"""An on-disk cache of controller designs, keyed by what they depend on.

Index: `cached_design`, `design_key`, `DESIGN_FORMAT`.

A controller's design (pole placement, steady Kalman gains, LQR: python-control's
`acker`, `dlqe`, `lqr`, `c2d`) depends only on its parameters, yet computing it means
importing python-control (1.3-2.2 s, most of it scipy.signal and matplotlib) and
solving Riccati equations at every start. `cached_design` wraps a design function so
that its result is stored, one file per set of arguments, in the folder ``designs/``
of the FMU cache (`cosim.build.cache_dir`: ``$COSIM_CACHE``, else
``$XDG_CACHE_HOME/cosim``, else ``~/.cache/cosim``). A run whose designs are all
cached never imports python-control: the design functions import it themselves.

The key is a SHA-256 over the function's name and version, its arguments (floats
exactly, arrays with dtype, shape and bytes) and the versions of the libraries that
compute designs (python-control, numpy, scipy): a changed argument, a new version of
the function (bump `version` when its code changes the numbers) or a library update
gives a new key, so a stale design is never used. Entries are ``.npz`` files of the
result's arrays and a SHA-256 over the key and every array's name, dtype, shape and
bytes, written to a temporary name and moved into place (``os.replace``), so a reader
never sees half a file; an entry that cannot be read, does not decode or whose arrays
are not those its digest was made of (a changed byte the zip's CRCs let through: a
member's name, the central directory) is recomputed and written again, and a cache that cannot be written only means the
design is computed every time. The cached result equals the computed one exactly
(float64 stored as is).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np

from .build import cache_dir

#: Bump when the entry format changes, to invalidate every cached design.
DESIGN_FORMAT = "2"

#: Libraries whose versions enter every key.
_LIBRARIES = ("control", "numpy", "scipy")

F = TypeVar("F", bound=Callable[..., Any])


@functools.lru_cache(maxsize=1)
def _library_versions() -> tuple[tuple[str, str], ...]:
    """(name, version) of the design libraries, from their metadata (without importing them)."""
    out = []
    for name in _LIBRARIES:
        try:
            out.append((name, importlib.metadata.version(name)))
        except importlib.metadata.PackageNotFoundError:
            out.append((name, "absent"))
    return tuple(out)


def _canonical(value: Any) -> Any:
    """A JSON-able form of an argument that tells apart every value the design can see."""
    if isinstance(value, (bool, np.bool_)):
        return {"bool": bool(value)}
    if isinstance(value, (int, np.integer)):
        return {"int": int(value)}
    if isinstance(value, (float, np.floating)):
        return {"float": float(value).hex()}
    if isinstance(value, str):
        return {"str": value}
    if value is None:
        return {"none": True}
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        return {"array": arr.dtype.str, "shape": list(arr.shape), "sha256": hashlib.sha256(arr.tobytes()).hexdigest()}
    if isinstance(value, (list, tuple)):
        return {"seq": [_canonical(v) for v in value]}
    if isinstance(value, dict):
        return {"map": [[str(k), _canonical(v)] for k, v in sorted(value.items())]}
    raise TypeError(f"design_cache: cannot key an argument of type {type(value).__name__}")


def design_key(name: str, version: str, args: tuple, kwargs: dict) -> str:
    """The cache key of `name` (version `version`) called with `args` and `kwargs`.

    Parameters
    ----------
    name : str
        The design function, ``module.function``.
    version : str
        The function's version.
    args, kwargs : tuple, dict
        Its arguments: numbers, strings, numpy arrays and sequences or maps of those.

    Returns
    -------
    str
        A hex SHA-256.
    """
    text = json.dumps({"format": DESIGN_FORMAT, "name": name, "version": version,
                       "libraries": _library_versions(), "args": _canonical(list(args)),
                       "kwargs": _canonical(dict(kwargs))}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _encode(result: Any, key: str) -> dict[str, np.ndarray]:
    """A design's result as named arrays (an array, a tuple of arrays or a dataclass of arrays and
    numbers), with their `_digest` under the name ``digest``."""
    if isinstance(result, np.ndarray):
        entries = {"kind": np.array("array"), "0": result}
    elif isinstance(result, tuple):
        entries = {"kind": np.array("tuple"), **{str(i): np.asarray(v) for i, v in enumerate(result)}}
    elif dataclasses.is_dataclass(result):
        entries = {"kind": np.array("dataclass"),
                   **{f.name: np.asarray(getattr(result, f.name)) for f in dataclasses.fields(result)}}
    else:
        raise TypeError(f"design_cache: cannot store a result of type {type(result).__name__}")
    return {**entries, "digest": np.array(_digest(entries, key))}


def _digest(entries: dict[str, np.ndarray], key: str) -> str:
    """SHA-256 over the entry's key and every array's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256(key.encode())
    for name in sorted(entries):
        arr = np.ascontiguousarray(entries[name])
        h.update(json.dumps([name, arr.dtype.str, list(arr.shape)]).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _value(arr: np.ndarray) -> Any:
    """A 0-d array back to the Python number it was; arrays as they are."""
    return arr.item() if arr.ndim == 0 else arr


def _decode(entries: dict[str, np.ndarray], returns: type | None) -> Any:
    kind = str(entries["kind"])
    if kind == "array":
        return entries["0"]
    if kind == "tuple":
        return tuple(_value(entries[str(i)]) for i in range(len(entries) - 1))
    if kind == "dataclass" and returns is not None:
        return returns(**{f.name: _value(entries[f.name]) for f in dataclasses.fields(returns)})
    raise ValueError(f"entry of kind {kind!r}")


def _read(path: Path, returns: type | None, key: str) -> Any:
    """The entry at `path`, or None if it is missing, unreadable, not of `key` (its digest) or does not decode.

    Any failure to read is a miss (a cache's bytes are any bytes): zipfile and numpy raise
    more kinds than the usual OSError and ValueError (NotImplementedError for a changed
    version field, RuntimeError for a changed flag that says "encrypted").
    """
    try:
        with np.load(path, allow_pickle=False) as npz:
            entries = {k: npz[k] for k in npz.files}
        digest = str(entries.pop("digest"))
        return _decode(entries, returns) if digest == _digest(entries, key) else None
    except Exception:
        return None


def _write(path: Path, result: Any, key: str) -> None:
    """Write the entry atomically: a temporary file in the same folder, then os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **_encode(result, key))
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def cached_design(name: str, *, version: str, returns: type | None = None) -> Callable[[F], F]:
    """Decorator: cache a design function's result on disk, keyed by its arguments.

    Parameters
    ----------
    name : str
        The function's name in the key, ``module.function``.
    version : str
        The function's version: bump it when a change of its code changes its result.
    returns : type, optional
        The dataclass the function returns (to rebuild it from the entry); none for
        functions returning an array or a tuple of arrays and numbers.

    Returns
    -------
    callable
        The decorator. The wrapped function computes on a miss and returns the
        entry on a hit; the function itself stays available as ``__wrapped__``.

    Examples
    --------
    >>> @cached_design("mymodule.gain", version="1")
    ... def gain(a: float, *, b: float) -> np.ndarray:
    ...     return np.array([a, b])
    """

    def decorate(fn: F) -> F:
        @functools.wraps(fn)
        def cached(*args: Any, **kwargs: Any) -> Any:
            key = design_key(name, version, args, kwargs)
            path = cache_dir() / "designs" / f"{name}-{key[:32]}.npz"
            result = _read(path, returns, key) if path.is_file() else None
            if result is None:
                result = fn(*args, **kwargs)
                try:
                    _write(path, result, key)
                except OSError:  # a cache that cannot be written (read-only, not a folder): compute each time
                    pass
            return result

        return cached  # type: ignore[return-value]

    return decorate
