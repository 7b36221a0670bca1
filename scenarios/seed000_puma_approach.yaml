# Seed 000: contact from free space without control switching (Section 6.1, 9):
# the wrist centre starts 5 mm in front of the book (Table 1, 3000 N/m) and the
# AOB, designed for 100 N/m, is asked for 1 N from t = 0. In free space the force
# is zero and the AOB's command ramps (Section 6.1), the tool accelerates towards
# the book, hits it and the same controller settles the force.
#   cosim run scenarios/seed000_puma_approach.yaml
#   cosim run scenarios/seed000_puma_approach.yaml --set controllers.aob.parameters.adapt=true
# Same robot, controllers and Td = 3h links as seed000_puma_force_step.yaml.
name: seed000_puma_approach
description: seed 000 AOB force control on the PUMA 560, free-space approach to the book, no switching
run:
  stop_time: 2.0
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
      s1_point: [0.3972143, 0.1501, 0.56070563]   # 5 mm ahead of the wrist centre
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
  - {name: force, kind: final, signal: "env.f_n[1]"}
report:
  paper: seed 000
  title: "Sections 6.1 and 9: from free space into contact with the book, one controller, no switching"
  short: {run.stop_time: 0.5}
  claims:
    - claim: "no control switching between contact and non-contact states is required (Section 9): the force settles at its set-point after the approach"
      metric: force value
      paper: 1.0
      tolerance: {abs: 0.02}
      why: "2 % of the 1 N set-point at the end of the 2 s run"
  figures:
    - signals: ["env.f_n[1]", "robot.p[1]"]
      caption: "The paper shows no figure of the approach; compare the force with Section 6.1's free-space behaviour before contact (seed000_free_space) and the contact step after it."
record:
  path: traces/seed000_puma_approach.mcap
