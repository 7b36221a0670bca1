"""Build the project's source FMUs (fmus/<name>/) into cached .fmu files.

Index: `project_fmus`, `fmu_source_dir`, `build_fmu`, `build_fmus`, `extract_fmu`,
`BuiltFMU`, `cache_dir`, `locked_cache_entry`, `RESOURCE_GENERATORS`.

A project FMU is a folder ``fmus/<name>/`` holding ``modelDescription.xml``,
``sources/*.c`` with ``sources/buildDescription.xml`` and optionally
``resources/``. The FMI 2.0 glue in ``fmus/common/`` is copied into every FMU's
sources, together with ``model_vars.h``, generated here from the model
description (value references, start values, GUID), so the XML is the only
place a variable is declared.

The binary is compiled with fmpy's build support (`fmpy.build.create_cmake_settings`
and fmpy's CMake project) into a cache keyed by a SHA-256 over everything that
goes into the FMU: the folder's files with the generated resources (for example a
robot's model data) written over them, the common glue, the fmpy version and the
platform. The build options count through what they generate, so two option sets
that give the same files (``robot`` and ``robot`` with ``{model: puma560}``, or one
URDF at two paths) share one binary. A changed input gives a new key, so a stale
binary is never used; an unchanged one is never rebuilt. Two processes building the
same key at once serialise on a file lock, and the result is moved into place
atomically. `build_fmus` builds several at once, each worker configuring CMake once
and reconfiguring its build folder for the next FMU (CMake's compiler checks are
most of a configure).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib
import io
import os
import shutil
import subprocess
import tempfile
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping

from .errors import CacheError, FMUError, suggest

#: Bump when the way FMUs are assembled or keyed changes, to invalidate old caches.
BUILD_FORMAT = "5"

#: FMU name -> "module:function" that turns build options into generated files.
#: The function takes the options mapping (str -> str) and returns
#: {path relative to the FMU root: bytes}, for example
#: {"resources/model.txt": ..., "modelDescription.xml": ...}; those files are
#: written over the folder's own before model_vars.h is generated. It raises
#: ValueError with a clear message for options it does not understand.
RESOURCE_GENERATORS: dict[str, str] = {
    "robot": "cosim.models:robot_resources",
}

_ROOT = Path(__file__).resolve().parent.parent
FMUS_DIR = _ROOT / "fmus"
COMMON_DIR = FMUS_DIR / "common"


def cache_dir() -> Path:
    """The FMU cache, an absolute path: $COSIM_CACHE, else $XDG_CACHE_HOME/cosim, else ~/.cache/cosim.

    A relative $COSIM_CACHE is taken from the current folder (CMake, which builds the FMUs
    in it, needs absolute paths).
    """
    base = os.environ.get("COSIM_CACHE")
    if base:
        return Path(base).expanduser().absolute()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return ((Path(xdg) if xdg else Path.home() / ".cache") / "cosim").absolute()


def _cache_folder(kind: str) -> Path:
    """`cache_dir() / kind`, made if missing; a CacheError naming the variable that chose the cache if it cannot be."""
    root = cache_dir() / kind
    try:
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=root, prefix=".probe-"):   # one of its own per thread
            pass
        os.fsencode(root).decode("utf-8")     # lxml and CMake take paths as text
    except (OSError, UnicodeError) as exc:
        chosen = ("$COSIM_CACHE" if os.environ.get("COSIM_CACHE") else
                  "$XDG_CACHE_HOME" if os.environ.get("XDG_CACHE_HOME") else "the home folder")
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else "its path is not UTF-8"
        raise CacheError(f"cosim's cache cannot be kept in {cache_dir()} ({chosen}): {why}", where=str(root),
                       fix="set COSIM_CACHE to a folder you can write (e.g. export COSIM_CACHE=/tmp/cosim-cache), "
                           "or unset it for ~/.cache/cosim") from None
    return root


@contextlib.contextmanager
def locked_cache_entry(kind: str, stem: str) -> Iterator[Path]:
    """The cache folder `kind`, with entry `stem` locked: two processes never make one entry twice.

    The caller checks whether the entry exists, makes it in a temporary name in the
    folder if not, and moves it into place (``os.replace``) before the lock is released.
    """
    root = _cache_folder(kind)
    with open(root / f"{stem}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield root


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def seal_cache_entry(seal: Path, files: Iterable[Path]) -> None:
    """Write `seal`: each of `files`' path (relative to the seal's folder), size and SHA-256.

    A cache entry is made in a temporary name and moved into place, so it is never half
    written by cosim; but a disk that fills, a file changed by hand or a copied cache can
    leave a binary cut short, and loading a cut shared library kills the process (SIGBUS).
    So every entry is sealed when made and checked (`cache_entry_intact`) each time it is
    used; one that fails is made again.
    """
    lines = []
    for f in sorted(files):
        lines.append(f"{f.stat().st_size} {_digest(f)} {f.relative_to(seal.parent).as_posix()}")
    tmp = seal.with_name(seal.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, seal)


def cache_entry_intact(seal: Path) -> bool:
    """True if every file `seal` lists exists with its size and SHA-256 (False: no seal, or any differs)."""
    try:
        for line in seal.read_text().splitlines():
            size, digest, name = line.split(" ", 2)
            f = seal.parent / name
            if f.stat().st_size != int(size) or _digest(f) != digest:
                return False
    except (OSError, ValueError):
        return False
    return True


def project_fmus() -> list[str]:
    """Names of the project's source FMUs, sorted."""
    return sorted(
        p.name for p in FMUS_DIR.iterdir()
        if p.is_dir() and (p / "modelDescription.xml").is_file()
    )


