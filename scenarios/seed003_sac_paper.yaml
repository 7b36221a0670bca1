# Seed 003: the paper's adaptive law EXACTLY as printed: u2 = k^T omega (eq. 24),
# k' = -Gamma e_y omega (eq. 25), omega = (e_y, x_m1, x_m2, u_m), Gamma = diag(150, 50, 100, 10),
# no proportional part, no leakage, no parallel feed-forward; the LQR position loop
# (eq. 9-15, Q = I, R = I) and its closed loop as the reference model (eq. 19-21).
#   cosim run scenarios/seed003_sac_paper.yaml      # ends 'diverged' (exit 3) at about 0.46 s
# Same chain as seed003_sac.yaml (the project's compensated law), with D_p = tau_p = 0.
# Why it diverges (docs/seed003_hybrid.md): eq. 25 gives k_e' = -Gamma_e e_y^2 <= 0, so k_e only
# grows in magnitude; the sampled chain (torque sampled at t_k, command held over the step:
# eq. 8's decoupling and u2 = k_e e_y are torque feedback one period late) is stable with a
# frozen k_e only above a bound, between -2 and -3 with this Jacobi plant coupling (between
# -20 and -30 with run.algorithm: gauss-seidel, which diverges too, at 1.03 s). k_e passes -3
# at 0.34 s; the run leaves the 500 N bound at 0.46 s.
name: seed003_sac_paper
description: seed 003 SAC hybrid control exactly as printed (eq. 24-25, no PFC), PUMA 560 on the flexible beam (bonded contact)
run:
  stop_time: 3.0        # s: the law diverges within the first second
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
      D_p: 0.0             # no parallel feed-forward: eq. 24-25 as printed
      tau_p: 0.0
      sigma: 0.0           # no leakage (the paper has none)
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
metrics:
  - {name: force, kind: peak, signal: hyb.f_n}
report:
  paper: seed 003
  title: "the paper's law (eq. 24-25) as printed, on the sampled chain"
  short: {run.stop_time: 1.0}
  claims:
    - claim: "SAC (eq. 24-25) holds 20 N smoothly (Fig. 6b): with the law as printed the run diverges"
      status: diverged
      why: "eq. 25 only winds k_e up, and the sampled chain with a frozen k_e is unstable below about -3 (one-period-late torque feedback, Jacobi coupling of the stiff contact; docs/seed003_hybrid.md)"
  figures:
    - signals: [hyb.f_n, 'hyb.k[1]']
      caption: "Compare with Fig. 6(b) and 7 of the paper: the force and k_e of the law as printed, until the run leaves the 500 N bound (k_e passes the frozen-gain bound, about -3, at 0.34 s)."
record:
  path: traces/seed003_sac_paper.mcap
