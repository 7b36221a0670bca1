"""Build what the tests will build, in a process of its own while the first tests run.

Started by conftest.py at the start of a session over a folder of tests (the whole suite, as
CI runs it): every project FMU with no build options, the robot FMUs of the tests' own URDFs
(TEST_URDFS), every project FMU a scenario in scenarios/ builds with its options, and the C
parts of the package (C_PARTS: the step loop's, the trace writer's, the controllers' steps),
into the session's FMU cache ($COSIM_CACHE). A test that needs an FMU first waits on its
cache entry's lock (`cosim.build.locked_cache_entry`) or builds it itself, so nothing is
built twice and nothing here can change a result: on a cold cache the builds use the cores
the test process leaves free (one worker each). A failure here is not reported: the test
that needs the FMU meets the same error and fails with it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Iterator

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))       # conftest's urdf_file and the test modules of TEST_URDFS


# (test module, its URDF text's name, the file name its fixture gives it): the robot FMUs the tests
# build from their own URDFs (tests/conftest.py `urdf_file`), in the order the suite reaches them
TEST_URDFS = [("test_admittance_cartesian", "URDF", "planar3_light.urdf"), ("test_robot", "URDF", "rpr.urdf")]


def _test_urdf_robots() -> Iterator[tuple[str, dict[str, str]]]:
    """The robot FMU of each of TEST_URDFS, with the options its tests build it with (its text read
    from its test module; a module or name no longer there is skipped)."""
    import importlib

    from conftest import urdf_file

    for module, name, file_name in TEST_URDFS:
        try:
            text = getattr(importlib.import_module(module), name)
        except Exception:
            continue
        yield "robot", {"urdf": urdf_file(text, file_name), "tool": "tool_link"}


def requests() -> Iterator[tuple[str, dict[str, str]]]:
    """(project FMU, build options), each once: mass1d first (the first tests use it), the robots of
    the tests' own URDFs (the second test file's is one), the other plain FMUs, then the option sets
    of the scenarios' plants, read as they are asked for."""
    from cosim.build import project_fmus
    from cosim.scenario import load_scenario

    names = project_fmus()
    seen = [("mass1d", {})]
    yield "mass1d", {}
    for request in _test_urdf_robots():
        seen.append(request)
        yield request
    for name in sorted(set(names) - {"mass1d"}):
        seen.append((name, {}))
        yield name, {}
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        try:
            scenario = load_scenario(str(path))
        except Exception:       # a scenario's own tests report it
            continue
        for plant in scenario.plants:
            request = (plant.fmu, dict(plant.build))
            if plant.fmu in names and request not in seen:
                seen.append(request)
                yield request


# (module, its function that compiles and loads a C source of the package into the cache), in the
# order a session first needs them: the step loop's and the trace writer's, then the controllers'
C_PARTS = [("cosim.stepper", "load_stepper"), ("cosim.trace", "_format_library"),
           ("controllers.admittance", "_step_library"), ("controllers.aob", "_aob_library"),
           ("controllers.decentralized", "_step_library"), ("controllers.opspace", "_trocar_library")]


def _c_parts() -> None:
    """Each of C_PARTS compiled into the cache, one after the other (a name no longer there is
    skipped: the test that needs the library compiles it)."""
    import importlib

    for module, function in C_PARTS:
        try:
            getattr(importlib.import_module(module), function)()
        except Exception:
            pass


def main() -> int:
    import threading

    from cosim.build import build_fmus

    helpers = threading.Thread(target=_c_parts)
    helpers.start()
    # one worker a core beside the test process's (one on 2 cores): more would slow the tests
    jobs = max(1, len(os.sched_getaffinity(0)) - 1)
    try:
        build_fmus(requests(), jobs=jobs)
    except Exception:
        return 1
    finally:
        helpers.join()
    return 0


if __name__ == "__main__":
    sys.exit(main())
