# Seed 004: FIXED local gains and nominal control designed for 10 kg while the arm carries
# nothing (the wrong payload; no estimation). Compare with seed004_adaptive_0kg.yaml.
#   cosim run scenarios/seed004_fixed10_carry0kg.yaml
#
# Plant: the robot FMU with cosim.models' hydraulic6 (our reading of Table 1), payload a point
# mass m_payload at the tool point; six servovalve actuators (eq. 1, order 3) as FMUs in
# mode 1: each takes its joint's position and rate from the robot, integrates its load
# pressure p and drives the joint with tau = disp p - B v. Actuator numbers are the
# controller's own table (controllers.decentralized.HYDRAULIC6_ACTUATORS, our choice: seed 004
# gives none): joints 1-2 a 5 cm^2 cylinder on a 0.1 m lever (disp 5e-5 m^3/rad, B 20 N m
# s/rad), joint 3 a 5 cm^2 cylinder along the arm (disp 5e-4 m^2, B 2000 N s/m), joints 4-6
# vanes (2e-6 m^3/rad, 0.5 N m s/rad); beta 1 GPa, u_max 10 mA.
# Joint 3 (prismatic) is driven by the hydraulic_cylinder FMU (m, N), the others by vanes.
# Joints 1-2: the paper's linear cylinders act through a linkage whose geometry it does not
# give; the lever is folded into a constant displacement in m^3/rad (the controller's model).
# Initial state: the tool at A at rest (q0 from the controller's Newton solution), the load
# pressures p0 at the static values for the payload carried (gravity / disp), so the arm
# starts in equilibrium. Controller: local LQ regulators with prescribed degree of stability
# Pi = 5 1/s sampled at 1 ms (eq. 12-15), nominal programmed control u0 from the mechanism
# model, payload estimator (eq. 16-19) and gain schedule on the estimate.
# Macro step 0.1 ms (the hydraulic stiffness 4 beta disp^2 / V_t of a vane on the wrist
# gives a 1300 rad/s joint mode); the controller runs every 10 steps.
name: seed004_fixed10_carry0kg
description: seed 004 decentralized control of the hydraulic 6-DOF arm, payload 0 kg, fixed gains for 10 kg
run:
  stop_time: 1.0        # s: the motion (T = 0.8 s) and 0.2 s of hold
  step: 0.0001         # s: the actuators' hydraulic stiffness needs about 0.1 ms (docs/fmus_environments.md)
  seed: 0
  limits: {"robot.q[2]": 3.0, "robot.q[3]": 2.0}
plants:
  - name: robot
    fmu: robot
    build: {model: hydraulic6}
    parameters:
      q0: [0.0, 0.21108001, -0.45963042, 0.0, -1.57, 0.0]          # the tool at A (controller's Newton solution; joints 4-6 at (0, -1.57, 0))
      m_payload: 0.0      # kg, a point mass at the tool point (c_payload = 0)
      substeps: 1         # one RK4 step per 0.1 ms step: the stiff modes are the actuators' (their own FMUs);
                          # under held torques the arm alone agrees with 4 sub-steps to round-off (tests/test_seed004_scenarios.py)
  - name: act1
    fmu: hydraulic_vane
    parameters: {mode: 1, disp: 5.0e-5, B: 20.0, V_t: 2.5e-4, K_q: 0.0333, K_ce: 2.0e-12, u_max: 0.01, beta: 1.0e+9, p0: 0.0}
  - name: act2
    fmu: hydraulic_vane
    parameters: {mode: 1, disp: 5.0e-5, B: 20.0, V_t: 2.5e-4, K_q: 0.0333, K_ce: 2.0e-12, u_max: 0.01, beta: 1.0e+9, p0: 3326925.779}
  - name: act3
    fmu: hydraulic_cylinder
    parameters: {mode: 1, disp: 5.0e-4, B: 2000.0, V_t: 2.5e-4, K_q: 0.0333, K_ce: 2.0e-12, u_max: 0.01, beta: 1.0e+9, p0: 103836.41}
  - name: act4
    fmu: hydraulic_vane
    parameters: {mode: 1, disp: 2.0e-6, B: 0.5, V_t: 1.0e-5, K_q: 0.00333, K_ce: 1.0e-13, u_max: 0.01, beta: 1.0e+9, p0: 0.0}
  - name: act5
    fmu: hydraulic_vane
    parameters: {mode: 1, disp: 2.0e-6, B: 0.5, V_t: 1.0e-5, K_q: 0.00333, K_ce: 1.0e-13, u_max: 0.01, beta: 1.0e+9, p0: 28623.993}
  - name: act6
    fmu: hydraulic_vane
    parameters: {mode: 1, disp: 2.0e-6, B: 0.5, V_t: 1.0e-5, K_q: 0.00333, K_ce: 1.0e-13, u_max: 0.01, beta: 1.0e+9, p0: 0.0}
