# Seed 000: the AOB designed for Ks,n = 100 N/m pressing with 1 N on an object
# of Table 1 without adaptation: a stiffness mismatch dKs = Ks - 100 N/m
# (Section 8.2, Fig. 4). Default: the book (3000 N/m); the other objects:
#   cosim run scenarios/seed000_puma_mismatch.yaml --set plants.env.parameters.s1_preset=1   # sponge 300
#   cosim run scenarios/seed000_puma_mismatch.yaml --set plants.env.parameters.s1_preset=3   # desk 6000
#   cosim run scenarios/seed000_puma_mismatch.yaml --set plants.env.parameters.s1_K=30000 \
#       --set plants.env.parameters.s1_preset=0                                          # beyond the desk
#   cosim analyze aob-margins scenarios/seed000_puma_mismatch.yaml --dks 0:6000:100     # Fig. 4 (LTF)
# The paper's analysis says the loop is unstable beyond dKs ~ 800 N/m (book and
# desk); the LTF of controllers.aob_analysis with the adopted readings (Qp = 1e-3) says
# 1124 N/m, so book and desk unstable there too; this co-simulation stays stable
# on the desk and loses contact (bounces) at 30000 N/m. On the sponge the force
# creeps in slowly (2 % settling 3.16 s: add --set run.stop_time=5 to see it).
# Why: the robot is commanded F = Lambda a + f_hat with the AOB's estimate, which under a
# mismatch is not the measured force; with the sensor's reading in its place
# (seed000_puma_measured_cancel.yaml) the book and the desk bounce, near the model's limit.
# docs/seed000_aob.md varies the differences one at a time.
# Same robot, controllers and Td = 3h links as seed000_puma_force_step.yaml.
name: seed000_puma_mismatch
description: seed 000 AOB force step on the PUMA 560, Table 1 object, no stiffness adaptation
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
      s1_preset: 2            # 0: use s1_K; 1 sponge 300, 2 book 3000, 3 desk 6000 N/m (Table 1)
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
      kalman: online # eq. 34-36 each step, P0 = Q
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
  - {from: aob.f_hat, to: ops.f_hat}
  - {from: robot.q, to: ops.q}
  - {from: robot.qd, to: ops.qd}
  - {from: ops.tau, to: robot.tau}
metrics:
  - {name: late_force, kind: peak, signal: "env.f_n[1]", from: 2.0}
report:
  paper: seed 000
  title: "Section 8.2: the book without adaptation, the shipped chain (the contact cancelled with the AOB's f_hat)"
  short: {run.stop_time: 2.5}
  claims:
    - claim: "without Ks adaptation the loop is unstable in contact with the book (Fig. 4, Table 1)"
      metric: late_force peak
      tolerance: {min: 2.0}
      why: "fails on this chain: the robot is commanded F = Lambda a + f_hat with the AOB's estimate, which under a mismatch is the 100 N/m model's, so part of the real spring acts uncancelled and stiffens the loop; with the sensor's reading instead (seed000_puma_measured_cancel.yaml) the claim passes (docs/seed000_aob.md)"
  figures:
    - signals: ["env.f_n[1]"]
      caption: "Compare with seed000_puma_measured_cancel's figure: here the force on the book converges to 1 N, there it bounces."
record:
  path: traces/seed000_puma_mismatch.mcap
