# Seed 003: the PROJECT'S COMPENSATED LAW, a departure from the paper (parallel feed-forward and a
# bonded contact; the paper's law as printed is seed003_sac_paper.yaml, which diverges).
# ADAPTIVE hybrid position/force control (simple adaptive control of the torque
# x_c f_int, eq. 16-25, Gamma = diag(150, 50, 100, 10)) of the PUMA 560 on the flexible
# aluminium beam, x_c = 0.2 m, f_d = 20 N, h = 2 ms.
#   cosim run scenarios/seed003_sac.yaml
# Reproduced with two departures from the paper, both explained in
# docs/seed003_hybrid.md: the force rises smoothly, without
# overshoot, to 20 N (19.998 N at 27-30 s) and the gains converge (Fig. 6-7); x_c stays at 0.2 m.
# Same chain, frames, robot and contact damping as seed003_conventional.yaml (read its
# comments). Differences:
# - Start: SAC's reference model (the closed position loop G_m fed with u_m = x_c^d f^d =
#   4 N m, eq. 19-21) starts at y_m = 0, so the tool starts touching the undeflected beam
#   with zero force (clamp z = the tool's z, w0_tip = 0) and the force rises with y_m.
# - beam.bonded: true. The paper's plant (eq. 16-17) has the tool permanently on the beam:
#   eq. 1 and 8 share theta, so y_a = x_c f_int is the beam's reaction of either sign. With the
#   unilateral contact the same run also completes (19.4 N at 30 s; the force never goes
#   negative here), but the bonded contact is the plant the paper's design assumes.
# - PFC (a departure: not in the paper): D_p = 2, tau_p = 1 s. With the paper's law alone
#   (D_p = 0) the run diverges at 0.46 s: k_e' = -Gamma_e e_y^2 only grows, and the sampled
#   loop (one period between the force sample and the acceleration it commands, eq. 8's
#   decoupling feeding back the measured force) is unstable for a constant k_e below about -3
#   (measured with fixed gains, k_u = 1). A parallel feed-forward D_p keeps the effective gain
#   on e_y below 1 / D_p whatever k_e does (Bar-Kana's rule: D_p = the inverse of a gain
#   that stabilises the plant). D_p = 2 (gain 0.5, inside the stable 0..3); also tried, with
#   tau_p = 3 s: 0.5 oscillates with growing amplitude from 3 s, 1 converges in the mean but
#   a 6.5 Hz oscillation grows after 20 s (e-fold in about 6 s), 4 converges more slowly.
#   tau_p = 1 s: the washout that removes the PFC's DC part, at the reference model's own
#   time scale (its poles have |s| = 1 rad/s). Since y_a ~ u2 in steady state, the washed-out
#   PFC delays the force by tau_p (1 + D_p) = 3 s behind y_m. Also tried: tau_p = 1/3 s
#   (20 N by 6 s, then a slowly growing oscillation), 3 s (converges, 19.97 N only at 60 s).
#   The full D_p x tau_p grid, other contact positions (x_c >= 0.35 m diverges, even with fixed
#   gains: a limit of the sampled decoupled chain, not of SAC) and a moving start: the docs.
# Gamma, h, x_c^d, f^d, m1 and the LQR weights stay at the paper's values.
name: seed003_sac
description: seed 003 SAC hybrid control (bonded contact, PFC), PUMA 560 on the flexible beam, 20 N at x_c = 0.2 m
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
      bonded: true         # the paper's permanent contact (eq. 16-17), see above
      D_c: 1000.0
      p: [0.3922143, 0.1501, 0.5607056]
controllers:
  - name: hyb
    type: sac_hybrid
    period: 1
    parameters:
      Gamma: [150.0, 50.0, 100.0, 10.0]   # seed 003 (Fig. 7 text)
      k0: [0.0, 0.0, 0.0, 0.0]
      D_p: 2.0             # parallel feed-forward (not in the paper), see above
      tau_p: 1.0           # s, its washout
      sigma: 0.0           # no leakage (not needed with the PFC; the paper has none)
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
  - {name: force, kind: final, signal: hyb.f_n}
  - {name: force_peak, kind: peak, signal: hyb.f_n}
report:
  paper: seed 003
  title: "the project's compensated law (departure: parallel feed-forward D_p = 2, tau_p = 1 s; bonded contact)"
  short: {run.stop_time: 3.0}
  claims:
    - claim: "the force reaches its desired value 20 N (Fig. 6b)"
      metric: force value
      paper: 20.0
      tolerance: {abs: 0.05}
      why: "0.25 % of 20 N: the washout leaves no steady-state error, only the tool-beam mode's ripple (about 0.006 N)"
    - claim: "... smoothly, without the conventional controller's oscillation (Fig. 6b): no overshoot"
      metric: force_peak peak
      tolerance: {max: 20.1}
      why: "a ringing force overshoots by several newtons (seed003_conventional.yaml); 0.1 N is 0.5 %"
    - claim: "the paper's law alone reaches it"
      not_reproducible: "eq. 24-25 as printed diverge on the sampled chain (seed003_sac_paper.yaml); this run needs the PFC, which is not in the paper"
  figures:
    - signals: [hyb.f_n, hyb.x_c]
      caption: "Compare with Fig. 6(b) of the paper: the force rises smoothly to 20 N, here about 3 s behind the reference model because of the PFC's washout (a departure)."
    - signals: ['hyb.k[1]', 'hyb.k[2]', 'hyb.k[3]', 'hyb.k[4]']
      caption: "Compare with Fig. 7 of the paper: the adaptive gains converge."
record:
  path: traces/seed003_sac.mcap
