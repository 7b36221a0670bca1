"""The session's prebuild (tests/fmu_prebuild.py) names C parts that exist: a renamed function would
otherwise be skipped without a word, and its library compiled in the test that first needs it."""

from __future__ import annotations

import importlib

import fmu_prebuild


def test_every_c_part_the_prebuild_compiles_is_a_function_of_its_module():
    for module, function in fmu_prebuild.C_PARTS:
        assert callable(getattr(importlib.import_module(module), function, None)), f"{module}.{function}"


def test_every_test_urdf_the_prebuild_builds_is_its_test_modules_own():
    for module, name, file_name in fmu_prebuild.TEST_URDFS:
        mod = importlib.import_module(module)
        assert getattr(mod, name).lstrip().startswith("<?xml"), f"{module}.{name}"
        assert f'urdf_file({name}, "{file_name}")' in open(mod.__file__).read(), (module, file_name)
