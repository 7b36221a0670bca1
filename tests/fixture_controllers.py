"""Small controllers used by the tests (importable as fixture_controllers:Class)."""

from __future__ import annotations

import math

from cosim.controller import Controller, Param, Port


class Gain(Controller):
    """y = k u on a port of `size` elements, u in `unit`, y in `out_unit` (default: `unit`)."""

    parameters = (Param("k", 1.0), Param("size", 1), Param("unit", ""), Param("out_unit", ""))

    def reset(self, params, *, dt):
        self.k = float(params["k"])
        n, unit = int(params["size"]), str(params["unit"])
        self.inputs = (Port("u", n, unit),)
        self.outputs = (Port("y", n, str(params["out_unit"]) or unit),)

    def step(self, t, inputs):
        return {"y": self.k * inputs["u"]}


class Sine(Controller):
    """y = A sin(2 pi f t), a source with no inputs."""

    parameters = (Param("A", 1.0, "N"), Param("f", 1.0, "Hz"))

    def reset(self, params, *, dt):
        self.A, self.f = float(params["A"]), float(params["f"])
        self.outputs = (Port("y", 1, "N"),)

    def step(self, t, inputs):
        return {"y": self.A * math.sin(2 * math.pi * self.f * t)}


class StepCounter(Controller):
    """y = k, the number of times step was called (to test periods and delays)."""

    parameters = ()

    def reset(self, params, *, dt):
        self.n = 0
        self.dt = dt
        self.outputs = (Port("y", 1, "N"),)

    def step(self, t, inputs):
        self.n += 1
        return {"y": float(self.n)}


class Recorder(Controller):
    """Keeps every input it sees (to test what links deliver)."""

    parameters = (Param("unit", "N"),)

    def reset(self, params, *, dt):
        self.seen = []
        self.inputs = (Port("u", 1, params["unit"]),)
        self.outputs = (Port("y", 1, params["unit"]),)

    def step(self, t, inputs):
        self.seen.append(float(inputs["u"]))
        return {"y": inputs["u"]}


class FailAt(Controller):
    """Raises RuntimeError at time t_fail (to test interrupted traces)."""

    parameters = (Param("t_fail", 0.5, "s"),)

    def reset(self, params, *, dt):
        self.t_fail = float(params["t_fail"])
        self.outputs = (Port("y", 1, "N"),)

    def step(self, t, inputs):
        if t >= self.t_fail:
            raise RuntimeError("controller failed on purpose")
        return {"y": 0.0}


class Sleepy(Controller):
    """Sleeps `sleep` seconds per step (to have a run to kill mid-way)."""

    parameters = (Param("sleep", 0.001, "s"),)

    def reset(self, params, *, dt):
        import time

        self._sleep = time.sleep
        self.s = float(params["sleep"])
        self.outputs = (Port("y", 1, "N"),)

    def step(self, t, inputs):
        self._sleep(self.s)
        return {"y": 0.0}


class Busy(Controller):
    """Keeps its CPU busy `busy` seconds per step (a controller too slow for its step)."""

    parameters = (Param("busy", 0.001, "s"),)

    def reset(self, params, *, dt):
        import time

        self._clock = time.perf_counter
        self.busy = float(params["busy"])
        self.outputs = (Port("y", 1, "N"),)

    def step(self, t, inputs):
        end = self._clock() + self.busy
        while self._clock() < end:
            pass
        return {"y": 0.0}


class CrashAt(Controller):
    """Reads address 0 once t reaches t_crash, or in its reset with in_reset (SIGSEGV): a controller
    whose C code has a bug."""

    parameters = (Param("t_crash", 0.5, "s"), Param("in_reset", False))

    def reset(self, params, *, dt):
        if params["in_reset"]:
            import ctypes

            ctypes.string_at(0)
        self.t_crash = float(params["t_crash"])
        self.outputs = (Port("y", 1, "N"),)

    def step(self, t, inputs):
        if t >= self.t_crash:
            import ctypes

            ctypes.string_at(0)
        return {"y": 0.0}


