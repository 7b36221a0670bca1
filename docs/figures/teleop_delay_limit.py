"""teleop_1dof's analytic delay limit: the one-way delay at which its force-reflection loop loses stability.

    python docs/figures/teleop_delay_limit.py            # prints the limit in s (free motion)

The slave computes the coupling force f = Kv (beta_p x_m - x_s) from the x_m it receives
and sends it back; the master feels -beta_f f as it arrives. In free motion the loop over
the round trip is L(s) e^{-2sT} with

    L = beta_f beta_p Kv (P_s - Kv) / (P_s P_m),  P_s = m_s s^2 + B_s s + Kv,  P_m = m_m s^2 + D_h s + K_h

(docs/reproduction/notes.md, "teleop_1dof and the delay it tolerates"). At a gain crossover w_c
of L, a delay adds the phase -2 w_c T, so the loop reaches -180 deg when 2 T = PM / w_c
(PM the phase margin there, taken in [0, 360) deg); the limit is the smallest such T over
the crossovers. The parameters are read from scenarios/teleop_1dof.yaml (its plants'
masses, the hand's K_h and D_h, the couplings' Kv, beta_p, B_s, beta_f, defaults where
the file leaves them out); the margins are python-control's `stability_margins`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "teleop_1dof.yaml"


def delay_limit(scenario_path: str | Path = SCENARIO) -> tuple[float, float, float]:
    """(T, w_c, PM): the smallest destabilising one-way delay (s), its crossover (rad/s) and margin (deg)."""
    import control

    from cosim.controller import resolve_controller
    from cosim.scenario import load_scenario

    sc = load_scenario(str(scenario_path))

    def params(name: str) -> dict:
        spec = next(c for c in sc.controllers if c.name == name)
        return {**{p.name: p.default for p in resolve_controller(spec.type).parameters}, **spec.params()}

    mass = {p.name: float(p.params()["M"]) for p in sc.plants if p.name in ("master", "slave")}
    hand, slave, master = params("hand"), params("coupling_s"), params("coupling_m")
    Kv, bp, bf = float(slave["Kv"]), float(slave["beta_p"]), float(master["beta_f"])
    s = control.tf("s")
    P_s = mass["slave"] * s ** 2 + float(slave["B_s"]) * s + Kv
    P_m = mass["master"] * s ** 2 + float(hand["D_h"]) * s + float(hand["K_h"])
    _, pm, _, _, wc, _ = control.stability_margins(bf * bp * Kv * (P_s - Kv) / (P_s * P_m), returnall=True)
    delays = [(np.radians(np.mod(p, 360.0)) / (2.0 * w), w, float(np.mod(p, 360.0))) for p, w in zip(pm, wc)]
    return min(delays)


if __name__ == "__main__":
    T, w, pm = delay_limit(sys.argv[1] if len(sys.argv) > 1 else SCENARIO)
    print(f"{T:.6f}")
    print(f"# {1e3 * T:.2f} ms each way: |L| = 1 at {w:.1f} rad/s, phase margin {pm:.1f} deg", file=sys.stderr)
