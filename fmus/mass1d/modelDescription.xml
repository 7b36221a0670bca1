<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="mass1d"
  guid="{6a0c3f4e-1d2b-4c8e-9f10-mass1d000001}"
  description="One-DOF mass on a base force/torque sensor (seed 002, Fig. 2, eq. 8-10)"
  generationTool="cosim"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="mass1d" canHandleVariableCommunicationStepSize="true"/>

  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="F" valueReference="0" causality="input" variability="continuous" description="actuator force on the mass">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="F_ext" valueReference="1" causality="input" variability="continuous" description="external force on the mass">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="x" valueReference="2" causality="output" variability="continuous" initial="calculated" description="position of the mass">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="v" valueReference="3" causality="output" variability="continuous" initial="calculated" description="velocity of the mass">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="a" valueReference="4" causality="output" variability="continuous" initial="calculated" description="acceleration of the mass, eq. 8">
      <Real unit="m/s2"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="F_b" valueReference="5" causality="output" variability="continuous" initial="calculated" description="force measured by the base sensor, eq. 9: F_b = F_ext - M a (= -F, eq. 10)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="M" valueReference="6" causality="parameter" variability="tunable" description="mass">
      <Real unit="kg" start="2" min="1e-9"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="x0" valueReference="7" causality="parameter" variability="fixed" description="initial position">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="v0" valueReference="8" causality="parameter" variability="fixed" description="initial velocity">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="substeps" valueReference="9" causality="parameter" variability="fixed" description="integrator sub-steps per communication step">
      <Integer start="1" min="1"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies="1 2"/>
      <Unknown index="6" dependencies="1"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
