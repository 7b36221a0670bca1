# Seed 003: conventional hybrid position/force control of the PUMA 560 on the flexible
# aluminium beam (the comparison case of Fig. 6), x_c = 0.2 m, f_d = 20 N, h = 2 ms.
#   cosim run scenarios/seed003_conventional.yaml
# The adaptive (SAC) case is seed003_sac.yaml (bonded contact and a parallel feed-forward
# compensator; see docs/seed003_hybrid.md).
#
# Control chain: `hyb` (conventional_hybrid: eq. 6 decoupling, LQR position loop of eq. 9-15
# along the beam, PI force loop across it) commands the tool acceleration `a` and the contact
# force estimate `f_hat`; `ops` (opspace, command f_star, use_f_hat) turns them into joint
# torques with the PUMA's own model (tau = J^T (Lambda a + V + g + f_hat)), so that the wrist
# centre accelerates as commanded. The beam FMU gives the force of the beam on the tool
# (beam.F -> robot.F_ext and hyb.F_env).
#
# Frames: the beam FMU's beam runs along world +x from its clamp `origin` (a point of its
# top surface) and deflects along z; the tool presses down, so hyb has along = +x,
# press = -z, origin = the clamp point. Then hyb's x_c is the distance from the clamp and
# its f_n the force the tool exerts on the beam (positive pressing), as eq. 1-8 define them.
#
# Start: in contact, at the static equilibrium of 20 N at x_c = 0.2 m (seed 003's model
# assumes a permanent contact; starting off the beam, the tool hits the penalty contact and
# bounces). Tool (wrist centre) at q0: p0 = (0.3922143, 0.1501, 0.5607056) m. Beam (its
# defaults: L = 0.5 m, 50 x 5 mm, E = 70 GPa, EI = 36.46 N m^2, zeta = 0.01, 4 modes):
#   clamp x = p0x - 0.2 (x_c = 0.2 m), y = p0y (mid-width);
#   clamp z = p0z + 20 N / K_c (0.4 mm penetration) + 20 N (0.2 m)^3 / (3 EI) (1.463 mm,
#   the beam's static deflection under the tool) = 0.5625685 m;
#   w0_tip = -7.03 mm: the FMU's initial shape is that of a tip load; this amplitude puts
#   w(0.2 m) at -1.463 mm (tip-load shape ratio w(0.2)/w(L) = 0.208). Beyond x_c the shape
#   differs from the point-load shape, so the free part of the beam rings a little at t = 0.
#   beam.p starts at p0: at t = 0 the controllers read the beam's outputs computed from its
#   input start values (the robot's p reaches it from the first step on), see the doc.
# Contact damping D_c = 1000 N s/m (beam default 50): the decoupled tool is a pure inertia
# m_eff = m2 / x_c^2 = 0.5 / 0.04 = 12.5 kg across the beam, and on K_c = 50 kN/m a contact
# that does not bounce (the paper's permanent contact) needs a damping ratio near 1:
# D_crit = 2 sqrt(K_c m_eff) = 1580 N s/m; 1000 is 0.63 of it. With 50 the contact rings at
# 10 Hz with zeta 0.03 and the loop diverges (docs).
# Force gains (the paper's conventional force law is lost in the OCR; ConventionalHybrid is
# a PI with feed-forward, gains our choice): kp = 1, ki = 0.5 1/s. Why 0.5 and not the
# class default 5: with the tool moving with the beam, the loop is
#   (m_eff + 2 m_b) s^3 + (2 c_b + ki m_b) s^2 + (2 k_b + ki c_b) s + ki k_b = 0
# (m_b, c_b, k_b: the beam's modal mass, damping and stiffness at x_c), stable (Routh) only
# if c_b > m_eff ki / 4. The beam gives c_b = 2 zeta k_point / w_1 = 2.6 N s/m at 0.2 m,
# so ki < 0.83 1/s; with ki = 5 the 6.8 Hz mode grows (measured), with 0.5 it decays slowly,
# the "large oscillation" of the paper's conventional controller in Fig. 6(b).
name: seed003_conventional
description: seed 003 conventional hybrid control, PUMA 560 on the flexible beam, 20 N at x_c = 0.2 m
run:
  stop_time: 10.0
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
      origin: [0.1922143, 0.1501, 0.5625685]
      w0_tip: -0.00703
      D_c: 1000.0
      p: [0.3922143, 0.1501, 0.5607056]
controllers:
  - name: hyb
    type: conventional_hybrid
    period: 1
    parameters:
      x_c_d: 0.2           # m (seed 003)
      f_d: 20.0            # N (seed 003)
      m1: 1.0              # the paper sets m1 = 1
      m2: 0.5              # kg m^2, not in the paper (docs/controllers_hybrid_decentralized_admittance.md)
      kp: 1.0
      ki: 0.5              # 1/s, see above
      origin: [0.1922143, 0.1501, 0.5625685]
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
  - {name: force_late, kind: peak, signal: hyb.f_n, from: 2.0}
report:
  paper: seed 003
  title: "conventional hybrid control (the comparison of Fig. 6; its force law is ours, the paper's is lost in the OCR)"
  short: {run.stop_time: 2.0}
  claims:
    - claim: "the conventional controller holds the force near 20 N"
      metric: force value
      paper: 20.0
      tolerance: {abs: 0.5}
      why: "the force still oscillates at the end of the 10 s run (range 19.8-20.2 N over 8-10 s): 0.5 N bounds that ripple"
    - claim: "... with a large oscillation, because it does not consider the beam dynamics (Fig. 6b)"
      metric: force_late peak
      why: "shown, not judged: the paper gives no amplitude, and our PI gains are chosen (ki below the beam-damping Routh bound), not the paper's"
  figures:
    - signals: [hyb.f_n, hyb.x_c]
      caption: "Compare with the dotted lines of Fig. 6 of the paper: the force rings after the start and settles in a slowly decaying 0.5 Hz oscillation."
record:
  path: traces/seed003_conventional.mcap
