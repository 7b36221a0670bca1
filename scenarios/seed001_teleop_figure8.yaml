# Seed 001 with a figure-eight intent in the device's y-z plane instead of the
# x-y circle, so that the task's z axis (the D2M2's prismatic column) moves too
# (the paper's Fig. 6 motions are three-dimensional; the haptic FMU's intents are
# planar, so the two scenarios together cover x, y and z):
#   cosim run scenarios/seed001_teleop_figure8.yaml
# Everything else is scenarios/seed001_teleop_trocar.yaml (read its header): h = 0.7 ms,
# Td = 5h on the links into the aob, Table I AOB design, Kv = 1000 N/m, beta_p = 0.7,
# beta_f = 0.5, a 5.6 ms master-slave delay each way (connections 0 and 1).
name: seed001_teleop_figure8
description: seed 001 haptic teleoperation of the D2M2, figure-eight in y-z, AOB task control, trocar null-space robot
run:
  stop_time: 8.4       # two figure-eights (12000 steps)
  step: 0.0007         # h = 0.7 ms (Section II)
  seed: 0
  limits: {"ts.f": 50.0}
plants:
  - name: dev
    fmu: haptic
    parameters:
      intent: 3                 # figure-eight: 3 cm sin(wt) along y, 1.5 cm sin(2wt) along z
      plane: 1                  # y-z
      radius: 0.03              # m
      period: 4.0               # s
      # beta_p center = the tool tip's start (the figure-eight starts at its centre)
      center: [0.626844687, 0.0, -0.142857143]
      ws_center: [0.626844687, 0.0, -0.142857143]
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
  path: traces/seed001_teleop_figure8.mcap