def fmu_source_dir(name: str) -> Path:
    """The folder of project FMU `name`; raise FMUError listing the valid names."""
    folder = FMUS_DIR / name
    if not (folder / "modelDescription.xml").is_file():
        raise FMUError(
            f"no project FMU named {name!r}",
            fix=suggest(name, project_fmus()) + "; a scenario's fmu: may also be the path of an .fmu file",
        )
    return folder


@dataclass(frozen=True)
class BuiltFMU:
    """A built FMU in the cache: the .fmu archive and its extracted folder."""

    name: str
    key: str
    fmu_path: Path
    unzipdir: Path


def _files_of(folder: Path) -> list[tuple[str, bytes]]:
    return sorted(
        (p.relative_to(folder).as_posix(), p.read_bytes())
        for p in folder.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )


def _resources_for(name: str, options: Mapping[str, str]) -> dict[str, bytes]:
    if not options:
        return {}
    target = RESOURCE_GENERATORS.get(name)
    if target is None:
        raise FMUError(
            f"FMU {name!r} takes no build options, got {', '.join(sorted(options))}",
            fix="remove the build options",
        )
    module, func = target.split(":")
    generator: Callable[[Mapping[str, str]], dict[str, bytes]] = getattr(
        importlib.import_module(module), func
    )
    try:
        return generator(options)
    except ValueError as exc:
        raise FMUError(f"build options for {name!r}: {exc}", fix="see docs/fmus.md for the options") from None


#: Bits of VR_SETTABLE in model_vars.h: the states in which fmi2Set* may set a variable.
SET_INSTANTIATED, SET_INITIALIZATION, SET_STEP = 1, 2, 4


