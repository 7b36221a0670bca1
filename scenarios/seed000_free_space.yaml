# Seed 000 Section 6.1, free-space behaviour (eq. 44-46): the AOB of aob_margins.yaml (the
# adopted readings of docs/controllers_aob.md) with its 1 N set-point, but the unit-mass axis
# starts 0.52 m in front of the surface, so the measured force is 0 throughout.
#   cosim run scenarios/seed000_free_space.yaml
# The paper: with y_k = 0 the estimate x_r converges to the constant of eq. 44, the active
# state p decreases by the same amount every step (eq. 45), and the command
# u = r - L [x_r; p] (eq. 46) grows linearly with time, which the axis's velocity follows
# (a = u - K2 v: v' = u + f_hat - K2 v). Gains: steady, as eq. 44 assumes.
# tests/test_seed000_scenarios.py checks the run against eq. 44-46 computed in the test.
name: seed000_free_space
description: seed 000 AOB in free space (Section 6.1, eq. 44-46), 1 N desired force, no contact
run:
  stop_time: 1.0
  step: 0.002
  seed: 0
  limits: {axis.x: 1.0, "env.f_n[1]": 1.0e-9}   # any contact force would stop the run
plants:
  - name: axis
    fmu: mass1d
    parameters: {M: 1.0, x0: -0.5}   # 0.52 m in front of the surface: no contact in the run
  - name: env
    fmu: contact
    parameters: {n_surfaces: 1, s1_preset: 0, s1_K: 100.0, s1_D: 0.0, s1_mu: 0.0}
controllers:
  - name: aob
    type: aob
    period: 1
    parameters:
      Ks: 100.0      # N/m, nominal design stiffness Ks,n (Table 1, free space)
      K2: 80.0       # 1/s, velocity feedback of the unit-mass axis (eq. 11, see docs)
      tau: 0.075     # s, closed-loop time constant (settling ~ 5 tau = 0.375 s)
      Td: 0.006      # s, deadtime 3h (eq. 58)
      Q11: 1.0e-9    # N^2, force state (eq. 59)
      Qii: 1.0e-12   # other x_r states (eq. 59)
      Qp: 1.0e-3     # active state p (eq. 59, last entry read as 10^-3, see docs)
      R: 85.0        # N^2 (Section 8.1)
      kalman: steady # eq. 44-46 assume the steady Kalman gains ("K_k constant")
      f_d: 1.0       # N, desired force
      mass: 1.0      # kg, the axis inertia (unit mass)
connections:
  - {from: axis.x, to: "env.p[1]"}
  - {from: axis.v, to: "env.v[1]"}
  - {from: "env.f_n[1]", to: aob.f}
  - {from: axis.v, to: aob.v}
  - {from: axis.x, to: aob.x}
  - {from: aob.F, to: axis.F, delay: 0.006}
  - {from: "env.F[1]", to: axis.F_ext}
metrics:
  - {name: p_hat, kind: final, signal: aob.p_hat}
  - {name: velocity, kind: final, signal: axis.v}
report:
  paper: seed 000
  title: "Section 6.1: free-space motion (eq. 44-46)"
  short: {run.stop_time: 0.3}
  claims:
    - claim: "x_r converges to the constant of eq. 44, p decreases linearly (eq. 45): p_hat at 1 s"
      metric: p_hat value
      expected: {from: "eq. 44-45 with the design rebuilt in tests/test_seed000_scenarios.py (c2d, Ackermann by its polynomial, solve_discrete_are)", value: -1.1212979}
      tolerance: {rel: 1.0e-6}
      why: "the run computes the same linear recursion; 1e-6 covers rounding in the designs"
    - claim: "the Cartesian velocity follows the input, which changes linearly with time (eq. 46)"
      metric: velocity value
      why: "shown: its slope is checked against eq. 46 through the unit-mass axis in the test (0.1 %)"
  figures:
    - signals: [aob.p_hat, aob.u, axis.v]
      caption: "Compare with Section 6.1 of the paper: p falls and the command u and the velocity rise linearly once x_r has settled (no contact: the force stays 0)."
record:
  path: traces/seed000_free_space.mcap
