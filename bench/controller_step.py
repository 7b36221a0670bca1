"""Cost of one opspace and one aob step, the fast step against its straightforward reference.

    python bench/controller_step.py [--steps 3000] [--repeat 5]

Builds each case's controller (controllers.opspace.OpSpace, controllers.aob.AOB) and its
reference (tests/reference_controllers.py) with the parameters of the scenarios' controllers
(seed001_teleop_trocar's ops, tm, ts and aob, seed001_paper_rig's ops with the null robot's AOB,
seed000's puma ops, seed000_puma_adaptation's aob with its stiffness adaptation), feeds both the same precomputed inputs (a smooth path through a random
state; for the aob in its first steps, the Kalman recursion running, and after it settled), and
prints us per step, the best of --repeat timed blocks of --steps steps, and the ratio
reference / fast.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from controllers.aob import AOB  # noqa: E402
from controllers.opspace import OpSpace  # noqa: E402
from controllers.teleop import TeleopMaster, TeleopSlave  # noqa: E402
from reference_controllers import RefAOB, RefOpSpace, RefTeleopMaster, RefTeleopSlave  # noqa: E402

TROCAR = {"model": "d2m2", "command": "f_star", "gravity": False, "trocar": [0.438791281, 0.0, 0.1],
          "instrument_base": [0.0, 0.0, 0.4]}
OPSPACE = {
    "ops seed001 trocar": TROCAR,
    "ops seed001 paper rig (null aob, projected)": {**TROCAR, "null_control": "aob", "null_inertia": "projected",
                                                    "inertia_scale": [1.15, 0.85, 1.2, 0.9, 1.1]},
    "ops seed000 puma": {"model": "puma560", "command": "f_star", "use_f_hat": True, "gravity": True},
}
AOB_CASES = {
    "aob seed001 (3 axes, online)": ({"axes": 3, "Ks": 300.0, "K2": 5.0, "tau": 0.05, "Td": 0.0035, "Q11": 1e-9,
                                      "Qii": 1e-12, "Qp": 1e-3, "R": 100.0, "f_d_input": True}, 7e-4),
    "aob seed000 (1 axis)": ({"axes": 1, "Ks": 100.0, "K2": 20.0, "tau": 0.05, "Td": 0.006, "Q11": 1e-9,
                              "Qii": 1e-9, "Qp": 1e-2, "R": 1e-3, "f_d": 1.0}, 2e-3),
    # seed000_puma_adaptation's: the x axis on a 6000 N/m desk, the others in free space
    "aob seed000 adaptation (3 axes)": ({"axes": 3, "Ks": 100.0, "K2": 80.0, "tau": 0.075, "Td": 0.006,
                                         "Q11": 1e-9, "Qii": 1e-12, "Qp": 1e-3, "R": 85.0,
                                         "f_d": [1.0, 0.0, 0.0], "adapt": True}, 2e-3),
}


# seed001_teleop_trocar's tm and ts (Kv = 1000 N/m, beta_p = 0.7, beta_f = 0.5, 3 axes)
TELEOP = {
    "tm seed001 (3 axes)": (TeleopMaster, RefTeleopMaster, {"n": 3, "Kv": 1000.0, "beta_p": 0.7, "beta_f": 0.5}),
    "ts seed001 (3 axes)": (TeleopSlave, RefTeleopSlave, {"n": 3, "Kv": 1000.0, "beta_p": 0.7}),
}


def _best(ctrl, inputs: list[dict], repeat: int) -> float:
    """us per step, best of `repeat` passes over `inputs`."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k, ins in enumerate(inputs):
            ctrl.step(k * 1e-3, ins)
        best = min(best, (time.perf_counter() - t0) / len(inputs))
    return best * 1e6


def _opspace_inputs(model, params: dict, steps: int) -> list[dict]:
    rng = np.random.default_rng(0)
    q0 = pin.neutral(model) + rng.uniform(-0.3, 0.3, model.nq)
    out = []
    for k in range(steps):
        ins = {"q": q0 + 0.1 * np.sin(0.01 * k + np.arange(model.nq)), "qd": rng.normal(size=model.nv),
               "f_star": rng.normal(size=3)}
        if params.get("use_f_hat"):
            ins["f_hat"] = rng.normal(size=3)
        out.append(ins)
    return out


def _aob_inputs(ctrl, steps: int) -> list[dict]:
    rng = np.random.default_rng(1)
    n = ctrl.n
    names = [p.name for p in ctrl.inputs]
    value = (lambda v: float(v[0])) if n == 1 else (lambda v: v)
    out = [{m: value(rng.normal(size=n)) for m in names} for _ in range(steps)]
    if ctrl.adapt:  # x in contact with a 6000 N/m wall 1e-4 m deep (about 1 mm of motion), f its force
        for k, ins in enumerate(out):
            x = np.zeros(n)
            x[0] = 1e-4 + 1e-4 * np.sin(0.01 * k)
            ins["x"], ins["f"] = value(x), value(6000.0 * x + 0.01 * rng.normal(size=n))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"{'step':46s} {'fast us':>8s} {'ref us':>8s} {'ref/fast':>8s}")
    for name, params in OPSPACE.items():
        times = []
        for cls in (OpSpace, RefOpSpace):
            ctrl = cls()
            ctrl.reset(params, dt=7e-4)
            times.append(_best(ctrl, _opspace_inputs(ctrl.model, params, args.steps), args.repeat))
        print(f"{name:46s} {times[0]:8.1f} {times[1]:8.1f} {times[1] / times[0]:8.2f}")
    for name, (cls, ref_cls, params) in TELEOP.items():
        times = []
        for c in (cls, ref_cls):
            ctrl = c()
            ctrl.reset(params, dt=7e-4)
            rng = np.random.default_rng(2)
            inputs = [{p.name: rng.normal(size=3) for p in ctrl.inputs} for _ in range(args.steps)]
            times.append(_best(ctrl, inputs, args.repeat))
        print(f"{name:46s} {times[0]:8.1f} {times[1]:8.1f} {times[1] / times[0]:8.2f}")
    for name, (params, dt) in AOB_CASES.items():
        for settled in (False, True):
            times = []
            for cls in (AOB, RefAOB):
                ctrl = cls()
                ctrl.reset(params, dt=dt)
                inputs = _aob_inputs(ctrl, args.steps)
                if settled:  # past the Kalman recursion's convergence (seed001's: 4 189 steps)
                    for k in range(5000):
                        ctrl.step(k * dt, inputs[k % len(inputs)])
                    times.append(_best(ctrl, inputs, args.repeat))
                else:  # the first steps after reset, the recursion running (a fresh controller per block)
                    best = float("inf")
                    for _ in range(args.repeat):
                        ctrl.reset(params, dt=dt)
                        best = min(best, _best(ctrl, inputs, 1))
                    times.append(best)
            label = f"{name}, {'settled' if settled else 'first steps'}"
            print(f"{label:46s} {times[0]:8.1f} {times[1]:8.1f} {times[1] / times[0]:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
