# Seed 000: on-line stiffness adaptation (Section 8.3, eq. 61, 64-65) on the
# desk (Table 1, 6000 N/m), the AOB designed for Ks,n = 100 N/m. With adapt:
# true the aob estimates Ks from (f, x) in contact by recursive least squares
# (the paper's estimator, its ref. [6], is not in the seed: docs/controllers_aob.md),
# rescales the core gains of L_r by eq. 65 and Gamma_0, Gamma_1 by eq. 61, and the
# Kalman gains follow from eq. 34-36 on the new Phi_n. Compare with
#   cosim run scenarios/seed000_puma_adaptation.yaml --set controllers.aob.parameters.adapt=false
# (the same as seed000_puma_mismatch.yaml with s1_preset=3).
# Same robot, controllers and Td = 3h links as seed000_puma_force_step.yaml.
name: seed000_puma_adaptation
description: seed 000 AOB force step on the PUMA 560 against the desk with on-line stiffness adaptation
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
      s1_preset: 3            # 0: use s1_K; 1 sponge 300, 2 book 3000, 3 desk 6000 N/m (Table 1)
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
      adapt: true    # eq. 61, 64-65 with an RLS stiffness estimate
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
  - {name: Ks_hat, kind: final, signal: "aob.Ks_hat[1]"}
report:
  paper: seed 000
  title: "Section 8.3: on-line stiffness adaptation on the desk (eq. 61, 64-65)"
  short: {run.stop_time: 0.5}
  claims:
    - claim: "with Ks adapted on-line the force on the desk settles to its set-point"
      metric: force value
      paper: 1.0
      tolerance: {abs: 0.02}
      why: "2 % of the 1 N step, the band of the settling times the docs quote"
    - claim: "the stiffness estimate reaches the desk's 6000 N/m (Table 1)"
      metric: Ks_hat value
      paper: 6000.0
      tolerance: {rel: 0.1}
      why: "the RLS fits f = Ks x + c on samples delayed by Td (not the estimator of the paper's [6], which is not given)"
  figures:
    - signals: ["env.f_n[1]", "aob.Ks_hat[1]"]
      caption: "The paper shows no figure of the adaptation; Section 8.3 describes the scheme. Compare the force with seed000_puma_mismatch's (no adaptation)."
record:
  path: traces/seed000_puma_adaptation.mcap
