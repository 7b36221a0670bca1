<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="phantom"
  guid="{5b7e2c19-3f4d-4a6e-9c21-phantom00001}"
  description="Phantom Premium 1.5 (seed 001) with its three revolute joints: the published 3-R kinematics, link inertia lumped at the tip and the joints, the hand force an input"
  generationTool="cosim"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="phantom" canHandleVariableCommunicationStepSize="true"/>

  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="F_fb[1]" valueReference="0" causality="input" variability="continuous" description="Cartesian force the device's motors are commanded to apply at the tip (the coupling's feedback), axis x">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="F_fb[2]" valueReference="1" causality="input" variability="continuous" description="Cartesian force the device's motors are commanded to apply at the tip (the coupling's feedback), axis y">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="F_fb[3]" valueReference="2" causality="input" variability="continuous" description="Cartesian force the device's motors are commanded to apply at the tip (the coupling's feedback), axis z">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="F_h[1]" valueReference="3" causality="input" variability="continuous" description="force of the hand on the tip (controllers.human), axis x">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="F_h[2]" valueReference="4" causality="input" variability="continuous" description="force of the hand on the tip (controllers.human), axis y">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="F_h[3]" valueReference="5" causality="input" variability="continuous" description="force of the hand on the tip (controllers.human), axis z">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="p[1]" valueReference="6" causality="output" variability="continuous" initial="calculated" description="tip position, origin + fk(q), axis x">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="p[2]" valueReference="7" causality="output" variability="continuous" initial="calculated" description="tip position, origin + fk(q), axis y">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="p[3]" valueReference="8" causality="output" variability="continuous" initial="calculated" description="tip position, origin + fk(q), axis z">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="v[1]" valueReference="9" causality="output" variability="continuous" initial="calculated" description="tip velocity J(q) qd, axis x">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="v[2]" valueReference="10" causality="output" variability="continuous" initial="calculated" description="tip velocity J(q) qd, axis y">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="v[3]" valueReference="11" causality="output" variability="continuous" initial="calculated" description="tip velocity J(q) qd, axis z">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="q[1]" valueReference="12" causality="output" variability="continuous" initial="calculated" description="joint angle 1">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="q[2]" valueReference="13" causality="output" variability="continuous" initial="calculated" description="joint angle 2">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="q[3]" valueReference="14" causality="output" variability="continuous" initial="calculated" description="joint angle 3">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="qd[1]" valueReference="15" causality="output" variability="continuous" initial="calculated" description="joint rate 1">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="qd[2]" valueReference="16" causality="output" variability="continuous" initial="calculated" description="joint rate 2">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="qd[3]" valueReference="17" causality="output" variability="continuous" initial="calculated" description="joint rate 3">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="tau[1]" valueReference="18" causality="output" variability="continuous" initial="calculated" description="motor torque J^T F_applied, joint 1">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="tau[2]" valueReference="19" causality="output" variability="continuous" initial="calculated" description="motor torque J^T F_applied, joint 2">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="tau[3]" valueReference="20" causality="output" variability="continuous" initial="calculated" description="motor torque J^T F_applied, joint 3">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="F_applied[1]" valueReference="21" causality="output" variability="continuous" initial="calculated" description="force the motors apply at the tip after saturation to |F| &lt;= F_max, axis x">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="F_applied[2]" valueReference="22" causality="output" variability="continuous" initial="calculated" description="force the motors apply at the tip after saturation to |F| &lt;= F_max, axis y">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="F_applied[3]" valueReference="23" causality="output" variability="continuous" initial="calculated" description="force the motors apply at the tip after saturation to |F| &lt;= F_max, axis z">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="saturated" valueReference="24" causality="output" variability="discrete" initial="calculated" description="1 while |F_fb| &gt; F_max (the force is scaled down), else 0">
      <Integer />
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="l1" valueReference="25" causality="parameter" variability="fixed" description="length of link 1 (upper arm; Cavusoglu, Feygin, Tendick, Presence 2002: PHANToM Premium 1.5)">
      <Real unit="m" start="0.215" min="0.001"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="l2" valueReference="26" causality="parameter" variability="fixed" description="length of link 2 (forearm to the tip; same source)">
      <Real unit="m" start="0.215" min="0.001"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="m_tip" valueReference="27" causality="parameter" variability="fixed" description="apparent mass of the device lumped at the tip (Phantom Premium 1.5 spec: &lt; 75 g)">
      <Real unit="kg" start="0.075" min="0"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="m_h" valueReference="28" causality="parameter" variability="fixed" description="mass of the hand and arm moving with the tip (chosen)">
      <Real unit="kg" start="0.5" min="0"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="I_j" valueReference="29" causality="parameter" variability="fixed" description="rotor and link inertia about each joint axis, one value for the three (chosen)">
      <Real unit="kg.m2" start="0.0005" min="1e-9"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="b_j" valueReference="30" causality="parameter" variability="fixed" description="viscous joint friction (chosen)">
      <Real unit="N.m.s/rad" start="0.0005" min="0"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="F_c" valueReference="31" causality="parameter" variability="fixed" description="Coulomb back-drive friction at the tip (Phantom Premium 1.5 spec: 0.04 N)">
      <Real unit="N" start="0.04" min="0"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="v_eps" valueReference="32" causality="parameter" variability="fixed" description="friction regularisation speed (chosen)">
      <Real unit="m/s" start="0.001" min="1e-9"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="F_max" valueReference="33" causality="parameter" variability="tunable" description="force saturation, the device's peak force (Phantom Premium 1.5 spec: 8.5 N)">
      <Real unit="N" start="8.5" min="0"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="origin[1]" valueReference="34" causality="parameter" variability="fixed" description="tip position at q = 0 (the home pose), axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="origin[2]" valueReference="35" causality="parameter" variability="fixed" description="tip position at q = 0 (the home pose), axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="origin[3]" valueReference="36" causality="parameter" variability="fixed" description="tip position at q = 0 (the home pose), axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="q0[1]" valueReference="37" causality="parameter" variability="fixed" description="initial joint angle 1">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="q0[2]" valueReference="38" causality="parameter" variability="fixed" description="initial joint angle 2">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 40 -->
    <ScalarVariable name="q0[3]" valueReference="39" causality="parameter" variability="fixed" description="initial joint angle 3">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 41 -->
    <ScalarVariable name="substeps" valueReference="40" causality="parameter" variability="fixed" description="minimum RK4 sub-steps per communication step">
      <Integer start="1" min="1"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies=""/>
      <Unknown index="13" dependencies=""/>
      <Unknown index="14" dependencies=""/>
      <Unknown index="15" dependencies=""/>
      <Unknown index="16" dependencies=""/>
      <Unknown index="17" dependencies=""/>
      <Unknown index="18" dependencies=""/>
      <Unknown index="19" dependencies="1 2 3"/>
      <Unknown index="20" dependencies="1 2 3"/>
      <Unknown index="21" dependencies="1 2 3"/>
      <Unknown index="22" dependencies="1 2 3"/>
      <Unknown index="23" dependencies="1 2 3"/>
      <Unknown index="24" dependencies="1 2 3"/>
      <Unknown index="25" dependencies="1 2 3"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
      <Unknown index="24"/>
      <Unknown index="25"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