def settable_states(var) -> int:
    """The VR_SETTABLE bits of one variable: where FMI 2.0 lets an importer set it.

    Implements the footnotes of the fmi2SetXXX rows of the co-simulation state
    table (FMI 2.0.4, section 4.2.4): in Instantiated a variable that is not
    constant with initial exact or approx; in Initialization Mode one that is not
    constant with initial exact, or an input; after initialization (stepComplete)
    an input or a tunable parameter. An input counts as initial exact (its start
    value is required, section 2.2.7), which is how fmpy's ``simulateCS`` sets it
    in Instantiated. Outputs (initial calculated), calculated parameters, locals
    and the independent variable are never settable.
    """
    if var.variability == "constant" or var.causality in ("independent", "calculatedParameter"):
        return 0
    exact = var.initial == "exact" or var.causality == "input"
    bits = 0
    if exact or var.initial == "approx":
        bits |= SET_INSTANTIATED
    if exact:
        bits |= SET_INITIALIZATION
    if var.causality == "input" or (var.causality == "parameter" and var.variability == "tunable"):
        bits |= SET_STEP
    return bits


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def model_vars_header(model_description) -> str:
    """C header with VR_<name> constants, start values, types and settability from the XML.

    Per value reference: VR_TYPE ('r', 'i', 'b', 0 for none), the start value,
    VR_SETTABLE (`settable_states`), VR_NAME and VR_KIND (causality, with the
    variability of a parameter), so the glue can refuse an fmi2Set* and say why.
    """
    md = model_description
    n_vr = 1 + max(v.valueReference for v in md.modelVariables)
    types = ["0"] * n_vr
    reals = ["0.0"] * n_vr
    ints = ["0"] * n_vr
    settable = ["0"] * n_vr
    names = ['""'] * n_vr
    kinds = ['""'] * n_vr
    lines = [
        "/* Generated by cosim/build.py from modelDescription.xml: do not edit. */",
        "#ifndef MODEL_VARS_H",
        "#define MODEL_VARS_H",
        f'#define MODEL_GUID "{md.guid}"',
        f"#define N_VR {n_vr}",
        f"#define SET_INSTANTIATED {SET_INSTANTIATED}",
        f"#define SET_INITIALIZATION {SET_INITIALIZATION}",
        f"#define SET_STEP {SET_STEP}",
    ]
    for v in md.modelVariables:
        ident = "".join(c if c.isalnum() else "_" for c in v.name).strip("_")
        ident = ident.replace("__", "_")
        lines.append(f"#define VR_{ident} {v.valueReference}")
        vr = v.valueReference
        if v.type == "Real":
            types[vr] = "'r'"
            reals[vr] = repr(float(v.start)) if v.start is not None else "0.0"
        elif v.type in ("Integer", "Enumeration"):
            types[vr] = "'i'"
            ints[vr] = str(int(v.start)) if v.start is not None else "0"
        elif v.type == "Boolean":
            types[vr] = "'b'"
            ints[vr] = "1" if str(v.start).lower() in ("true", "1") else "0"
        else:
            raise FMUError(f"variable {v.name!r} has unsupported type {v.type}")
        settable[vr] = str(settable_states(v))
        names[vr] = _c_string(v.name)
        kind = v.causality or "local"
        kinds[vr] = _c_string(f"{v.variability} {kind}" if kind == "parameter" else kind)
    lines += [
        f"static const double REAL_START[N_VR] = {{{', '.join(reals)}}};",
        f"static const int INTEGER_START[N_VR] = {{{', '.join(ints)}}};",
        f"static const char VR_TYPE[N_VR] = {{{', '.join(types)}}};",
        f"static const unsigned char VR_SETTABLE[N_VR] = {{{', '.join(settable)}}};",
        f"static const char *const VR_NAME[N_VR] = {{{', '.join(names)}}};",
        f"static const char *const VR_KIND[N_VR] = {{{', '.join(kinds)}}};",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _cache_key(name: str, resources: Mapping[str, bytes]) -> str:
    """The key of FMU `name` built with `resources` written over its folder (what `_assemble` makes)."""
    import fmpy

    h = hashlib.sha256()
    h.update(f"format={BUILD_FORMAT};fmpy={fmpy.__version__};platform={fmpy.platform}".encode())
    files = {"fmu/" + rel: data for rel, data in _files_of(fmu_source_dir(name))}
    files.update(("fmu/" + rel, data) for rel, data in resources.items())
    files.update(("common/" + rel, data) for rel, data in _files_of(COMMON_DIR))
    for rel in sorted(files):
        h.update(f"\0{rel}\0{len(files[rel])}\0".encode())
        h.update(files[rel])
    return h.hexdigest()[:16]


def _assemble(name: str, staging: Path, resources: Mapping[str, bytes]) -> None:
    from fmpy import read_model_description

    shutil.copytree(fmu_source_dir(name), staging, ignore=shutil.ignore_patterns("__pycache__"))
    for rel, data in resources.items():
        target = staging / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    for src in COMMON_DIR.iterdir():
        if src.is_file():
            shutil.copy2(src, staging / "sources" / src.name)
    _list_sources_for_fmi2(staging)
    md = read_model_description(str(staging / "modelDescription.xml"))
    (staging / "sources" / "model_vars.h").write_text(model_vars_header(md))


def _list_sources_for_fmi2(staging: Path) -> None:
    """Copy the source list of sources/buildDescription.xml into an FMI 2.0
    model description's <CoSimulation><SourceFiles>, where FMI 2.0 tools look.

    buildDescription.xml (a format of FMI 3.0, hence its fmiVersion="3.0") is
    the one place the list is kept; FMI 2.0 importers read the copy.
    """
    from lxml import etree

    md_path = staging / "modelDescription.xml"
    tree = etree.parse(str(md_path))
    if tree.getroot().get("fmiVersion") != "2.0":
        return
    build = etree.parse(str(staging / "sources" / "buildDescription.xml"))
    cs = tree.getroot().find("CoSimulation")
    for old in cs.findall("SourceFiles"):
        cs.remove(old)
    files = etree.SubElement(cs, "SourceFiles")
    for sf in build.getroot().iter("SourceFile"):
        etree.SubElement(files, "File", name=sf.get("name"))
    tree.write(str(md_path), xml_declaration=True, encoding="UTF-8")


@dataclass
class _CMakeFolder:
    """A build folder of fmpy's CMake project and the names of the settings it was configured with."""

    path: Path
    settings: frozenset[str] = frozenset()


def _compile(staging: Path, build: _CMakeFolder) -> None:
    """Compile with fmpy's CMake project; raise FMUError with the compiler's output.

    fmpy's settings for this FMU (`fmpy.build.create_cmake_settings`) go to CMake as
    ``-D`` cache entries. A folder configured before with settings of the same names
    keeps its cache, so CMake skips its compiler checks and only the settings change;
    the objects cannot be stale, as every staging folder is new and CMake names an
    object after its source's path (the last library is removed all the same).
    """
    from fmpy import build as fmpy_build

    with tempfile.TemporaryDirectory(dir=build.path.parent, prefix=".settings-") as tmp:
        fmpy_build.create_cmake_settings(str(staging), tmp)
        entries = [line for line in (Path(tmp) / "CMakeCache.txt").read_text().splitlines() if line.strip()]
    names = frozenset(line.split("=", 1)[0].split(":", 1)[0] for line in entries)
    if names != build.settings:
        shutil.rmtree(build.path, ignore_errors=True)
        build.path.mkdir()
        build.settings = frozenset()
    for old in build.path.iterdir():
        if old.is_file() and old.suffix in (".so", ".dylib", ".dll"):
            old.unlink()
    source_dir = Path(fmpy_build.__file__).parent / "c-code"
    for cmd in (
        ["cmake", "-S", str(source_dir), "-B", str(build.path), *("-D" + entry for entry in entries)],
        ["cmake", "--build", str(build.path), "--target", "install", "--config", "Release"],
    ):
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True)
        except FileNotFoundError:
            raise FMUError("cmake is not on PATH", fix="pip install cmake (it is a dependency of cosim)")
        if proc.returncode != 0:
            build.settings = frozenset()        # configure again from scratch next time
            raise FMUError(
                f"building {staging.name} failed:\n{proc.stdout[-4000:]}{proc.stderr[-4000:]}",
                fix="fix the C sources of the FMU",
            )
        build.settings = names


