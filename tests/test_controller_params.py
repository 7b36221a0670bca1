"""A controller parameter's declared range (cosim.controller.Param), checked before reset."""

from __future__ import annotations

import pytest

from cosim.cli import main
from cosim.controller import Controller, Param, registered, resolve_controller


class _Law(Controller):
    parameters = (
        Param("M", None, "kg", "mass", above=0),
        Param("Q", None, "", "weight, no unit", at_least=0),
        Param("gains", (1.0, 2.0), "N/m", "per axis", at_least=0),
        Param("forgetting", 0.99, "", "factor", above=0, at_most=1),
        Param("axes", 1, "", "count", integer=True, at_least=1),
        Param("D", 0.0, "N.s/m", "damping; any sign is a study"),
    )


@pytest.mark.parametrize("param, text", [
    (Param("a", above=0), "> 0"),
    (Param("a", at_least=0), ">= 0"),
    (Param("a", at_most=2.5), "<= 2.5"),
    (Param("a", above=0, at_most=1), "in (0, 1]"),
    (Param("a", at_least=1, at_most=1000, integer=True), "an integer in [1, 1000]"),
    (Param("a", integer=True), "an integer"),
    (Param("a"), ""),
])
def test_a_range_reads_as_it_is_declared(param, text):
    assert param.range_text() == text


@pytest.mark.parametrize("given, fragment", [
    ({"M": 0}, "parameter M: 0 is out of range: it must be > 0 (in kg)"),
    ({"M": -1e300}, "parameter M: -1e+300 is out of range"),
    ({"M": 1, "Q": -1}, "parameter Q: -1 is out of range: it must be >= 0"),
    ({"M": 1, "Q": "big"}, "parameter Q: 'big' is not a number"),     # a range makes a no-unit parameter numeric
    ({"M": 1, "Q": 0, "gains": [[1.0], [-2.0]]}, "parameter gains: [[1.0], [-2.0]] has -2.0, which is out of range"),
    ({"M": 1, "Q": 0, "forgetting": 1.0000001}, "it must be in (0, 1]"),
    ({"M": 1, "Q": 0, "axes": 2.5}, "parameter axes: 2.5 is out of range: it must be an integer >= 1"),
])
def test_a_value_out_of_range_is_refused_naming_the_parameter(given, fragment):
    with pytest.raises(ValueError) as info:
        _Law.merged_params(given)
    assert fragment in str(info.value)


def test_values_in_range_and_undeclared_ones_pass():
    merged = _Law.merged_params({"M": 1e-9, "Q": 0, "gains": [0.0, 3.0], "forgetting": 1, "axes": 3.0, "D": -5.0})
    assert merged["axes"] == 3.0 and merged["D"] == -5.0


@pytest.mark.parametrize("name", sorted(registered()))
def test_every_shipped_default_is_inside_its_own_range(name):
    cls = resolve_controller(name)
    for p in cls.parameters:
        if p.default is not None and p.range_text():
            assert p.out_of_range(p.default) is None, (name, p.name, p.default, p.range_text())
    assert any(p.range_text() for p in cls.parameters), f"{name} declares no range at all"


def test_cosim_controllers_lists_each_range(capsys):
    assert main(["controllers", "teleop_slave"]) == 0
    out = capsys.readouterr().out
    line = next(row for row in out.splitlines() if row.strip().startswith("n "))
    assert "(range: an integer in [1, 100])" in line
