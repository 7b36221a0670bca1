"""Build what the tests will build, in a process of its own while the first tests run.

Started by conftest.py at the start of a session over a folder of tests (the whole suite, as
CI runs it): every project FMU with no build options, every project FMU a scenario in
scenarios/ builds with its options, and the C parts of the step loop and the trace writer,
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


def requests() -> Iterator[tuple[str, dict[str, str]]]:
    """(project FMU, build options), each once: the plain FMUs first (mass1d, which the first
    tests use, leading), then the option sets of the scenarios' plants, read as they are asked for."""
    from cosim.build import project_fmus
    from cosim.scenario import load_scenario

    names = project_fmus()
    seen = []
    for name in sorted(names, key=lambda n: n != "mass1d"):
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


def _c_helpers() -> None:
    """The step loop's C part and the trace formatter's, compiled into the cache."""
    try:
        from cosim.stepper import load_stepper

        load_stepper()
        from cosim import trace

        getattr(trace, "_format_library", lambda: None)()
    except Exception:
        pass


def main() -> int:
    import threading

    from cosim.build import build_fmus

    helpers = threading.Thread(target=_c_helpers)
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
