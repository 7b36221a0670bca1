"""An FMU not made by cosim/build.py (FMI 3.0) runs in a scenario and matches fmpy (issue 2, items 3, 8)."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.errors import FMUError
from cosim.runner import run
from cosim.scenario import parse_scenario
from cosim.trace import read_trace
from fmi3_integrator import build_integrator3


@pytest.fixture(scope="module")
def fmu3(tmp_path_factory):
    return build_integrator3(tmp_path_factory.mktemp("fmi3"))


def scenario(fmu3, extra_params="", events=""):
    text = f"""
run: {{stop_time: 1.0, step: 0.001}}
plants:
  - name: integ
    fmu: {fmu3}
    parameters: {{k: 0.5, u: 2.0{extra_params}}}
{events}
"""
    return parse_scenario(text, file=str(fmu3.parent / "s.yaml"))


def test_fmi3_fmu_matches_fmpy_simulate(fmu3, tmp_path):
    from fmpy import simulate_fmu

    out = tmp_path / "t.mcap"
    run(scenario(fmu3), out=str(out))
    ys = np.array([m["y"] for _, _, m in read_trace(out, topics=["/plants/integ"])])
    ref = simulate_fmu(str(fmu3), stop_time=1.0, step_size=0.001, output_interval=0.001,
                       start_values={"k": 0.5, "u": 2.0}, output=["y"])
    assert len(ys) == len(ref) == 1001
    # the same binary and communication points; fmpy passes h as the difference of two
    # communication points (t_{n+1} - t_n in floats), cosim the exact h, so the sums differ
    # only by rounding: a few ulp of 1.0
    np.testing.assert_allclose(ys, ref["y"], rtol=0, atol=1e-14)
    assert ys[-1] == pytest.approx(1.0)  # y = k u t


def test_fmi3_error_status_names_instance_time_and_log(fmu3, tmp_path):
    with pytest.raises(FMUError) as info:
        run(scenario(fmu3, extra_params=", y_max: 0.2505"), out=str(tmp_path / "e.mcap"))
    text = info.value.message()
    assert "plant 'integ'" in text
    assert "doStep returned Error at t = 0.25" in text
    assert "exceeds y_max = 0.2505" in text  # the FMU's own log line


def test_fmi2_error_status_from_project_fmu(tmp_path, monkeypatch):
    # mass1d refuses a non-positive mass set by an event on its tunable parameter M (cosim's own
    # check of M's declared min is taken away: this is the FMU's refusal, mid-run)
    import cosim.fmu

    monkeypatch.setattr(cosim.fmu, "_outside_declared", lambda var, value: None)
    text = """
run: {stop_time: 1.0, step: 0.001}
plants:
  - {name: mass, fmu: mass1d, parameters: {M: 2.0}}
events:
  - {at: 0.3, set: {mass.M: -1.0}}
"""
    with pytest.raises(FMUError) as info:
        run(parse_scenario(text), out=str(tmp_path / "m.mcap"))
    text = info.value.message()
    assert "plant 'mass'" in text and "t = 0.3" in text and "M must be positive" in text
    from cosim.trace import trace_info

    assert trace_info(tmp_path / "m.mcap").status == "incomplete"
