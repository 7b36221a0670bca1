# Seed 002, one-DOF admittance control with a force/torque sensor at the base
# (Fig. 3): PD position loop (eq. 7) inside, admittance law (13) outside; set
# `corrected: true` for the corrected law (18). A 1 N external force step at
# t = 0.5 s; the steady state is eq. (17): x0 + F (Kd + P) / (Kd P) for (13),
# x0 + F / Kd for (18).
name: admittance_1dof
description: seed 002 one-DOF admittance control, 1 N force step
run:
  stop_time: 5.0
  step: 0.001
  algorithm: jacobi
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
    parameters:
      M: 2.0        # kg, the robot mass the controller assumes
      Md: 5.0       # kg
      Dd: 31.3      # N s/m
      Kd: 100.0     # N/m
      P: 5000.0     # N/m
      D: 150.0      # N s/m
      x0: 0.0       # m
      corrected: false
connections:
  - {from: mass.x, to: adm.x}
  - {from: mass.v, to: adm.v}
  - {from: mass.F_b, to: adm.F_b}
  - {from: adm.F, to: mass.F}
events:
  - {at: 0.5, set: {mass.F_ext: 1.0}}
record:
  path: traces/admittance_1dof.mcap
