<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="beam"
  guid="{e81f4b6a-93d2-4c07-b5e8-beam00000001}"
  description="Flexible aluminium cantilever (seed 003) as a contact environment: modal Euler-Bernoulli model with penalty contact"
  generationTool="cosim"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="beam" canHandleVariableCommunicationStepSize="true"/>

  <UnitDefinitions>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="N.m/rad"><BaseUnit kg="1" m="2" s="-2" rad="-1"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="Pa"><BaseUnit kg="1" m="-1" s="-2"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="kg/m3"><BaseUnit kg="1" m="-3"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="p[1]" valueReference="0" causality="input" variability="continuous" description="tool-tip position, world axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="p[2]" valueReference="1" causality="input" variability="continuous" description="tool-tip position, world axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="p[3]" valueReference="2" causality="input" variability="continuous" description="tool-tip position, world axis z">
      <Real unit="m" start="1.0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="v[1]" valueReference="3" causality="input" variability="continuous" description="tool-tip velocity, world axis x">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="v[2]" valueReference="4" causality="input" variability="continuous" description="tool-tip velocity, world axis y">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="v[3]" valueReference="5" causality="input" variability="continuous" description="tool-tip velocity, world axis z">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="F[1]" valueReference="6" causality="output" variability="continuous" initial="calculated" description="contact force of the beam on the tool tip, world axis x (along the deflected surface normal)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="F[2]" valueReference="7" causality="output" variability="continuous" initial="calculated" description="contact force of the beam on the tool tip, world axis y (along the deflected surface normal)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="F[3]" valueReference="8" causality="output" variability="continuous" initial="calculated" description="contact force of the beam on the tool tip, world axis z (along the deflected surface normal)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="F[4]" valueReference="9" causality="output" variability="continuous" initial="calculated" description="contact torque on the tip about the contact point, axis x: always 0 (point contact)">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="F[5]" valueReference="10" causality="output" variability="continuous" initial="calculated" description="contact torque on the tip about the contact point, axis y: always 0 (point contact)">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="F[6]" valueReference="11" causality="output" variability="continuous" initial="calculated" description="contact torque on the tip about the contact point, axis z: always 0 (point contact)">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="f_n" valueReference="12" causality="output" variability="continuous" initial="calculated" description="normal contact force: max(0, K_c delta + D_c d(delta)/dt) while delta &gt; 0 (bonded: K_c delta + D_c d(delta)/dt, of either sign, while over the beam)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="delta" valueReference="13" causality="output" variability="continuous" initial="calculated" description="penetration of the tip below the deflected top surface (0 out of contact; bonded: negative when the tip is above the surface)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="xi" valueReference="14" causality="output" variability="continuous" initial="calculated" description="contact position along the beam from the clamp: p[1] - origin[1], clamped to [0, L] (eq. 1's x_c)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="w_c" valueReference="15" causality="output" variability="continuous" initial="calculated" description="deflection of the beam at xi (+z up)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="theta" valueReference="16" causality="output" variability="continuous" initial="calculated" description="angle of the beam's tangent at xi to the x axis, atan(dw/dx) (eq. 1's theta)">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="w_tip" valueReference="17" causality="output" variability="continuous" initial="calculated" description="deflection of the free end">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="in_contact" valueReference="18" causality="output" variability="discrete" initial="calculated" description="1 while the tip presses on the beam (bonded: while it is over the beam), else 0">
      <Integer />
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="k_point" valueReference="19" causality="output" variability="continuous" initial="calculated" description="static stiffness of the beam for a load at xi from the modes kept (0 at the clamp, where it is infinite)">
      <Real unit="N/m"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="I_eq" valueReference="20" causality="output" variability="continuous" initial="calculated" description="eq. 1's rotational inertia I(x_c) = k_eq / w_1^2 (chosen reduction, see docs)">
      <Real unit="kg.m2"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="d_eq" valueReference="21" causality="output" variability="continuous" initial="calculated" description="eq. 1's rotational damping d(x_c) = 2 zeta k_eq / w_1">
      <Real unit="N.m.s/rad"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="k_eq" valueReference="22" causality="output" variability="continuous" initial="calculated" description="eq. 1's rotational stiffness k(x_c) = x_c^2 k_point">
      <Real unit="N.m/rad"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="f_1" valueReference="23" causality="output" variability="continuous" initial="calculated" description="first natural frequency of the modal model (w_1 / 2 pi)">
      <Real unit="Hz"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="n_modes" valueReference="24" causality="parameter" variability="fixed" description="number of Euler-Bernoulli cantilever modes kept (1..8)">
      <Integer start="4" min="1" max="8"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="E" valueReference="25" causality="parameter" variability="fixed" description="Young's modulus (aluminium)">
      <Real unit="Pa" start="70000000000.0" min="1"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="rho" valueReference="26" causality="parameter" variability="fixed" description="density (aluminium)">
      <Real unit="kg/m3" start="2700.0" min="1e-9"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="L" valueReference="27" causality="parameter" variability="fixed" description="free length from the clamp (chosen: not in seed 003)">
      <Real unit="m" start="0.5" min="1e-9"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="width" valueReference="28" causality="parameter" variability="fixed" description="width along y (chosen: not in seed 003)">
      <Real unit="m" start="0.05" min="1e-9"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="thickness" valueReference="29" causality="parameter" variability="fixed" description="thickness along z (chosen: not in seed 003)">
      <Real unit="m" start="0.005" min="1e-9"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="zeta" valueReference="30" causality="parameter" variability="fixed" description="modal damping ratio, every mode (chosen)">
      <Real unit="1" start="0.01" min="0"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="K_c" valueReference="31" causality="parameter" variability="tunable" description="contact stiffness between tool tip and beam surface (chosen)">
      <Real unit="N/m" start="50000.0" min="0"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="D_c" valueReference="32" causality="parameter" variability="tunable" description="contact damping (chosen)">
      <Real unit="N.s/m" start="50.0" min="0"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="origin[1]" valueReference="33" causality="parameter" variability="fixed" description="point of the top surface at the clamp, mid-width, world axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="origin[2]" valueReference="34" causality="parameter" variability="fixed" description="point of the top surface at the clamp, mid-width, world axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="origin[3]" valueReference="35" causality="parameter" variability="fixed" description="point of the top surface at the clamp, mid-width, world axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="w0_tip" valueReference="36" causality="parameter" variability="fixed" description="initial tip deflection, in the static shape of a tip load, released at rest at t = 0">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="substeps" valueReference="37" causality="parameter" variability="fixed" description="minimum RK4 sub-steps per communication step (more are taken when the highest mode or the contact needs them)">
      <Integer start="1" min="1"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="bonded" valueReference="38" causality="parameter" variability="fixed" description="false: unilateral contact (pushes only, opens when the tip lifts off); true: the tip is bonded to the beam (the spring and damper also pull), as in seed 003's eq. 16-17">
      <Boolean start="false"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="7" dependencies="1 2 3 4 5 6"/>
      <Unknown index="8" dependencies="1 2 3 4 5 6"/>
      <Unknown index="9" dependencies="1 2 3 4 5 6"/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies=""/>
      <Unknown index="13" dependencies="1 2 3 4 5 6"/>
      <Unknown index="14" dependencies="1 2 3"/>
      <Unknown index="15" dependencies="1 2 3"/>
      <Unknown index="16" dependencies="1 2 3"/>
      <Unknown index="17" dependencies="1 2 3"/>
      <Unknown index="18" dependencies=""/>
      <Unknown index="19" dependencies="1 2 3 4 5 6"/>
      <Unknown index="20" dependencies="1 2 3"/>
      <Unknown index="21" dependencies="1 2 3"/>
      <Unknown index="22" dependencies="1 2 3"/>
      <Unknown index="23" dependencies="1 2 3"/>
      <Unknown index="24" dependencies=""/>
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
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