controllers:
  - name: dec
    type: decentralized
    period: 10           # 1 ms: the local regulators are designed for this sampling period
    parameters:
      model: hydraulic6
      # the controller's actuator model = the plant's actuator FMUs; M = 1e-6: in mode 1 the
      # actuator FMUs carry no moving inertia of their own (the robot's links are the load)
      actuators:
        - {disp: 5.0e-5, B: 20.0, V_t: 2.5e-4, K_q: 0.0333, K_ce: 2.0e-12, M: 1.0e-6, beta: 1.0e+9, u_max: 0.01}
        - {disp: 5.0e-5, B: 20.0, V_t: 2.5e-4, K_q: 0.0333, K_ce: 2.0e-12, M: 1.0e-6, beta: 1.0e+9, u_max: 0.01}
        - {disp: 5.0e-4, B: 2000.0, V_t: 2.5e-4, K_q: 0.0333, K_ce: 2.0e-12, M: 1.0e-6, beta: 1.0e+9, u_max: 0.01}
        - {disp: 2.0e-6, B: 0.5, V_t: 1.0e-5, K_q: 0.00333, K_ce: 1.0e-13, M: 1.0e-6, beta: 1.0e+9, u_max: 0.01}
        - {disp: 2.0e-6, B: 0.5, V_t: 1.0e-5, K_q: 0.00333, K_ce: 1.0e-13, M: 1.0e-6, beta: 1.0e+9, u_max: 0.01}
        - {disp: 2.0e-6, B: 0.5, V_t: 1.0e-5, K_q: 0.00333, K_ce: 1.0e-13, M: 1.0e-6, beta: 1.0e+9, u_max: 0.01}
      A: [0.0, 1.14, 1.342]     # m (seed 004)
      B: [-0.31, 1.14, 1.65]    # m (seed 004)
      T: 0.8                    # s (seed 004), triangular velocity profile
      q_wrist: [0.0, -1.57, 0.0]
      Pi: 5.0                   # 1/s (seed 004 Table 2)
      payloads: [0.0, 2.5, 5.0, 7.5, 10.0]
      adaptive: false
      payload_design: 10.0     # kg: the payload the fixed gains and u0 assume
      estimator_gain: 1.0
      estimator_eps: 1.0