def _zip(folder: Path, out: Path) -> None:
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(folder).as_posix())


def build_fmu(
    name: str,
    *,
    options: Mapping[str, str] | None = None,
    out: str | os.PathLike | None = None,
) -> BuiltFMU:
    """Build project FMU `name` (or take it from the cache) and return it.

    Parameters
    ----------
    name : str
        Folder name under fmus/, for example ``"mass1d"``.
    options : mapping, optional
        Build options passed to the FMU's resource generator (for ``robot``:
        ``{"model": "puma560"}`` or ``{"urdf": "path/to/robot.urdf"}``).
    out : path, optional
        Also copy the standalone .fmu there.
    """
    built = _build_cached(name, options, None)
    if out is not None:
        shutil.copyfile(built.fmu_path, out)
    return built


def build_fmus(requests: Iterable[tuple[str, Mapping[str, str] | None]], *, jobs: int = 2) -> list[BuiltFMU]:
    """Build several project FMUs (or take them from the cache), `jobs` at a time.

    `requests` are ``(name, options)`` pairs as `build_fmu` takes them, read as the
    workers become free (it may be a generator that finds them as it goes); the built
    FMUs are returned in that order. Each worker keeps one CMake build folder, configured
    for its first FMU and reconfigured for the next. A request that fails does not stop
    the others; the first failure is raised at the end.
    """
    pending = enumerate(requests)
    lock = threading.Lock()
    results: dict[int, BuiltFMU] = {}
    failures: list[tuple[int, BaseException]] = []
    root = _cache_folder("fmus")

    def work() -> None:
        with tempfile.TemporaryDirectory(dir=root, prefix=".cmake-") as tmp:
            folder = _CMakeFolder(Path(tmp) / "build")
            folder.path.mkdir()
            while True:
                with lock:
                    try:
                        i, (name, options) = next(pending)
                    except StopIteration:
                        return
                    except Exception as exc:     # the requests' own iterator failed
                        failures.append((-1, exc))
                        return
                try:
                    results[i] = _build_cached(name, options, folder)
                except Exception as exc:         # raised below, after the other requests
                    failures.append((i, exc))

    workers = [threading.Thread(target=work, name=f"build_fmus-{k}", daemon=True) for k in range(max(1, jobs))]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    if failures:
        raise min(failures, key=lambda f: f[0])[1]
    return [results[i] for i in sorted(results)]


