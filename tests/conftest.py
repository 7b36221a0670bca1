"""Shared fixtures: scenario writing and the project's test controllers; the FMU builds started
at once in a process of their own (tests/fmu_prebuild.py) when a session runs a folder of tests."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

# as `cosim` does (cosim/cli.py): one BLAS thread, set before numpy is imported
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402

from cosim.run_secret import SECRET_ENV, new_secret  # noqa: E402

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
sys.path.insert(0, str(TESTS))

_prebuild: subprocess.Popen | None = None


def _compile_sources() -> None:
    """Byte-compile the project's modules once (cosim, controllers, the tests' own), if missing.

    Where PYTHONDONTWRITEBYTECODE is set (this project's machines set it), Python never
    writes the .pyc files of an editable install, so every `cosim` subprocess the suite
    starts compiled the package again: about 0.5 s a process. Reading .pyc files is not
    affected by the variable, so compiling them here once serves every process after.
    """
    import compileall

    for folder in ("cosim", "controllers", "tests"):
        compileall.compile_dir(ROOT / folder, maxlevels=0, quiet=2)


def pytest_sessionstart(session):
    """Over a folder of tests (the suite, as CI runs it), build the FMUs the tests will need in a
    process of their own (tests/fmu_prebuild.py): on a cold cache they are built while the first
    tests run, not one by one when each is first needed (a test that needs one first waits on the
    cache's lock). A session of named test files builds its own. Every session byte-compiles the
    project's modules first (`_compile_sources`). With pytest-xdist's workers (`-n auto`, the
    default) the controlling process does both, once."""
    global _prebuild
    if os.environ.get("PYTEST_XDIST_WORKER"):       # a worker of `-n N`: its controller did both
        return
    _compile_sources()
    config = session.config
    if not any((config.invocation_params.dir / arg.split("::")[0]).is_dir() for arg in config.args):
        return
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    _prebuild = subprocess.Popen([sys.executable, str(TESTS / "fmu_prebuild.py")], cwd=ROOT, env=env,
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def pytest_sessionfinish(session):
    """The builds end with the session at the latest (a short session waits for them: they are cached)."""
    if _prebuild is not None:
        try:
            _prebuild.wait(timeout=600)
        except subprocess.TimeoutExpired:
            _prebuild.kill()
            _prebuild.wait()


@pytest.fixture
def write_scenario(tmp_path):
    """Write a scenario YAML (dedented) into tmp_path and return its path."""

    def write(text: str, name: str = "s.yaml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text).lstrip())
        return path

    return write


@pytest.fixture
def private_mass1d(tmp_path, monkeypatch):
    """A private copy of the mass1d FMU's sources and the shared glue, which cosim.build builds from
    for this test: edits touch nothing shared. Returns the copy's fmus/ folder."""
    import shutil

    import cosim.build as build

    src = tmp_path / "fmus"
    shutil.copytree(build.FMUS_DIR / "mass1d", src / "mass1d")
    shutil.copytree(build.COMMON_DIR, src / "common")
    monkeypatch.setattr(build, "FMUS_DIR", src)
    monkeypatch.setattr(build, "COMMON_DIR", src / "common")
    return src


def urdf_file(text: str, name: str) -> str:
    """Write a URDF to a path fixed by its content and return the path (the same file for every
    test and session that asks for this text; the robot FMU built from it is cached by content)."""
    import hashlib
    import tempfile

    folder = Path(tempfile.gettempdir()) / f"cosim-test-urdf-{hashlib.sha256(text.encode()).hexdigest()[:12]}"
    folder.mkdir(exist_ok=True)
    path = folder / name
    if not path.is_file() or path.read_text() != text:
        # to a temporary name, then moved into place: a test of another pytest worker (xdist)
        # may be reading the file while this one writes it
        tmp = folder / f".{name}.{os.getpid()}.tmp"
        tmp.write_text(text)
        os.replace(tmp, path)
    return str(path)


@pytest.fixture
def cosim_env():
    """Environment for `cosim` subprocesses: test controllers importable."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(ROOT), env.get("PYTHONPATH", "")])
    # a run's secret, as a user exports it: a node started by hand (--remote) authenticates with it
    env.setdefault(SECRET_ENV, new_secret())
    return env


@pytest.fixture
def nodes_import_tests(monkeypatch, cosim_env):
    """The `cosim node` processes a run in this test spawns import the test controllers too."""
    monkeypatch.setenv("PYTHONPATH", cosim_env["PYTHONPATH"])
