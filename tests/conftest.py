"""Shared fixtures: scenario writing and the project's test controllers."""

from __future__ import annotations

import os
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


@pytest.fixture
def write_scenario(tmp_path):
    """Write a scenario YAML (dedented) into tmp_path and return its path."""

    def write(text: str, name: str = "s.yaml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text).lstrip())
        return path

    return write


def urdf_file(text: str, name: str) -> str:
    """Write a URDF to a path fixed by its content and return the path.

    The robot FMU's build options hold the URDF's path, so a fresh temporary folder per
    run would give a new cache key and rebuild the FMU every time.
    """
    import hashlib
    import tempfile

    folder = Path(tempfile.gettempdir()) / f"cosim-test-urdf-{hashlib.sha256(text.encode()).hexdigest()[:12]}"
    folder.mkdir(exist_ok=True)
    path = folder / name
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)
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
