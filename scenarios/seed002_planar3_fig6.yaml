# Seed 002, Fig. 6: Cartesian admittance with the F/T sensor at the robot's base,
# law (24) UNCORRECTED, joint PD gain set "L" (Table II), on the planar 3-DOF arm.
#   cosim run scenarios/seed002_planar3_fig6.yaml
# Fig. 7 (law 28, set L) and Fig. 8 (law 28, set H) are seed002_planar3_fig7.yaml and
# seed002_planar3_fig8.yaml; the same file with --set gives the other combinations:
#   cosim run scenarios/seed002_planar3_fig6.yaml --set controllers.adm.parameters.corrected=true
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
# Expected: x rises like the desired 5 x'' + 31.3 x' + 100 x = 1 N, but ends at
# Kd^-1 F + J P^-1 J^T F (eq. 26), above the 1 cm of Kd^-1 F; z and phi end off zero.
# h = 0.5 ms for all three figures, so that L and H differ only in the gains (set H's
# stiffest joint mode, about 1100 rad/s on this arm, needs h <= 0.5 ms).
name: seed002_planar3_fig6
description: seed 002 Fig. 6, base-sensor admittance law (24), gain set L, 1 N step in x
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
      P: [5.0e3, 5.0e3, 1.0e3] # N m/rad, set "L" (Table II, OCR "510> 510 103")
      zeta: 0.7
      corrected: false         # law (24)
connections:
  - {from: robot.q, to: adm.q}
  - {from: robot.qd, to: adm.dq}
  - {from: robot.F_base, to: adm.F_b}
  - {from: adm.tau, to: robot.tau}
events:
  - {at: 0.0, set: {"robot.F_ext[1]": 1.0}}   # 1 N along +x at the end-effector
record:
  path: traces/seed002_planar3_fig6.mcap
  every: 4           # every 2 ms
metrics:
  - {name: step_x, kind: step, signal: 'robot.p[1]', band: 0.02}      # the x response to the 1 N step
  - {name: moved_x, kind: final, signal: 'robot.p[1]'}                # x's displacement at 3 s
  - {name: moved_z, kind: final, signal: 'robot.p[3]'}                # z's
  - {name: track_z, kind: tracking, signal: 'adm.p[2]', reference: 'adm.p_d[2]'}   # the joint loop's z error
report:
  paper: seed 002
  title: "Fig. 6: law (24), gain set L, 1 N force step in x"
  notes: ../docs/reproduction/notes/seed002.md
  short: {run.stop_time: 0.3}
  claims:
    - claim: "x follows the desired impedance 5 x'' + 31.3 x' + 100 x = F of Table III: its overshoot"
      metric: step_x overshoot
      expected: {from: "closed form exp(-pi zeta / sqrt(1 - zeta^2)), zeta = 31.3 / (2 sqrt(5 * 100)) = 0.700", value: 0.04603}
      tolerance: {rel: 0.1}
      why: "the achieved impedance is the desired one 'slightly distorted' by the joint loop (Section III); 10 % of the overshoot is 0.05 mm of the 1 cm step"
    - claim: "... and its 2 % settling time"
      metric: step_x settling_time
      expected: {from: "python-control step_info of 1 / (5 s^2 + 31.3 s + 100), 2 % band", value: 1.3375}
      tolerance: {rel: 0.1}
      why: "as the overshoot; the 2 % band is entered on the decay after the 4.6 % peak, so the settling time moves about as much as the overshoot does"
    - claim: "law (24) ends at Kd^-1 F + J P^-1 J^T F (eq. 26), not at the Kd^-1 F = 1 cm of the desired impedance"
      metric: moved_x change
      expected: {from: "eq. 26 with the arm's Jacobian at q0 (pinocchio)", value: 0.010050}
      tolerance: {abs: 2.0e-6}
      why: "the joint springs add 5.0e-5 m to Kd^-1 F, so 2e-6 m tells law (24) from law (28) 25 times over"
    - claim: "... and z ends off zero (eq. 26)"
      metric: moved_z change
      expected: {from: "eq. 26 with the arm's Jacobian at q0 (pinocchio)", value: -6.0e-5}
      tolerance: {abs: 3.0e-6}
      why: "eq. 26 is first order in the deflection: second-order terms are about 5 % of it"
    - claim: "during the step the joint loop lags its set-point in z (Fig. 6: z does not stay at zero)"
      metric: track_z max
      why: "our arm is not the paper's (its link data are not given), so only the ordering against Fig. 8 carries over"
  figures:
    - signals: ['robot.p[1]', 'robot.p[3]']
      caption: "Compare with Fig. 6 of the paper (law 24, set L): x rises like the desired second-order response and ends above 1 cm (eq. 26); z moves off zero during the step and stays off."
