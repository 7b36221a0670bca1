# Seed 001: teleoperated D2M2 with the trocar constraint (Fig. 3-5, Section V).
#   cosim run scenarios/seed001_teleop_trocar.yaml
#   cosim run scenarios/seed001_teleop_trocar.yaml --set connections[0].delay=0.035 --set connections[1].delay=0.035
# Master station: the haptic FMU (Phantom-class device) held by its built-in human
# arm, whose intent is a 3 cm circle in the device's x-y plane every 4 s; `tm`
# feeds back -beta_f Kv (beta_p x_m - x_s). Slave station: `ts` turns the virtual
# coupling into the force reference f_i,t = Kv (beta_p x_m - x_s) (Fig. 3) that
# the AOB force loop tracks (Kv = 1000 N/m, beta_p = 0.7, beta_f = 0.5, Section V);
# `aob` runs one AOB-1 per Cartesian axis with Table I's task parameters and
# gives ops its command f*_t = u - K2 Xdot (eq. 40); `ops` is the operational-
# space control of the instrument tip (eq. 3-12, 40) with the null-space robot
# that keeps the instrument on the trocar (eq. 41-49, tau_null = 3.5 ms).
# h = 0.7 ms; Td = 5h = 3.5 ms (eq. 1) is the delay on the links from the robot
# and the force sensor to the aob (the slave's own force loop). The master-slave
# network is a separate delay on the two links dev.p -> ts.x_m and robot.p -> tm.x_s
# (connections 0 and 1): default 5.6 ms (8 steps) each way, our choice, the 5 ms of
# scenarios/teleop_1dof.yaml rounded up to the step grid (the paper's UDP link on a LAN is
# not quantified); sweep it with --set connections[0].delay=... --set connections[1].delay=...
# Departures from the paper (docs/reproduction/notes.md): the null-space
# robot uses opspace's critically damped PD (tau_null = 3.5 ms), not an AOB; the
# AOB's force estimate is not added to the task command (use_f_hat: false):
# in free space it is no real force, and added on this d2m2 model (task inertia
# about 0.03 kg in x, y) it diverges within 0.4 s. The plant's gravity is off
# (g = 0), standing in for the D2M2's mechanical compensation (Section II-A).
# The sensed force: surface 1 of `env`, a wall beyond the motion, inactive
# (n_surfaces: 0: free space, the paper's experiment); its normal force feeds
# aob.f[1], the other two force inputs are 0.
name: seed001_teleop_trocar
description: seed 001 haptic teleoperation of the D2M2 with AOB task control and the trocar null-space robot
run:
  stop_time: 8.4       # two circles (12000 steps)
  step: 0.0007         # h = 0.7 ms (Section II)
  seed: 0
  limits: {"ts.f": 50.0}
plants:
  - name: dev
    fmu: haptic
    parameters:
      intent: 2                 # circle
      plane: 0                  # x-y
      radius: 0.03              # m
      period: 4.0               # s
      # beta_p (center + radius x) = the tool tip's start, so the coupling starts at rest
      center: [0.596844687, 0.0, -0.142857143]
      ws_center: [0.596844687, 0.0, -0.142857143]
  - name: robot
    fmu: robot
    build: {model: d2m2}
    # tip at (0.4388, 0, -0.1) m, instrument vertical
    parameters: {q0: [0.0, -0.5, 1.0, 0.0, 0.0], g: [0.0, 0.0, 0.0]}
  - name: env
    fmu: contact
    parameters: {n_surfaces: 0, s1_point: [0.5, 0.0, 0.0], s1_normal: [-1.0, 0.0, 0.0], s1_preset: 1}
controllers:
  - name: tm
    type: teleop_master
    period: 1
    parameters: {n: 3, Kv: 1000.0, beta_p: 0.7, beta_f: 0.5}
  - name: ts
    type: teleop_slave
    period: 1
    parameters: {n: 3, Kv: 1000.0, beta_p: 0.7}
  - name: aob
    type: aob
    period: 1
    parameters:
      axes: 3
      Ks: 300.0      # N/m, Ks,n (Table I)
      K2: 5.0        # Table I (printed in N.s/m; 1/s on the unit-mass axis)
      tau: 0.05      # s, Table I tau_d
      Td: 0.0035     # s, 5h (eq. 1): the delay on the links below
      Q11: 1.0e-9    # Table I
      Qii: 1.0e-12   # Table I
      Qp: 1.0e-3     # Table I Q_8,8
      R: 100.0       # Table I
      kalman: online
      f_d_input: true
  - name: ops
    type: opspace
    period: 1
    parameters:
      model: d2m2
      command: f_star
      use_f_hat: false
      gravity: false
      trocar: [0.438791281, 0.0, 0.1]     # 0.20 m above the tip, on the instrument (our choice)
      instrument_base: [0.0, 0.0, 0.4]    # P_init: the 0.40 m instrument's top (Fig. 1)
      tau_null: 0.0035                    # s, Table I
      null_axes: [0, 1]
connections:
  # the master-slave network (connections 0 and 1): 8 steps = 5.6 ms each way by default
  - {from: dev.p, to: ts.x_m, delay: 0.0056}
  - {from: robot.p, to: tm.x_s, delay: 0.0056}
  # master station
  - {from: dev.p, to: tm.x_m}
  - {from: tm.F, to: dev.F_fb}
  # slave station
  - {from: robot.p, to: ts.x_s}
  - {from: robot.v, to: ts.v_s}
  - {from: ts.f, to: aob.f_d}
  # the slave's own force loop: Td = 5h from robot and sensor to the AOB
  - {from: "env.f_n[1]", to: "aob.f[1]", delay: 0.0035}
  - {from: robot.v, to: aob.v, delay: 0.0035}
  - {from: robot.p, to: aob.x, delay: 0.0035}
  - {from: aob.a, to: ops.f_star}
  - {from: robot.q, to: ops.q}
  - {from: robot.qd, to: ops.qd}
  - {from: ops.tau, to: robot.tau}
  - {from: robot.p, to: env.p}
  - {from: robot.v, to: env.v}
  - {from: env.F, to: robot.F_ext}
stations:
  master: [dev, tm]
  slave: [robot, env, ts, aob, ops]
record:
  path: traces/seed001_teleop_trocar.mcap
