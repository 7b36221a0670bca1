"""Cost of one robot FMU step and of one forward-dynamics evaluation inside it.

Run:  python bench/robot_step.py [--model puma560] [--step 1e-3] [--steps 20000] [--repeat 5]

Measures, in one run, on the robot FMU of --model (default puma560) with a
--step macro step (default 1 ms) and fmpy's raw ctypes functions (the FMU's fmi2DoStep / fmi2SetReal / fmi2GetReal
called directly, no fmpy wrappers in the loop):

- us per doStep with substeps = 1 (t1) and with substeps = 100 (t100);
- us per set tau[1..6] + doStep + get q, qd, F_base (what an orchestrator does);
- the cost of one ABA evaluation inside the FMU: (t100 - t1) / 99 / 4, since
  each RK4 sub-step evaluates the dynamics 4 times (it also carries the RK4
  vector updates, so it is an upper bound on the ABA alone);
- one `pin.aba(model, data, q, v, tau)` call from Python (preallocated arrays);

and prints the ratio FMU evaluation / pinocchio call (target: <= 1). Each
figure is the best of --repeat timed blocks, to keep other load on the machine
out of it.
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this tree's cosim and fmus/ (a worktree's, for a paired before/after)

from cosim.build import build_fmu  # noqa: E402
from cosim.models import load_model  # noqa: E402

def _instance(built, substeps: int, nj: int):
    md = read_model_description(str(built.unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built.unzipdir), modelIdentifier="robot", instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setInteger([vr["substeps"]], [substeps])
    fmu.setReal([vr[f"q0[{k}]"] for k in range(1, nj + 1)], [0.1, -0.4, 0.6, 0.2, 0.5, -0.3][:nj])
    fmu.exitInitializationMode()
    return fmu, vr


def _best(fn, n: int, repeat: int) -> float:
    """Best over `repeat` blocks of the mean seconds per call of fn(k) for k in range(n)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in range(n):
            fn(k)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="puma560", help="a built-in robot model (cosim.models.MODELS)")
    ap.add_argument("--step", type=float, default=1e-3, help="macro step, s")
    ap.add_argument("--steps", type=int, default=20000, help="steps per timed block with substeps = 1")
    ap.add_argument("--repeat", type=int, default=5, help="timed blocks; the best is reported")
    args = ap.parse_args()

    H = args.step
    model = load_model(args.model)
    nj = model.nq
    built = build_fmu("robot", options={"model": args.model})
    do_step = None
    results = {}
    for substeps, n in ((1, args.steps), (100, max(args.steps // 50, 100))):
        fmu, vr = _instance(built, substeps, nj)
        dll, comp = fmu.dll, fmu.component
        do_step = dll.fmi2DoStep
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        do_step.restype = ctypes.c_int
        step_counter = [0]

        def step(_k, do_step=do_step, comp=comp, counter=step_counter):
            do_step(comp, counter[0] * H, H, 1)
            counter[0] += 1

        results[substeps] = _best(step, n, args.repeat)
        if substeps == 1:
            set_real, get_real = dll.fmi2SetReal, dll.fmi2GetReal
            for f in (set_real, get_real):
                f.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                              ctypes.POINTER(ctypes.c_double)]
                f.restype = ctypes.c_int
            tau_vr = (ctypes.c_uint * nj)(*[vr[f"tau[{k}]"] for k in range(1, nj + 1)])
            out_names = [f"{v}[{k}]" for v in ("q", "qd") for k in range(1, nj + 1)] + [f"F_base[{k}]" for k in range(1, 7)]
            out_vr = (ctypes.c_uint * len(out_names))(*[vr[x] for x in out_names])
            tau = (ctypes.c_double * nj)()  # zero torque: a conservative free swing stays bounded
            out = (ctypes.c_double * len(out_names))()

            def cycle(_k, comp=comp, counter=step_counter):
                set_real(comp, tau_vr, nj, tau)
                do_step(comp, counter[0] * H, H, 1)
                counter[0] += 1
                get_real(comp, out_vr, len(out_names), out)

            results["cycle"] = _best(cycle, n, args.repeat)
        fmu.terminate()
        fmu.freeInstance()

    data = model.createData()
    q = np.array([0.1, -0.4, 0.6, 0.2, 0.5, -0.3][:nj])
    v = np.full(nj, 0.3)
    tau = np.zeros(nj)
    aba = pin.aba
    t_pin = _best(lambda _k: aba(model, data, q, v, tau), args.steps * 5, args.repeat)

    t1, t100 = results[1], results[100]
    t_eval = (t100 - t1) / 99 / 4  # RK4: 4 dynamics evaluations per sub-step
    print(f"robot FMU ({args.model}), h = {H * 1e3:g} ms, raw ctypes calls, best of {args.repeat}:")
    print(f"  doStep, substeps=1 (RK4, 4 ABA + outputs):   {t1 * 1e6:8.2f} us")
    print(f"  doStep, substeps=100:                        {t100 * 1e6:8.2f} us")
    print(f"  set tau + doStep + get q, qd, F_base:        {results['cycle'] * 1e6:8.2f} us")
    print(f"  one ABA evaluation in the FMU (t100-t1)/396: {t_eval * 1e6:8.3f} us")
    print(f"  one pin.aba call from Python:                {t_pin * 1e6:8.3f} us")
    print(f"  ratio FMU evaluation / pin.aba call:         {t_eval / t_pin:8.3f}  (target <= 1)")


if __name__ == "__main__":
    main()
