# Seed 002, Fig. 8: as seed002_planar3_fig6.yaml (read its comments) but with the
# CORRECTED law (28) (K' of eq. 27 to first order) and the higher joint gains, set "H".
#   cosim run scenarios/seed002_planar3_fig8.yaml
# Plant: the robot FMU with cosim.models' planar3 (x-z plane, joints about y, gravity -z;
# link data are our choice, see cosim.models.planar3: the paper gives none, and Table III's
# 5 kg must exceed the arm's apparent inertia for (24) to be stable, eq. 12).
# Sensor: the robot FMU's base F/T sensor F_base (eq. 5): the wrench the robot exerts on
# its mounting, which is what the controller's F_b expects.
# Inner loop (eq. 25): joint PD with gravity compensation, D by double diagonalisation
# with zeta = 0.7 (Section V). Outer loop (eq. 24): Table III's impedance per axis
# (x, z, phi) = inertia 5, 5, 5; stiffness 100, 100, 10; damping 31.3, 31.3, 9.9.
# Excitation: a 1 N force step along +x at the end-effector at t = 0 (Fig. 5), the robot
# FMU's F_ext[1] input. Initial pose (Fig. 5 is not readable): link 1 vertical, links 2
# and 3 horizontal along +x, tool at (0.6, 0, 0.5) m.
# Expected: x rises like the desired 5 x'' + 31.3 x' + 100 x = 1 N and ends at
# Kd^-1 F = 1 cm; z and phi come back to zero (first order in the deflection).
# h = 0.5 ms for all three figures, so that L and H differ only in the gains (set H's
# stiffest joint mode, about 1100 rad/s on this arm, needs h <= 0.5 ms).
name: seed002_planar3_fig8
description: seed 002 Fig. 8, base-sensor admittance law (28), gain set H, 1 N step in x
run:
  stop_time: 3.0       # s, as Fig. 6-8 (phi's desired mode decays as e^-t: 5e-2 of its
                       # excursion is left at 3 s; x is within 1e-6 m of its final value)
  step: 0.0005
  seed: 0
  limits: {"robot.p[1]": 2.0, "robot.p[3]": 2.0}
plants:
  - name: robot
    fmu: robot
    build: {model: planar3}
    # tau's start value is the gravity torque g(q0) (pinocchio): the arm is held at rest
    # before t = 0. With the default tau = 0 the FMU's first F_base (read by the controller
    # at t = 0, before any torque acts) contains the arm's free-fall acceleration, a 12 N
    # phantom vertical force for one period, which kicks the admittance's z_d by 1.2e-4 m
    # whatever the joint gains (it hid Fig. 8's effect in a first version).
    parameters:
      q0: [-1.5707963267948966, 1.5707963267948966, 0.0]
      tau: [-4.4145, -4.4145, -0.4905]   # N m, g(q0)
controllers:
  - name: adm
    type: cartesian_admittance
    period: 1
    parameters:
      model: planar3
      frame: tool
      task: planar_xz
      Md: [5.0, 5.0, 5.0]      # kg, kg, kg m^2 (Table III)
      Dd: [31.3, 31.3, 9.9]    # N s/m, N s/m, N m s/rad (Table III; zeta = 0.70)
      Kd: [100.0, 100.0, 10.0] # N/m, N/m, N m/rad (Table III)
      P: [5.0e4, 5.0e4, 1.0e4] # N m/rad, set "H" (Table II, OCR "510 5107 10?": read as 10 x set L)
      zeta: 0.7
      corrected: true          # law (28)
connections:
  - {from: robot.q, to: adm.q}
  - {from: robot.qd, to: adm.dq}
  - {from: robot.F_base, to: adm.F_b}
  - {from: adm.tau, to: robot.tau}
events:
  - {at: 0.0, set: {"robot.F_ext[1]": 1.0}}   # 1 N along +x at the end-effector
record:
  path: traces/seed002_planar3_fig8.mcap
  every: 4           # every 2 ms
metrics:
  - {name: step_x, kind: step, signal: 'robot.p[1]', band: 0.02}      # the x response to the 1 N step
  - {name: moved_x, kind: final, signal: 'robot.p[1]'}                # x's displacement at 3 s
  - {name: moved_z, kind: final, signal: 'robot.p[3]'}                # z's
  - {name: track_z, kind: tracking, signal: 'adm.p[2]', reference: 'adm.p_d[2]'}   # the joint loop's z error
report:
  paper: seed 002
  title: "Fig. 8: corrected law (28), gain set H, 1 N force step in x"
  notes: ../docs/reproduction/notes/seed002.md
  short: {run.stop_time: 0.3}
  claims:
    - claim: "x follows the desired impedance 5 x'' + 31.3 x' + 100 x = F of Table III: its overshoot"
      metric: step_x overshoot
      expected: {from: "closed form exp(-pi zeta / sqrt(1 - zeta^2)), zeta = 31.3 / (2 sqrt(5 * 100)) = 0.700", value: 0.04603}
      tolerance: {rel: 0.1}
      why: "the achieved impedance is the desired one 'slightly distorted' by the joint loop (Section III), less so with set H; 10 % of the overshoot is 0.05 mm of the 1 cm step"
    - claim: "... and its 2 % settling time"
      metric: step_x settling_time
      expected: {from: "python-control step_info of 1 / (5 s^2 + 31.3 s + 100), 2 % band", value: 1.3375}
      tolerance: {rel: 0.1}
      why: "as the overshoot; the 2 % band is entered on the decay after the 4.6 % peak, so the settling time moves about as much as the overshoot does"
    - claim: "with set H x still ends at Kd^-1 F = 1 cm"
      metric: moved_x change
      expected: {from: "Kd^-1 F = 1 N / 100 N/m (Table III)", value: 0.01}
      tolerance: {abs: 2.0e-6}
      why: "as Fig. 7"
    - claim: "'the desired impedance is realized much better during the transient' with the higher gains (Fig. 8)"
      metric: track_z max
      why: "compare with Fig. 7's row: the joint loop's z error falls with 1/P, so about 10 x (tests/test_seed002_scenarios.py asserts at least 5 x)"
  figures:
    - signals: ['robot.p[1]', 'robot.p[3]']
      with: [seed002_planar3_fig7]
      caption: "Compare with Fig. 8 of the paper (law 28, set H), drawn over Fig. 7's run (set L): x is the same; z's excursion during the transient is about ten times smaller with set H."
