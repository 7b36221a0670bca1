# Seed 003's claim "the contact force responds faster than the relative position" (Fig. 6),
# checked: the project's compensated law (seed003_sac.yaml: parallel feed-forward D_p = 2,
# tau_p = 1 s, bonded contact; DEPARTURES from the paper) with the position set-point 1 cm
# beyond the start, so that both loops have a transient in the same run.
#   cosim run scenarios/seed003_sac_speed.yaml
# Position loop: the LQR loop s^2 + sqrt(3) s + 1 (eq. 9-15), 2 % settling 4.35 s (python-control
# step_info of its closed form). The force follows the reference model, which IS that loop
# (eq. 21), and the PFC's washout delays it by about tau_p (1 + D_p) = 3 s more: so the force
# cannot be faster than the position here, and the claim fails (docs/seed003_hybrid.md).
name: seed003_sac_speed
description: "seed 003 SAC hybrid control (departure: PFC and bonded contact), 1 cm position step and the 20 N force together"
run:
  stop_time: 30.0       # s: the force is within 0.1 % of 20 N after about 20 s
  step: 0.002            # h = 2 ms (seed 003, Section 4)
  seed: 0
  limits: {"beam.f_n": 500.0, "hyb.x_c": [0.0, 0.5]}
plants:
  - name: robot
    fmu: robot
    build: {model: puma560}
    parameters: {q0: [0.0, -0.3, 0.3, 0.0, 0.5, 0.0]}   # seed 000's pose, wrist off its singularity
  - name: beam
    fmu: beam
    parameters:
      origin: [0.1922143, 0.1501, 0.5607056]
      w0_tip: 0.0
      bonded: true         # the paper's permanent contact (eq. 16-17), see seed003_sac.yaml
      D_c: 1000.0
      p: [0.3922143, 0.1501, 0.5607056]
controllers:
  - name: hyb
    type: sac_hybrid
    period: 1
    parameters:
      Gamma: [150.0, 50.0, 100.0, 10.0]   # seed 003 (Fig. 7 text)
      k0: [0.0, 0.0, 0.0, 0.0]
      D_p: 2.0             # parallel feed-forward (not in the paper), see seed003_sac.yaml
      tau_p: 1.0           # s, its washout
      sigma: 0.0           # no leakage (not needed with the PFC; the paper has none)
      x_c_d: 0.21          # m: 1 cm beyond the start (0.2 m), so the position loop has a transient
      f_d: 20.0            # N (seed 003)
      m1: 1.0              # the paper sets m1 = 1
      m2: 0.5              # kg m^2, not in the paper (docs/controllers_hybrid_decentralized_admittance.md)
      origin: [0.1922143, 0.1501, 0.5607056]
      along: [1.0, 0.0, 0.0]
      press: [0.0, 0.0, -1.0]
  - name: ops
    type: opspace
    period: 1
    parameters: {model: puma560, command: f_star, use_f_hat: true, gravity: true, joint_damping: 0.0}
connections:
  - {from: robot.p, to: beam.p}
  - {from: robot.v, to: beam.v}
  - {from: beam.F, to: robot.F_ext}
  - {from: robot.p, to: hyb.x}
  - {from: robot.v, to: hyb.v}
  - {from: "beam.F[1]", to: "hyb.F_env[1]"}
  - {from: "beam.F[2]", to: "hyb.F_env[2]"}
  - {from: "beam.F[3]", to: "hyb.F_env[3]"}
  - {from: hyb.a, to: ops.f_star}
  - {from: hyb.f_hat, to: ops.f_hat}
  - {from: robot.q, to: ops.q}
  - {from: robot.qd, to: ops.qd}
  - {from: ops.tau, to: robot.tau}
metrics:
  - {name: position, kind: step, signal: hyb.x_c, target: 0.21, band: 0.02}
  - {name: force, kind: step, signal: hyb.f_n, target: 20.0, band: 0.02}
report:
  paper: seed 003
  title: "the compensated law (departure: PFC, bonded contact): force and position loops' speed"
  short: {run.stop_time: 3.0}
  claims:
    - claim: "the position loop is the LQR loop of eq. 9-15 (Q = I, R = I): its 2 % settling time"
      metric: position settling_time
      expected: {from: "python-control step_info of 1 / (s^2 + sqrt(3) s + 1), 2 % band", value: 4.351}
      tolerance: {rel: 0.05}
      why: "the decoupling of eq. 6 is exact up to the one-period-late force term and the tool-beam mode: 5 % (0.2 s) leaves room for both"
    - claim: "the contact force responds faster than the position (Fig. 6): force 2 % settling below the position's"
      metric: force settling_time
      expected: {from: "the position loop's settling time, python-control step_info of 1 / (s^2 + sqrt(3) s + 1)", value: 4.351}
      tolerance: {max: 4.351}
      why: "the claim is an ordering; with the reference model equal to the position loop (eq. 21) the force can at best match it, and the PFC's washout adds about 3 s"
  figures:
    - signals: [hyb.x_c, hyb.f_n]
      caption: "Compare with Fig. 6(a) and (b) of the paper: in the paper the force settles before the position; here (compensated law) the force rises later than x_c."
record:
  path: traces/seed003_sac_speed.mcap