connections:
  - {from: "robot.q[1]", to: act1.x_load}
  - {from: "robot.qd[1]", to: act1.v_load}
  - {from: act1.tau, to: "robot.tau[1]"}
  - {from: act1.p, to: "dec.p[1]"}
  - {from: act1.tau, to: "dec.P[1]"}
  - {from: "dec.u[1]", to: act1.u}
  - {from: "robot.q[1]", to: "dec.q[1]"}
  - {from: "robot.qd[1]", to: "dec.dq[1]"}
  - {from: "robot.q[2]", to: act2.x_load}
  - {from: "robot.qd[2]", to: act2.v_load}
  - {from: act2.tau, to: "robot.tau[2]"}
  - {from: act2.p, to: "dec.p[2]"}
  - {from: act2.tau, to: "dec.P[2]"}
  - {from: "dec.u[2]", to: act2.u}
  - {from: "robot.q[2]", to: "dec.q[2]"}
  - {from: "robot.qd[2]", to: "dec.dq[2]"}
  - {from: "robot.q[3]", to: act3.x_load}
  - {from: "robot.qd[3]", to: act3.v_load}
  - {from: act3.tau, to: "robot.tau[3]"}
  - {from: act3.p, to: "dec.p[3]"}
  - {from: act3.tau, to: "dec.P[3]"}
  - {from: "dec.u[3]", to: act3.u}
  - {from: "robot.q[3]", to: "dec.q[3]"}
  - {from: "robot.qd[3]", to: "dec.dq[3]"}
  - {from: "robot.q[4]", to: act4.x_load}
  - {from: "robot.qd[4]", to: act4.v_load}
  - {from: act4.tau, to: "robot.tau[4]"}
  - {from: act4.p, to: "dec.p[4]"}
  - {from: act4.tau, to: "dec.P[4]"}
  - {from: "dec.u[4]", to: act4.u}
  - {from: "robot.q[4]", to: "dec.q[4]"}
  - {from: "robot.qd[4]", to: "dec.dq[4]"}
  - {from: "robot.q[5]", to: act5.x_load}
  - {from: "robot.qd[5]", to: act5.v_load}
  - {from: act5.tau, to: "robot.tau[5]"}
  - {from: act5.p, to: "dec.p[5]"}
  - {from: act5.tau, to: "dec.P[5]"}
  - {from: "dec.u[5]", to: act5.u}
  - {from: "robot.q[5]", to: "dec.q[5]"}
  - {from: "robot.qd[5]", to: "dec.dq[5]"}
  - {from: "robot.q[6]", to: act6.x_load}
  - {from: "robot.qd[6]", to: act6.v_load}
  - {from: act6.tau, to: "robot.tau[6]"}
  - {from: act6.p, to: "dec.p[6]"}
  - {from: act6.tau, to: "dec.P[6]"}
  - {from: "dec.u[6]", to: act6.u}
  - {from: "robot.q[6]", to: "dec.q[6]"}
  - {from: "robot.qd[6]", to: "dec.dq[6]"}
record:
  path: traces/seed004_fixed10_carry0kg.mcap
  every: 10            # every 1 ms
metrics:
  - {name: track_q2, kind: tracking, signal: 'robot.q[2]', reference: 'dec.q_nom[2]'}   # rad
  - {name: track_q5, kind: tracking, signal: 'robot.q[5]', reference: 'dec.q_nom[5]'}   # rad
  - {name: end_x, kind: steady_state, signal: 'robot.p[1]', target: -0.31, window: 0.01}   # B_x - x over the last 10 ms
  - {name: end_z, kind: steady_state, signal: 'robot.p[3]', target: 1.65, window: 0.01}    # B_z - z
report:
  paper: seed 004
  title: "Fig. 3: fixed gains for 10 kg, carrying nothing"
  notes: ../docs/reproduction/notes/seed004.md
  short: {run.stop_time: 0.1}
  claims:
    - claim: "Fig. 3: fixed gains and nominal control for the wrong payload track poorly ('local gains too high'); joint 2's largest error (rad)"
      metric: track_q2 max
      tolerance: {min: 1.0e-2}
      why: "'poor' read as an order of magnitude above the adaptive runs' 1e-3 rad (Fig. 3)"
    - claim: "... and joint 5's"
      metric: track_q5 max
      tolerance: {min: 1.0e-2}
      why: "as joint 2"
    - claim: "the tool misses B at 1 s: B_z - z"
      metric: end_z error
      why: "shown: how far the wrong feed-forward leaves the tool (the paper gives no number)"
  figures:
    - signals: ['robot.q[2]', 'dec.q_nom[2]', 'robot.q[5]', 'dec.q_nom[5]']
      with: [seed004_adaptive_0kg]
      caption: "Compare with Fig. 3 of the paper (fixed gains for 10 kg, no payload: 'tracking is poor'), drawn beside the adaptive run with no payload."
