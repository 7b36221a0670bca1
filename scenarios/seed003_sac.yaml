# Seed 003: ADAPTIVE hybrid position/force control (simple adaptive control of the torque
# x_c f_int, eq. 16-25, Gamma = diag(150, 50, 100, 10)) of the PUMA 560 on the flexible
# aluminium beam, x_c = 0.2 m, f_d = 20 N, h = 2 ms.
#   cosim run scenarios/seed003_sac.yaml        # exits with status 3: the run diverges
# NOT REPRODUCED: this closed loop diverges (the beam's f_n leaves its 500 N bound at about
# 0.75 s). Kept as the record of what fails; docs/reproduction_seed002_004.md explains why.
# Same chain, frames, robot, beam and contact damping as seed003_conventional.yaml (read its
# comments), with one difference in the start: SAC's reference model (the closed position
# loop G_m fed with u_m = x_c^d f^d = 4 N m, eq. 19-21) starts at y_m = 0, so the tool starts
# touching the undeflected beam with zero force (clamp z = the tool's z, w0_tip = 0), and the
# force is meant to rise with y_m. A preloaded start (20 N) makes e_y = 4 N m at t = 0 and
# winds k_e up at once (also tried, diverges faster).
name: seed003_sac
description: seed 003 SAC hybrid control (diverges, not reproduced), PUMA 560 on the flexible beam, 20 N at x_c = 0.2 m
run:
  stop_time: 3.0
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
      D_c: 1000.0
      p: [0.3922143, 0.1501, 0.5607056]
controllers:
  - name: hyb
    type: sac_hybrid
    period: 1
    parameters:
      Gamma: [150.0, 50.0, 100.0, 10.0]   # seed 003 (Fig. 7 text)
      k0: [0.0, 0.0, 0.0, 0.0]
      x_c_d: 0.2           # m (seed 003)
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
record:
  path: traces/seed003_sac.mcap
