"""Opening project FMUs one by one in a test (no scenario around them)."""

from __future__ import annotations

from cosim.fmu import FMUInstance, locate


def open_fmu(name: str, instance: str, params: dict[str, float | int] | None = None) -> FMUInstance:
    """Build project FMU `name`, instantiate it with start values `params` and initialise it."""
    fmu = FMUInstance(locate(name), instance)
    fmu.setup(params or {})
    fmu.bind([], [])
    return fmu


def start(fmu: FMUInstance, name: str) -> float:
    """The start (default) value of variable `name` from the model description."""
    return float(fmu.info.variable(name).start)
