<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="hydraulic_cylinder"
  guid="{9d1c7e52-2a4b-4e6f-b7c3-hydcyl000001}"
  description="Servovalve-controlled hydraulic cylinder actuator, third-order linear model with input saturation (seed 004, eq. 1)"
  generationTool="cosim"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="hydraulic_cylinder" canHandleVariableCommunicationStepSize="true"/>

  <UnitDefinitions>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="Pa"><BaseUnit kg="1" m="-1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m2"><BaseUnit m="2"/></Unit>
    <Unit name="m3"><BaseUnit m="3"/></Unit>
    <Unit name="m3/(s.A)"><BaseUnit m="3" s="-1" A="-1"/></Unit>
    <Unit name="m3/(s.Pa)"><BaseUnit kg="-1" m="4" s="1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="0.2" stepSize="0.0001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous" description="servovalve coil current (before the saturation N(u))">
      <Real unit="A" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="x_load" valueReference="1" causality="input" variability="continuous" description="piston travel imposed by the driven joint (mode 1 only)">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="v_load" valueReference="2" causality="input" variability="continuous" description="piston travel rate imposed by the driven joint (mode 1 only)">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="P_load" valueReference="3" causality="input" variability="continuous" description="load force opposing the actuator, eq. 1's P_i (mode 0 only)">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="x" valueReference="4" causality="output" variability="continuous" initial="calculated" description="piston travel, state 1 of eq. 1 (mode 1: = x_load)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="v" valueReference="5" causality="output" variability="continuous" initial="calculated" description="piston travel rate, state 2 of eq. 1 (mode 1: = v_load)">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="p" valueReference="6" causality="output" variability="continuous" initial="calculated" description="load pressure (chamber A minus chamber B), state 3 of eq. 1">
      <Real unit="Pa"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="tau" valueReference="7" causality="output" variability="continuous" initial="calculated" description="force the actuator exerts on the joint: disp p - B v">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="u_sat" valueReference="8" causality="output" variability="continuous" initial="calculated" description="saturated valve current N(u) = clamp(u, -u_max, u_max)">
      <Real unit="A"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="mode" valueReference="9" causality="parameter" variability="fixed" description="0: stand-alone third-order model of eq. 1 (own inertia M, load input P_load); 1: coupled to a joint (x_load, v_load in, tau out; only p is integrated)">
      <Integer start="0" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="disp" valueReference="10" causality="parameter" variability="fixed" description="piston area">
      <Real unit="m2" start="0.0005" min="1e-12"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="M" valueReference="11" causality="parameter" variability="fixed" description="moving mass: piston plus reflected load (mode 0)">
      <Real unit="kg" start="25.0" min="1e-12"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="B" valueReference="12" causality="parameter" variability="fixed" description="viscous friction of the actuator">
      <Real unit="N.s/m" start="2000.0" min="0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="beta" valueReference="13" causality="parameter" variability="fixed" description="effective bulk modulus of the oil">
      <Real unit="Pa" start="1000000000.0" min="1"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="V_t" valueReference="14" causality="parameter" variability="fixed" description="total oil volume of both chambers and lines">
      <Real unit="m3" start="0.00025" min="1e-12"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="K_q" valueReference="15" causality="parameter" variability="fixed" description="servovalve flow gain (flow per coil current)">
      <Real unit="m3/(s.A)" start="0.0333" min="0"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="K_ce" valueReference="16" causality="parameter" variability="fixed" description="total flow-pressure coefficient: valve K_c plus leakage">
      <Real unit="m3/(s.Pa)" start="2e-12" min="0"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="u_max" valueReference="17" causality="parameter" variability="fixed" description="rated valve current, the amplitude limit of N(u)">
      <Real unit="A" start="0.01" min="1e-12"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="x0" valueReference="18" causality="parameter" variability="fixed" description="initial piston travel (mode 0)">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="v0" valueReference="19" causality="parameter" variability="fixed" description="initial piston travel rate (mode 0)">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="p0" valueReference="20" causality="parameter" variability="fixed" description="initial load pressure">
      <Real unit="Pa" start="0"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="substeps" valueReference="21" causality="parameter" variability="fixed" description="minimum RK4 sub-steps per communication step (more are taken when the hydraulic natural frequency needs them)">
      <Integer start="1" min="1"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="5" dependencies="2"/>
      <Unknown index="6" dependencies="3"/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies="3"/>
      <Unknown index="9" dependencies="1"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="9"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
