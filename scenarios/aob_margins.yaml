# Seed 000: AOB-1 force control of one Cartesian axis (eq. 17-43), the design
# whose robustness to a stiffness mismatch Fig. 4 shows. Read as in
# docs/controllers_aob.md: h = 2 ms, Td = 3h, nominal (free-space) Ks = 100 N/m,
# tau = 0.075 s (5 tau = 0.375 s), K2 = 80 1/s (eq. 11, K2 = 2/tau_p with
# tau_c = 3 tau_p), Q = diag(1e-9, 1e-12, 1e-12, 1e-12, 1e-12, 1e-3), R = 85 (eq. 59;
# the last entry, OCR `1075`, read as 10^-3: eq. 60's printed gain ratios pin it).
#   cosim analyze aob-margins scenarios/aob_margins.yaml --dks 0:2000:50
# (GM 21.8 dB at dKs = 0; the eq. 13 loop goes unstable past dKs = 1124 N/m)
#   cosim run scenarios/aob_margins.yaml      # a 1 N force step on a 100 N/m surface
# The plant is the feedback-linearised unit-mass axis (mass1d, M = 1 kg) against
# the contact FMU's surface at x = 0.02 m (stiffness 100 N/m, no damping: the
# matched plant). The deadtime Td = 3h is the delay on the command link, on top
# of the zero-order hold. Set contact s1_K (or s1_preset 1/2/3 for Table 1's
# sponge/book/desk) for a mismatch, and aob adapt: true to estimate it.
name: aob_margins
description: seed 000 AOB force control, 1 N step on the nominal 100 N/m surface
run:
  stop_time: 1.0
  step: 0.002
  seed: 0
  limits: {axis.x: 1.0}
plants:
  - name: axis
    fmu: mass1d
    parameters: {M: 1.0, x0: 0.02}
  - name: env
    fmu: contact
    parameters: {n_surfaces: 1, s1_preset: 0, s1_K: 100.0, s1_D: 0.0, s1_mu: 0.0}
controllers:
  - name: aob
    type: aob
    period: 1
    parameters:
      Ks: 100.0      # N/m, nominal design stiffness Ks,n (Table 1, free space)
      K2: 80.0       # 1/s, velocity feedback of the unit-mass axis (eq. 11, see docs)
      tau: 0.075     # s, closed-loop time constant (settling ~ 5 tau = 0.375 s)
      Td: 0.006      # s, deadtime 3h (eq. 58)
      Q11: 1.0e-9    # N^2, force state (eq. 59)
      Qii: 1.0e-12   # other x_r states (eq. 59)
      Qp: 1.0e-3     # active state p (eq. 59, last entry read as 10^-3, see docs)
      R: 85.0        # N^2 (Section 8.1)
      kalman: online # eq. 34-36 every step, P0 = Q
      f_d: 1.0       # N, desired force
      mass: 1.0      # kg, the axis inertia (unit mass)
connections:
  - {from: axis.x, to: "env.p[1]"}
  - {from: axis.v, to: "env.v[1]"}
  - {from: "env.f_n[1]", to: aob.f}
  - {from: axis.v, to: aob.v}
  - {from: axis.x, to: aob.x}
  - {from: aob.F, to: axis.F, delay: 0.006}
  - {from: "env.F[1]", to: axis.F_ext}
record:
  path: traces/aob_margins.mcap