def _build_cached(name: str, options: Mapping[str, str] | None, folder: _CMakeFolder | None) -> BuiltFMU:
    """`build_fmu`'s work: the cached FMU of `name` and `options`, built in `folder` (a new one if None)."""
    options = dict(options or {})
    resources = _resources_for(name, options)
    key = _cache_key(name, resources)
    with locked_cache_entry("fmus", f"{name}-{key}") as root:
        fmu_path = root / f"{name}-{key}.fmu"
        unzipdir = root / f"{name}-{key}"
        seal = root / f"{name}-{key}.sealed"
        if not cache_entry_intact(seal):
            with tempfile.TemporaryDirectory(dir=root, prefix=f".{name}-") as tmp:
                staging = Path(tmp) / name
                _assemble(name, staging, resources)
                if folder is None:
                    build_dir = Path(tmp) / "build"
                    build_dir.mkdir()
                    _compile(staging, _CMakeFolder(build_dir))
                else:
                    _compile(staging, folder)
                _zip(staging, Path(tmp) / "out.fmu")
                seal.unlink(missing_ok=True)
                shutil.rmtree(unzipdir, ignore_errors=True)
                os.replace(staging, unzipdir)
                os.replace(Path(tmp) / "out.fmu", fmu_path)
                seal_cache_entry(seal, [fmu_path, *(f for f in unzipdir.rglob("*") if f.is_file())])
    return BuiltFMU(name=name, key=key, fmu_path=fmu_path, unzipdir=unzipdir)


#: An archive (FMU, SSP) that would extract to more than this, or to more files, is refused
#: before anything is written (a "zip bomb" inflates a few kB to terabytes).
MAX_ARCHIVE_BYTES = 4 << 30
MAX_ARCHIVE_FILES = 100_000


def extract_archive(data: bytes, target: Path, *, what: str, fix: str) -> None:
    """Unzip `data` (the bytes of `what`, an FMU or SSP) into the new folder `target`; FMUError if the bytes
    are not a zip whose members all extract whole, inside `target`, within `MAX_ARCHIVE_BYTES`."""
    import zlib

    def refuse(why: str) -> FMUError:
        return FMUError(f"{what} cannot be extracted: {why}", fix=fix)

    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        members = zf.infolist()
        if len(members) > MAX_ARCHIVE_FILES:
            raise refuse(f"it holds {len(members)} files (at most {MAX_ARCHIVE_FILES})")
        claimed = sum(m.file_size for m in members)
        if claimed > MAX_ARCHIVE_BYTES:
            raise refuse(f"it would extract to {claimed / 2**30:.3g} GiB (at most {MAX_ARCHIVE_BYTES / 2**30:.3g})")
        for m in members:
            name = Path(m.filename)
            if name.is_absolute() or ".." in name.parts:
                raise refuse(f"its member {m.filename!r} would land outside the folder")
        zf.extractall(target)       # zipfile inflates a member to its claimed size at most (then checks its CRC)
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError, ValueError) as exc:
        raise refuse(f"it is not a zip archive whose members read whole ({type(exc).__name__}: {exc})") from None
    except OSError as exc:
        raise refuse(f"writing it to {target} failed: {exc.strerror or exc}") from None


def extract_fmu(path: str | os.PathLike) -> Path:
    """Extract a third-party .fmu into the cache (keyed by its content hash)."""
    path = Path(path)
    data = path.read_bytes()
    key = hashlib.sha256(data).hexdigest()[:16]
    with locked_cache_entry("extracted", f"{path.stem}-{key}") as root:
        target = root / f"{path.stem}-{key}"
        seal = root / f"{path.stem}-{key}.sealed"
        if not cache_entry_intact(seal):
            tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{path.stem}-"))
            try:
                extract_archive(data, tmp, what=str(path), fix="give the path of an .fmu file (a zip archive)")
            except FMUError:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            seal.unlink(missing_ok=True)
            shutil.rmtree(target, ignore_errors=True)
            os.replace(tmp, target)
            seal_cache_entry(seal, [f for f in target.rglob("*") if f.is_file()])
    return target
