# Seed 001 as the paper's rig ran it (Section II, III-V; docs/seed001_rig.md):
#   cosim run scenarios/seed001_paper_rig.yaml                       (inline)
#   cosim run scenarios/seed001_paper_rig.yaml --set run.mode=lockstep (two stations over Zenoh, same trace)
#   cosim run scenarios/seed001_paper_rig.yaml --set run.mode=realtime (paced at h = 0.7 ms: numbers differ)
# Against scenarios/seed001_teleop_trocar.yaml (the easier experiment, kept for comparison):
# - the hand: `hand` (controllers.human, band-limited intent) moves all three axes with a
#   sum of 6 sines per axis, frequencies drawn log-uniformly in 0.2-1.0 Hz, phases from
#   seed 1, amplitudes ~1/f, 10 mm RMS per axis at the hand (7 mm at the slave), faded in
#   over 1 s: 22-25 mm/s RMS per axis, 41 mm/s RMS 3-D speed at the hand (29 mm/s at the
#   slave; our choice: the paper's Fig. 6 shows 3-D motions but its numbers are not in the text);
# - the Phantom: `dev` is the phantom FMU, three revolute joints with the published
#   Phantom Premium 1.5 kinematics (l1 = l2 = 0.215 m), the hand's force an input;
# - Td = 5h = 3.5 ms (eq. 1) on the slave's torque command ops.tau -> robot.tau: every
#   loop through the robot (the AOB force loop with its K2 term, eq. 13, the null robot,
#   the feedback linearisation) sees it, not only the observer's inputs;
# - the null robot: a position AOB per axis with Table I's null rows (Fig. 5), not a PD;
# - the controller's model is not the plant: body masses and inertias x (1.15, 0.85, 1.20,
#   0.90, 1.10) (10-20 % off, signs alternating: our choice), and the plant's joint friction
#   (Coulomb 1 N / 0.1 / 0.1 / 0.01 / 0.01 N.m, viscous 1 N.s/m / 0.05 / 0.05 / 0.005 /
#   0.005 N.m.s/rad) is unknown to the controller;
# - the force the AOB tracks is the wrist F/T sensor's (the robot FMU's F_wrist, Gaussian
#   noise 0.02 N per channel) quantised to 0.025 N and projected into the base frame (`fs`).
# Kept from the paper: h = 0.7 ms, Table I, Kv = 1000 N/m, beta_p = 0.7, beta_f = 0.5. The
# master-slave network: 5.6 ms each way (8 steps, connections 0 and 1), as in the trocar scenario.
name: seed001_paper_rig
description: seed 001 D2M2 teleoperation as the paper's rig ran it (3-D hand, Phantom 3-R, Td on the loop, null AOB, model error, friction, sensor noise)
run:
  stop_time: 9.8       # 14000 steps: 1 s fade-in, 8.8 s of motion
  step: 0.0007         # h = 0.7 ms (Section II)
  seed: 0
  limits: {"ts.f": 50.0}
plants:
  - name: dev
    fmu: phantom
    # beta_p origin = the tool tip's start, so the coupling starts at rest; q = 0 is the home pose
    parameters: {origin: [0.626844687, 0.0, -0.142857143]}
  - name: robot
    fmu: robot
    build: {model: d2m2}
    # tip at (0.4388, 0, -0.1) m, instrument vertical; gravity compensated mechanically (g = 0)
    parameters:
      q0: [0.0, -0.5, 1.0, 0.0, 0.0]
      g: [0.0, 0.0, 0.0]
      f_coulomb: [1.0, 0.1, 0.1, 0.01, 0.01]
      b_visc: [1.0, 0.05, 0.05, 0.005, 0.005]
      noise_force: 0.02
  - name: env
    fmu: contact
    parameters: {n_surfaces: 0, s1_point: [0.5, 0.0, 0.0], s1_normal: [-1.0, 0.0, 0.0], s1_preset: 1}
controllers:
  - name: hand
    type: human_arm
    period: 1
    parameters:
      n: 3
      K_h: 400.0                 # N/m (the haptic FMU's arm)
      D_h: 20.0                  # N.s/m
      center: [0.626844687, 0.0, -0.142857143]
      multisine_rms: [0.01, 0.01, 0.01]
      band: [0.2, 1.0]
      components: 6
      seed: 1
      fade_in: 1.0
  - name: tm
    type: teleop_master
    period: 1
    parameters: {n: 3, Kv: 1000.0, beta_p: 0.7, beta_f: 0.5}
  - name: ts
    type: teleop_slave
    period: 1
    parameters: {n: 3, Kv: 1000.0, beta_p: 0.7}
  - name: fs
    type: controllers.opspace:WristForceSensor
    period: 1
    parameters: {resolution: 0.025}
  - name: aob
    type: aob
    period: 1
    parameters:
      axes: 3
      Ks: 300.0      # N/m, Ks,n (Table I)
      K2: 5.0        # Table I
      tau: 0.05      # s, Table I tau_d
      Td: 0.0035     # s, 5h (eq. 1): the delay on ops.tau -> robot.tau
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
      null_axes: [0, 1]
      null_control: aob                   # Fig. 5, Table I's null rows:
      null_inertia: projected             # the reading under which eq. 44 holds (docs/seed001_rig.md)
      tau_null: 0.0035
      null_Td: 0.0035
      null_Q11: 0.7
      null_Qii: 1.0e-12
      null_Qp: 3500.0
      null_R: 100.0
      inertia_scale: [1.15, 0.85, 1.20, 0.90, 1.10]
