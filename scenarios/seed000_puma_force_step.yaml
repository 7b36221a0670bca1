# Seed 000: AOB-1 force control on the PUMA 560, matched stiffness. A 1 N force
# step at t = 0 against a surface of the nominal stiffness Ks,n = 100 N/m (Table 1,
# "free space", the value the AOB is designed with); the paper's settling time is
# "about 5 tau (0.375 s)" (Section 6).
#   cosim run scenarios/seed000_puma_force_step.yaml
# Control (seed 000 Fig. 2): `ops` (opspace, command f_star) makes each Cartesian
# axis of the wrist centre a unit mass (eq. 4-10, the PUMA's own model, gravity
# compensated); `aob` runs one AOB-1 per Cartesian axis (eq. 17-43) and feeds its
# commanded acceleration a = u - K2 v to ops.f_star and its force estimate to
# ops.f_hat (eq. 10's F_e estimate). x is pressed against the surface with
# f_d = 1 N; y and z hold f_d = 0 (free space).
# Deadtime Td = 3h = 6 ms (eq. 58): `delay: 0.006` on the three links from the
# robot / force sensor to the aob (force, velocity, position), on top of the
# zero-order hold. Readings of the OCR'd design numbers (K2 = 80 1/s, Q = diag(1e-9,
# 1e-12 x4, 1e-3), R = 85) as in docs/controllers_aob.md (the last entry of Q was
# read as 1e-5 until 2026-12-12; eq. 60's printed gain ratios fix it at 1e-3).
# The object is the contact FMU's surface 1: a wall through the wrist centre's
# start position facing -x (the robot pushes along +x, so the sensed normal
# force f_n is positive into the object, as aob's input f expects). No damping
# (s1_D = 0): Table 1 gives stiffness only and eq. 13 models a pure spring.
name: seed000_puma_force_step
description: seed 000 AOB force step on the PUMA 560, matched 100 N/m surface
run:
  stop_time: 1.0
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
      s1_preset: 0            # 0: use s1_K; 1 sponge 300, 2 book 3000, 3 desk 6000 N/m (Table 1)
      s1_K: 100.0             # N/m, the nominal stiffness: matched plant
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
  - {name: force, kind: step, signal: "env.f_n[1]", target: 1.0, band: 0.05}
report:
  paper: seed 000
  title: "Section 6: 1 N force step on the matched 100 N/m surface"
  short: {run.stop_time: 0.5}
  claims:
    - claim: "the closed loop settles in about 5 tau = 0.375 s (Section 6)"
      metric: force settling_time
      paper: 0.375
      tolerance: {rel: 0.1}
      why: "'about' in the paper; the design model (eq. 13) leaves out that the spring acts on the robot at once while its cancellation arrives Td later, and the online Kalman gains start from P0 = Q"
    - claim: "critically damped (zeta = 1, eq. 42-43): no overshoot"
      metric: force overshoot
      tolerance: {max: 0.01}
      why: "1 % of the step: rounding and the unmodelled contact leave a trace at most"
  figures:
    - signals: ["env.f_n[1]", "aob.f_hat[1]"]
      caption: "The paper shows no figure of this step; Section 6 states its settling time of about 0.375 s and no overshoot."
record:
  path: traces/seed000_puma_force_step.mcap
