# Quickstart: a 2 kg mass on a base force sensor under admittance control
# (seed 002, corrected law (18)), its force sensor read over a link with 2 ms
# of delay, and a 1 N push at t = 0.2 s. It settles at F / Kd = 1 cm.
#   cosim run scenarios/quickstart.yaml
#   cosim trace info traces/quickstart.mcap
name: quickstart
run:
  stop_time: 2.0
  step: 0.001
plants:
  - name: mass
    fmu: mass1d
    parameters: {M: 2.0}
controllers:
  - name: adm
    type: admittance
    parameters: {M: 2.0, Md: 5.0, Dd: 31.3, Kd: 100.0, P: 5000.0, D: 150.0, corrected: true}
connections:
  - {from: mass.x, to: adm.x}
  - {from: mass.v, to: adm.v}
  - {from: mass.F_b, to: adm.F_b, delay: 0.002}
  - {from: adm.F, to: mass.F}
events:
  - {at: 0.2, set: {mass.F_ext: 1.0}}
record:
  path: traces/quickstart.mcap