connections:
  # the master-slave network (connections 0 and 1): 8 steps = 5.6 ms each way
  - {from: dev.p, to: ts.x_m, delay: 0.0056}
  - {from: robot.p, to: tm.x_s, delay: 0.0056}
  # master station: the hand holds the Phantom, which feeds back -beta_f Kv (beta_p x_m - x_s)
  - {from: dev.p, to: hand.x_m}
  - {from: dev.v, to: hand.v_m}
  - {from: hand.F, to: dev.F_h}
  - {from: dev.p, to: tm.x_m}
  - {from: tm.F, to: dev.F_fb}
  # slave station
  - {from: robot.p, to: ts.x_s}
  - {from: robot.v, to: ts.v_s}
  - {from: ts.f, to: aob.f_d}
  - {from: "robot.F_wrist[1]", to: "fs.F_wrist[1]"}
  - {from: "robot.F_wrist[2]", to: "fs.F_wrist[2]"}
  - {from: "robot.F_wrist[3]", to: "fs.F_wrist[3]"}
  - {from: robot.R, to: fs.R}
  - {from: fs.f, to: aob.f}
  - {from: robot.v, to: aob.v}
  - {from: robot.p, to: aob.x}
  - {from: aob.a, to: ops.f_star}
  - {from: robot.q, to: ops.q}
  - {from: robot.qd, to: ops.qd}
  # Td = 5h (eq. 1) on the whole slave loop: the torque reaches the motors 3.5 ms late
  - {from: ops.tau, to: robot.tau, delay: 0.0035}
  - {from: robot.p, to: env.p}
  - {from: robot.v, to: env.v}
  - {from: env.F, to: robot.F_ext}
stations:
  master: [dev, hand, tm]
  slave: [robot, env, ts, fs, aob, ops]
# what a run is judged by: eq. 50's RMS task errors (beta_p x_m as the slave received it
# minus the tip, after the 1 s fade-in) and the mean d_tr (eq. 43)
metrics:
  - {name: track_x, kind: tracking, signal: "robot.p[1]", reference: "ts.x_ref[1]", from: 1.0}
  - {name: track_y, kind: tracking, signal: "robot.p[2]", reference: "ts.x_ref[2]", from: 1.0}
  - {name: track_z, kind: tracking, signal: "robot.p[3]", reference: "ts.x_ref[3]", from: 1.0}
  - {name: d_tr, kind: mean, signal: ops.d_tr, from: 1.0}
  - {name: growth, kind: growth, signal: "ts.f[1]", window: 2.0, cycles: 3, ratio: 2.0}
# what `cosim report` shows of it (docs/reproduction/README-format.md). The paper's values as
# printed (Section V, eq. 50: "0.87, 0.79 and 0.49" mm, "2.62 [mm]"; the OCR is unambiguous
# here); the tolerances are a factor 3 either way, why: below.
report:
  paper: seed 001
  title: "the paper's rig: 3-D hand, Phantom 3-R, Td = 5h on the loop, null-space AOB, model 10-20 % off, friction, noisy quantised sensor"
  notes: ../docs/seed001_rig.md
  short: {run.stop_time: 2.1}
  claims:
    - claim: "eq. 50: RMS task error in x, 0.87 mm"
      metric: track_x rms
      paper: 0.00087
      tolerance: {min: 0.00029, max: 0.00261}
      why: &order "the same order of magnitude (a factor 3 either way): the D2M2's link data and friction and the hand's motion are not in the paper, so ours are stand-ins (docs/seed001_rig.md); a closer match would be luck, not reproduction"
    - claim: "eq. 50: RMS task error in y, 0.79 mm"
      metric: track_y rms
      paper: 0.00079
      tolerance: {min: 0.000263, max: 0.00237}
      why: *order
    - claim: "eq. 50: RMS task error in z, 0.49 mm"
      metric: track_z rms
      paper: 0.00049
      tolerance: {min: 0.000163, max: 0.00147}
      why: *order
    - claim: "Section V: mean d_tr 2.62 mm (eq. 43)"
      metric: d_tr mean
      paper: 0.00262
      tolerance: {min: 0.000873, max: 0.00786}
      why: *order
    - claim: "Conclusions: null space position errors below 3 mm"
      metric: d_tr max
      tolerance: {max: 0.003}
      why: "the paper's bound"
    - claim: "Conclusions: tracking errors below 1 mm (the largest axis' RMS, x)"
      metric: track_x rms
      tolerance: {max: 0.001}
      why: "the paper's bound, read as the RMS errors of eq. 50"
    - claim: "master and slave as two stations over Zenoh at h = 0.7 ms (Section II): lockstep gives the inline run"
      test: "tests/test_seed001_scenarios.py::test_the_rig_in_lockstep_gives_the_inline_trace (every message bit for bit)"
  figures:
    - signals: ['robot.p[1]', 'robot.p[2]', 'robot.p[3]']
      caption: "Compare with Fig. 6 of the paper (3-D position tracking of the task robot): the tip's x, y, z under the band-limited hand; the paper's motion is a surgeon's, ours a sum of sines (docs/seed001_rig.md)"
    - signals: ['ops.d_tr']
      caption: "Compare with Fig. 7 of the paper (the shortest distance between the instrument and the trocar, d_tr): ours stays about 10 times below the paper's 2.62 mm mean"
record:
  path: traces/seed001_paper_rig.mcap
