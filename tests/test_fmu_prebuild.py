"""The session's prebuild (tests/fmu_prebuild.py) names C parts that exist: a renamed function would
otherwise be skipped without a word, and its library compiled in the test that first needs it."""

from __future__ import annotations

import ast
import importlib

import fmu_prebuild
from conftest import ROOT


def test_every_c_part_the_prebuild_compiles_is_a_function_of_its_module():
    for module, function in fmu_prebuild.C_PARTS:
        assert callable(getattr(importlib.import_module(module), function, None)), f"{module}.{function}"


def test_every_test_urdf_the_prebuild_builds_is_its_test_modules_own():
    for module, name, file_name in fmu_prebuild.TEST_URDFS:
        mod = importlib.import_module(module)
        assert getattr(mod, name).lstrip().startswith("<?xml"), f"{module}.{name}"
        assert f'urdf_file({name}, "{file_name}")' in open(mod.__file__).read(), (module, file_name)


def test_every_function_that_compiles_a_c_source_of_the_package_is_a_c_part():
    # a function of cosim/ or controllers/ calling cosim.native's compilers (fast_module's is
    # load_stepper's first call) builds at first use what the prebuild should build first
    compilers = {"compiled_library", "checked_library", "compiled_extension"}
    found = []
    for folder in ("cosim", "controllers"):
        for path in sorted((ROOT / folder).glob("*.py")):
            if path.name == "native.py":
                continue
            for node in ast.parse(path.read_text()).body:
                if isinstance(node, ast.FunctionDef) and any(
                        isinstance(n, ast.Call) and getattr(n.func, "id", getattr(n.func, "attr", "")) in compilers
                        for n in ast.walk(node)):
                    found.append((f"{folder}.{path.stem}", node.name))
    assert found and set(found) <= set(fmu_prebuild.C_PARTS), sorted(set(found) - set(fmu_prebuild.C_PARTS))
