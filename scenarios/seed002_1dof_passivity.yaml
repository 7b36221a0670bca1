# Seed 002, Section III: the one-DOF admittance of Fig. 3 (law 13 on the PD position loop
# of eq. 7) pushed, then eased off, for the passivity argument: with the storage function
#   V = 1/2 M x'^2 + 1/2 (Md - M) x_d'^2 + 1/2 P (x - x_d)^2 + 1/2 Kd (x_d - x0)^2,
#   dV/dt = -Dd x_d'^2 - D (x' - x_d')^2 + x' F_ext,
# the energy a user puts in, E(t) = integral of F_ext x' dt, is at least V(t) - V(0) >= 0
# from rest. tests/test_seed002_scenarios.py computes V from the trace and checks the
# balance; the report shows E's lowest value.
#   cosim run scenarios/seed002_1dof_passivity.yaml
# Plant: mass1d, whose F_b is eq. 9's F_ext - M x'' (= -F, eq. 10).
# Numbers: the paper's one-DOF section has none. M = 2 kg (below Md, eq. 12); Md, Dd, Kd are
# Table III's x axis; P = 5000 N/m as set L's first joint; D = 150 N s/m (damping ratio
# D / (2 sqrt(P M)) = 0.75 on the position loop). The force: +1 N at 0.5 s, 0.5 N at 2 s
# (the user gives way: the springs push back and energy flows out to the user), 0 at 3.5 s.
name: seed002_1dof_passivity
description: seed 002 Section III, one-DOF admittance (law 13) pushed then eased off, passivity check
run:
  stop_time: 5.0
  step: 0.001
  seed: 0
  limits: {mass.x: 10.0}
plants:
  - name: mass
    fmu: mass1d
    parameters: {M: 2.0, x0: 0.0}
controllers:
  - name: adm
    type: admittance
    period: 1
    parameters: {M: 2.0, Md: 5.0, Dd: 31.3, Kd: 100.0, P: 5000.0, D: 150.0, x0: 0.0, corrected: false}
connections:
  - {from: mass.x, to: adm.x}
  - {from: mass.v, to: adm.v}
  - {from: mass.F_b, to: adm.F_b}
  - {from: adm.F, to: mass.F}
events:
  - {at: 0.5, set: {mass.F_ext: 1.0}}
  - {at: 2.0, set: {mass.F_ext: 0.5}}
  - {at: 3.5, set: {mass.F_ext: 0.0}}
record:
  path: traces/seed002_1dof_passivity.mcap
metrics:
  - {name: port, kind: passivity, force: mass.F_ext, velocity: mass.v}   # E(t) = dt sum F_ext v
report:
  paper: seed 002
  title: "Section III: the one-DOF admittance pushed, then eased off (passivity)"
  notes: ../docs/reproduction/notes/seed002.md
  short: {run.stop_time: 2.5}
  claims:
    - claim: "the closed loop is passive from F_ext to x' (storage function of Section III): the energy put in never goes below zero"
      metric: port energy_min
      tolerance: {min: -1.0e-6}
      why: "1 uJ is rounding against the 5 mJ the springs store at 1 N; a loop that generated energy would give back more than it got once the force reverses"
    - claim: "eq. 9 = eq. 10: the base force is F_ext - M x'' and the actuator's reaction -F"
      test: "tests/test_seed002_scenarios.py::test_eq9_equals_eq10_on_the_one_dof_model (to 1e-9 N; on the planar arm: test_eq9_equals_eq10_on_the_robot_fmu)"
    - claim: "the energy balance dV/dt = -Dd x_d'^2 - D (x' - x_d')^2 + x' F_ext holds along the run"
      test: "tests/test_seed002_scenarios.py::test_passivity_storage_function_one_dof (V and the dissipation from the trace; the balance to 2 % of the energy put in)"
  figures:
    - signals: [mass.x, adm.x_d, mass.F_ext]
      caption: "No figure of the paper: the one-DOF model of Section III, pushed with 1 N, then 0.5 N (the springs push back: energy flows out), then released; x lags its set-point x_d by the position loop's compliance 1/P."
