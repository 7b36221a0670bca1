# Seed 000, the experiment behind "without adaptation the loop is unstable on the book and the
# desk" (Section 8.2, Fig. 4), on the robot. seed000_puma_mismatch.yaml holds the book and the
# desk; the LTF of eq. 57 says they are beyond the limit (dKs = 1124 N/m with the adopted
# readings). What differs is varied one thing at a time (docs/seed000_aob.md):
#   - dead time on the contact path (Td on env.F -> robot.F_ext): the desk still converges;
#   - the Kalman gains (steady instead of online from P0 = Q): the desk still converges;
#   - contact damping (s1_D = 20 N s/m): converges;
#   - THIS FILE: the contact force the robot feels cancelled by the force sensor's reading
#     (undelayed) instead of the AOB's estimate f_hat. Eq. 10 writes F_c = F_e_hat + ..., and the
#     analysis's plant (eq. 13) has that cancellation exact; the AOB's estimate is not the
#     measured force under a mismatch (Q11 = 1e-9: the force state trusts the 100 N/m model,
#     the mismatch goes into p), so in the shipped scenarios the uncancelled part of the spring
#     acts on the robot at once and stiffens the loop. With the sensor's reading the loop goes
#     unstable between Ks = 1300 and 1400 N/m (the model: 1224 N/m), so the book and the desk
#     bounce, as the paper says.
#   cosim run scenarios/seed000_puma_measured_cancel.yaml                 # the book: bounces
#   cosim run scenarios/seed000_puma_measured_cancel.yaml --set plants.env.parameters.s1_preset=1   # sponge: settles
# Otherwise seed000_puma_mismatch.yaml (robot, pose, AOB readings, Td = 3h links), steady gains.
name: seed000_puma_measured_cancel
description: seed 000 AOB on the PUMA 560, no adaptation, the contact force cancelled with the sensor reading (eq. 10)
run:
  stop_time: 3.0
  step: 0.002          # h = 2 ms (Section 8)
  seed: 0
  limits: {"env.f_n[1]": 100.0}
plants:
  - name: robot
    fmu: robot
    build: {model: puma560}
    # wrist centre at (0.3922, 0.1501, 0.5607) m; q5 = 0.5 rad keeps the wrist
    # off its singularity, q2, q3 keep the arm's position Jacobian well conditioned
    parameters: {q0: [0.0, -0.3, 0.3, 0.0, 0.5, 0.0]}
  - name: env
    fmu: contact
    parameters:
      n_surfaces: 1
      s1_preset: 2            # the book; 0: use s1_K; 1 sponge 300, 3 desk 6000 N/m (Table 1)
      s1_K: 100.0             # N/m, used only with s1_preset: 0
      s1_D: 0.0
      s1_mu: 0.0
      s1_point: [0.3922143, 0.1501, 0.56070563]
      s1_normal: [-1.0, 0.0, 0.0]
controllers:
  - name: aob
    type: aob
    period: 1
    parameters:
      axes: 3
      Ks: 100.0      # N/m, Ks,n (Table 1, free space)
      K2: 80.0       # 1/s (eq. 11 with tau_c = 3 tau_p, see docs/controllers_aob.md)
      tau: 0.075     # s, 5 tau = 0.375 s (Section 6)
      Td: 0.006      # s, 3h (eq. 58): the delay on the links below
      Q11: 1.0e-9    # eq. 59
      Qii: 1.0e-12   # eq. 59
      Qp: 1.0e-3     # eq. 59, last entry (OCR `1075`) read as 10^-3: eq. 60's gain ratios, see docs/controllers_aob.md
      R: 85.0        # Section 8.1
      kalman: steady # the steady gains the LTF of eq. 57 assumes
      f_d: [1.0, 0.0, 0.0]   # N: 1 N into the object along x
  - name: ops
    type: opspace
    period: 1
    parameters:
      model: puma560
      command: f_star
      use_f_hat: true
      gravity: true
      joint_damping: 0.0
connections:
  - {from: robot.p, to: env.p}
  - {from: robot.v, to: env.v}
  - {from: env.F, to: robot.F_ext}
  # the slave's own force loop: Td = 3h from robot and sensor to the AOB
  - {from: "env.f_n[1]", to: "aob.f[1]", delay: 0.006}
  - {from: robot.v, to: aob.v, delay: 0.006}
  - {from: robot.p, to: aob.x, delay: 0.006}
  - {from: aob.a, to: ops.f_star}
  # the experiment: the contact force the robot feels is cancelled with the force SENSOR's
  # reading (undelayed, the x axis the tool presses along) instead of the AOB's estimate
  - {from: "env.f_n[1]", to: "ops.f_hat[1]"}
  - {from: "aob.f_hat[2]", to: "ops.f_hat[2]"}
  - {from: "aob.f_hat[3]", to: "ops.f_hat[3]"}
  - {from: robot.q, to: ops.q}
  - {from: robot.qd, to: ops.qd}
  - {from: ops.tau, to: robot.tau}
metrics:
  - {name: late_force, kind: peak, signal: "env.f_n[1]", from: 2.0}
report:
  paper: seed 000
  title: "Section 8.2: the book without adaptation, the contact force cancelled with the sensor reading (eq. 10)"
  short: {run.stop_time: 2.5}
  claims:
    - claim: "without Ks adaptation the loop is unstable in contact with the book (Fig. 4, Table 1)"
      metric: late_force peak
      tolerance: {min: 2.0}
      why: "unstable here means a sustained bounce: the 1 N set-point is left by more than 1 N after 2 s (a stable loop is within 2 % of 1 N by then)"
  figures:
    - signals: ["env.f_n[1]", "aob.p_hat[1]"]
      caption: "The paper shows no time response for this case; its Section 8.2 predicts it: on the book the force does not settle but bounces (contact lost repeatedly)."
record:
  path: traces/seed000_puma_measured_cancel.mcap