class MemorySnapshots(Controller):
    """Takes tracemalloc snapshots at the given steps (for the allocation test)."""

    parameters = (Param("at_steps", (1000, 10000)),)
    snapshots: dict = {}

    def reset(self, params, *, dt):
        self.at = {int(round(k)) for k in params["at_steps"]}
        self.dt = dt
        self.k = 0
        self.outputs = (Port("y", 1, "N"),)
        MemorySnapshots.snapshots = {}

    def step(self, t, inputs):
        if self.k in self.at:
            import tracemalloc

            MemorySnapshots.snapshots[self.k] = tracemalloc.take_snapshot()
        self.k += 1
        return {"y": 0.0}


class StallAt(Controller):
    """Passes u through, but hangs (sleeps) once t reaches t_stall: an alive but stuck peer.

    With `marker` (a path), it writes that file as it starts to hang, so a test can wait
    for the stall itself instead of a fixed time.
    """

    parameters = (Param("t_stall", 0.5, "s"), Param("unit", "N"), Param("marker", ""))

    def reset(self, params, *, dt):
        self.t_stall = float(params["t_stall"])
        self.marker = str(params["marker"])
        self.inputs = (Port("u", 1, params["unit"]),)
        self.outputs = (Port("y", 1, params["unit"]),)

    def step(self, t, inputs):
        if t >= self.t_stall:
            import time

            if self.marker:
                with open(self.marker, "w") as f:
                    f.write(f"stalled at t = {t}\n")
            time.sleep(3600)
        return {"y": inputs["u"]}


class SlowStart(Controller):
    """y = y0 + k u, but its first step takes `first_step_s` of wall time: a peer that starts late."""

    parameters = (Param("y0", 1.0, "N"), Param("k", -10.0), Param("first_step_s", 0.5, "s"))

    def reset(self, params, *, dt):
        self.y0, self.k, self.first = float(params["y0"]), float(params["k"]), float(params["first_step_s"])
        self.inputs = (Port("u", 1, "m"),)
        self.outputs = (Port("y", 1, "N"),)

    def step(self, t, inputs):
        if self.first:
            import time

            time.sleep(self.first)
            self.first = 0.0
        return {"y": self.y0 + self.k * inputs["u"]}


class OneElementArray(Controller):
    """y = [k t] as a 1-element array for a size-1 port (a float or a 1-element array are both accepted)."""

    parameters = (Param("k", 1.0),)

    def reset(self, params, *, dt):
        import numpy as np

        self.k, self._np = float(params["k"]), np
        self.outputs = (Port("y", 1, ""),)

    def step(self, t, inputs):
        return {"y": self._np.array([self.k * t])}


class OutputForms(Controller):
    """y = k and v = (k, k + 1, k + 2) at step k, each step in another of the forms a port accepts.

    The forms, in turn: a float, an int, np.float64 and a 1-element array for `y`; a float64
    array, a strided view of one, a list, a tuple, a float32 array and an int array for `v`.
    From `bad_from` seconds on (default never) `v` is missing from the result.
    """

    parameters = (Param("bad_from", 1e300),)

    def reset(self, params, *, dt):
        import numpy as np

        self.np, self.dt, self.bad_from = np, dt, float(params["bad_from"])
        self.outputs = (Port("y", 1, ""), Port("v", 3, ""))
        self.grid = np.zeros((3, 2))

    def step(self, t, inputs):
        np = self.np
        k = round(t / self.dt)
        y = [float(k), int(k), np.float64(k), np.array([float(k)])][k % 4]
        values = [k, k + 1.0, k + 2.0]
        self.grid[:, 1] = values
        v = [np.array(values), self.grid[:, 1], list(values), tuple(values), np.array(values, dtype=np.float32),
             np.array(values, dtype=np.int64)][k % 6]
        return {"y": y} if t >= self.bad_from else {"y": y, "v": v}


class Renamed(Controller):
    """y = k u on ports named by the parameters (any text an FMU variable may be named)."""

    parameters = (Param("k", 1.0), Param("u_name", "u"), Param("y_name", "y"))

    def reset(self, params, *, dt):
        self.k, self.u_name, self.y_name = float(params["k"]), str(params["u_name"]), str(params["y_name"])
        self.inputs = (Port(self.u_name, 1, ""),)
        self.outputs = (Port(self.y_name, 1, ""),)

    def step(self, t, inputs):
        return {self.y_name: self.k * inputs[self.u_name]}
