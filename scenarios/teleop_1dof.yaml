# One-DOF master/slave teleoperation through a virtual coupling (seed 001 Fig. 3 in one
# dimension). The master is a 0.2 kg mass held by a human-arm impedance whose intent is
# x_i(t) = 0.05 sin(2 pi 0.5 t) m; the slave is a 2 kg mass against a wall at x = 0.02 m
# (K = 3000 N/m, D = 5 N s/m). The slave is driven by F = Kv (beta_p x_m - x_s) - B_s v_s
# from the x_m it receives, and sends the coupling force f = Kv (beta_p x_m - x_s) back: the
# master feels -beta_f f as it arrives (force reflection, coupling_m's reflect: true).
# Master and slave are separate stations; the master-slave network delay (connections 0
# and 1) is 5 ms each way by default. The round trip closes a delayed loop that is stable
# up to 13.1 ms each way (free motion; 21 ms in contact), so a delay study shows it:
#   cosim run scenarios/teleop_1dof.yaml --set connections[0].delay=0.01 --set connections[1].delay=0.01
#   (stable)  ... delay=0.02 (diverges, exit status 3)
# With reflect: false and coupling_m fed x_m and the received x_s (seed 001 Fig. 3, the
# coupling computed at the master), it is stable for any delay (docs/reproduction/notes.md).
# The slave's own loop (its coupling controller, its mass, the wall) has no delay here.
name: teleop_1dof
run:
  stop_time: 10.0
  step: 0.001
  mode: inline          # or lockstep / realtime: master and slave in separate processes
  limits: {slave.x: 1.0, master.x: 1.0}
stations:
  master: [master, hand, coupling_m]
  slave: [slave, coupling_s, wall]
plants:
  - name: master
    fmu: mass1d
    parameters: {M: 0.2}
  - name: slave
    fmu: mass1d
    parameters: {M: 2.0}
  - name: wall
    fmu: contact
    parameters: {n_surfaces: 1, s1_preset: 0, s1_K: 3000.0, s1_D: 5.0, s1_point: [0.02, 0.0, 0.0],
                 s1_normal: [-1.0, 0.0, 0.0]}
controllers:
  - name: hand
    type: human_arm
    parameters: {K_h: 200.0, D_h: 8.0, amplitude: 0.05, frequency: 0.5}
  - name: coupling_m
    type: teleop_master
    parameters: {beta_f: 0.5, reflect: true}   # feels the slave's f as it arrives
  - name: coupling_s
    type: teleop_slave
    parameters: {Kv: 1000.0, beta_p: 0.7, B_s: 60.0}
connections:
  # the master-slave network, one connection per direction
  - {from: master.x, to: coupling_s.x_m, delay: 0.005}
  - {from: coupling_s.f, to: coupling_m.f_s, delay: 0.005}
  # master station
  - {from: master.x, to: hand.x_m}
  - {from: master.v, to: hand.v_m}
  - {from: hand.F, to: master.F}
  - {from: coupling_m.F, to: master.F_ext}
  # slave station
  - {from: slave.x, to: coupling_s.x_s}
  - {from: slave.v, to: coupling_s.v_s}
  - {from: coupling_s.F, to: slave.F}
  - {from: slave.x, to: "wall.p[1]"}
  - {from: slave.v, to: "wall.v[1]"}
  - {from: "wall.F[1]", to: slave.F_ext}
# what a run is judged by (docs/scenarios.md, metrics): the growth test makes a run past the
# delay limit 'unstable' (exit 3) though no bound is hit; the tracking error and the energy
# through the slave's port are the delay study's figures
metrics:
  - {name: growth, kind: growth, signal: master.x, window: 2.0, cycles: 3, ratio: 2.0}
  - {name: track, kind: tracking, signal: slave.x, reference: master.x}
  - {name: port, kind: passivity, force: coupling_s.f, velocity: slave.v}
record:
  path: traces/teleop_1dof.mcap
