<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="contact"
  guid="{3b7e2a10-5c4d-4f1e-8a21-contact00001}"
  description="Planar unilateral penalty contact surfaces (up to 4) with Coulomb friction; object stiffnesses of seed 000 Table 1"
  generationTool="cosim"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="contact" canHandleVariableCommunicationStepSize="true"/>

  <UnitDefinitions>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="p[1]" valueReference="0" causality="input" variability="continuous" description="end-effector position, world axis 1">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="p[2]" valueReference="1" causality="input" variability="continuous" description="end-effector position, world axis 2">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="p[3]" valueReference="2" causality="input" variability="continuous" description="end-effector position, world axis 3">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="v[1]" valueReference="3" causality="input" variability="continuous" description="end-effector velocity, world axis 1">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="v[2]" valueReference="4" causality="input" variability="continuous" description="end-effector velocity, world axis 2">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="v[3]" valueReference="5" causality="input" variability="continuous" description="end-effector velocity, world axis 3">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="F[1]" valueReference="6" causality="output" variability="continuous" initial="calculated" description="contact force on the end-effector, world axis 1 (sum over surfaces)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="F[2]" valueReference="7" causality="output" variability="continuous" initial="calculated" description="contact force on the end-effector, world axis 2 (sum over surfaces)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="F[3]" valueReference="8" causality="output" variability="continuous" initial="calculated" description="contact force on the end-effector, world axis 3 (sum over surfaces)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="F[4]" valueReference="9" causality="output" variability="continuous" initial="calculated" description="contact torque on the end-effector about the contact point, axis 1: always 0 (point contact)">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="F[5]" valueReference="10" causality="output" variability="continuous" initial="calculated" description="contact torque on the end-effector about the contact point, axis 2: always 0 (point contact)">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="F[6]" valueReference="11" causality="output" variability="continuous" initial="calculated" description="contact torque on the end-effector about the contact point, axis 3: always 0 (point contact)">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="delta[1]" valueReference="12" causality="output" variability="continuous" initial="calculated" description="penetration of surface 1: (point - p).normal, 0 when out of contact or disabled">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="delta[2]" valueReference="13" causality="output" variability="continuous" initial="calculated" description="penetration of surface 2: (point - p).normal, 0 when out of contact or disabled">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="delta[3]" valueReference="14" causality="output" variability="continuous" initial="calculated" description="penetration of surface 3: (point - p).normal, 0 when out of contact or disabled">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="delta[4]" valueReference="15" causality="output" variability="continuous" initial="calculated" description="penetration of surface 4: (point - p).normal, 0 when out of contact or disabled">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="f_n[1]" valueReference="16" causality="output" variability="continuous" initial="calculated" description="normal force of surface 1: max(0, K delta + D d(delta)/dt) while delta &gt; 0">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="f_n[2]" valueReference="17" causality="output" variability="continuous" initial="calculated" description="normal force of surface 2: max(0, K delta + D d(delta)/dt) while delta &gt; 0">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="f_n[3]" valueReference="18" causality="output" variability="continuous" initial="calculated" description="normal force of surface 3: max(0, K delta + D d(delta)/dt) while delta &gt; 0">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="f_n[4]" valueReference="19" causality="output" variability="continuous" initial="calculated" description="normal force of surface 4: max(0, K delta + D d(delta)/dt) while delta &gt; 0">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="K_eff[1]" valueReference="20" causality="output" variability="continuous" initial="calculated" description="stiffness surface 1 uses now: the preset's if s1_preset &gt; 0, else s1_K">
      <Real unit="N/m"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="K_eff[2]" valueReference="21" causality="output" variability="continuous" initial="calculated" description="stiffness surface 2 uses now: the preset's if s2_preset &gt; 0, else s2_K">
      <Real unit="N/m"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="K_eff[3]" valueReference="22" causality="output" variability="continuous" initial="calculated" description="stiffness surface 3 uses now: the preset's if s3_preset &gt; 0, else s3_K">
      <Real unit="N/m"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="K_eff[4]" valueReference="23" causality="output" variability="continuous" initial="calculated" description="stiffness surface 4 uses now: the preset's if s4_preset &gt; 0, else s4_K">
      <Real unit="N/m"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="n_surfaces" valueReference="24" causality="parameter" variability="tunable" description="number of active surfaces: surfaces 1..n_surfaces act, the others do nothing (0 = free space)">
      <Integer start="1" min="0" max="4"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="v_eps" valueReference="25" causality="parameter" variability="fixed" description="friction regularisation: below this tangential speed the Coulomb force grows linearly from 0">
      <Real unit="m/s" start="0.001" min="1e-9"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="s1_preset" valueReference="26" causality="parameter" variability="tunable" description="surface 1 stiffness preset: 0 custom (use s1_K), 1 sponge 300 N/m, 2 book 3000 N/m, 3 desk 6000 N/m (seed 000, Table 1)">
      <Integer start="0" min="0" max="3"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="s1_K" valueReference="27" causality="parameter" variability="tunable" description="surface 1 stiffness when s1_preset = 0">
      <Real unit="N/m" start="3000" min="0"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="s1_D" valueReference="28" causality="parameter" variability="tunable" description="surface 1 damping">
      <Real unit="N.s/m" start="10" min="0"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="s1_mu" valueReference="29" causality="parameter" variability="tunable" description="surface 1 Coulomb friction coefficient">
      <Real unit="1" start="0" min="0"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="s1_point[1]" valueReference="30" causality="parameter" variability="tunable" description="surface 1: a point of the plane, world axis 1">
      <Real unit="m" start="0.02"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="s1_point[2]" valueReference="31" causality="parameter" variability="tunable" description="surface 1: a point of the plane, world axis 2">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="s1_point[3]" valueReference="32" causality="parameter" variability="tunable" description="surface 1: a point of the plane, world axis 3">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="s1_normal[1]" valueReference="33" causality="parameter" variability="tunable" description="surface 1: outward normal (towards free space, normalised by the model), world axis 1">
      <Real unit="1" start="-1"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="s1_normal[2]" valueReference="34" causality="parameter" variability="tunable" description="surface 1: outward normal (towards free space, normalised by the model), world axis 2">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="s1_normal[3]" valueReference="35" causality="parameter" variability="tunable" description="surface 1: outward normal (towards free space, normalised by the model), world axis 3">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="s2_preset" valueReference="36" causality="parameter" variability="tunable" description="surface 2 stiffness preset: 0 custom (use s2_K), 1 sponge 300 N/m, 2 book 3000 N/m, 3 desk 6000 N/m (seed 000, Table 1)">
      <Integer start="0" min="0" max="3"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="s2_K" valueReference="37" causality="parameter" variability="tunable" description="surface 2 stiffness when s2_preset = 0">
      <Real unit="N/m" start="3000" min="0"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="s2_D" valueReference="38" causality="parameter" variability="tunable" description="surface 2 damping">
      <Real unit="N.s/m" start="10" min="0"/>
    </ScalarVariable>
    <!-- index 40 -->
    <ScalarVariable name="s2_mu" valueReference="39" causality="parameter" variability="tunable" description="surface 2 Coulomb friction coefficient">
      <Real unit="1" start="0" min="0"/>
    </ScalarVariable>
    <!-- index 41 -->
    <ScalarVariable name="s2_point[1]" valueReference="40" causality="parameter" variability="tunable" description="surface 2: a point of the plane, world axis 1">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 42 -->
    <ScalarVariable name="s2_point[2]" valueReference="41" causality="parameter" variability="tunable" description="surface 2: a point of the plane, world axis 2">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 43 -->
    <ScalarVariable name="s2_point[3]" valueReference="42" causality="parameter" variability="tunable" description="surface 2: a point of the plane, world axis 3">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 44 -->
    <ScalarVariable name="s2_normal[1]" valueReference="43" causality="parameter" variability="tunable" description="surface 2: outward normal (towards free space, normalised by the model), world axis 1">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 45 -->
    <ScalarVariable name="s2_normal[2]" valueReference="44" causality="parameter" variability="tunable" description="surface 2: outward normal (towards free space, normalised by the model), world axis 2">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 46 -->
    <ScalarVariable name="s2_normal[3]" valueReference="45" causality="parameter" variability="tunable" description="surface 2: outward normal (towards free space, normalised by the model), world axis 3">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 47 -->
    <ScalarVariable name="s3_preset" valueReference="46" causality="parameter" variability="tunable" description="surface 3 stiffness preset: 0 custom (use s3_K), 1 sponge 300 N/m, 2 book 3000 N/m, 3 desk 6000 N/m (seed 000, Table 1)">
      <Integer start="0" min="0" max="3"/>
    </ScalarVariable>
    <!-- index 48 -->
    <ScalarVariable name="s3_K" valueReference="47" causality="parameter" variability="tunable" description="surface 3 stiffness when s3_preset = 0">
      <Real unit="N/m" start="3000" min="0"/>
    </ScalarVariable>
    <!-- index 49 -->
    <ScalarVariable name="s3_D" valueReference="48" causality="parameter" variability="tunable" description="surface 3 damping">
      <Real unit="N.s/m" start="10" min="0"/>
    </ScalarVariable>
    <!-- index 50 -->
    <ScalarVariable name="s3_mu" valueReference="49" causality="parameter" variability="tunable" description="surface 3 Coulomb friction coefficient">
      <Real unit="1" start="0" min="0"/>
    </ScalarVariable>
    <!-- index 51 -->
    <ScalarVariable name="s3_point[1]" valueReference="50" causality="parameter" variability="tunable" description="surface 3: a point of the plane, world axis 1">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 52 -->
    <ScalarVariable name="s3_point[2]" valueReference="51" causality="parameter" variability="tunable" description="surface 3: a point of the plane, world axis 2">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 53 -->
    <ScalarVariable name="s3_point[3]" valueReference="52" causality="parameter" variability="tunable" description="surface 3: a point of the plane, world axis 3">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 54 -->
    <ScalarVariable name="s3_normal[1]" valueReference="53" causality="parameter" variability="tunable" description="surface 3: outward normal (towards free space, normalised by the model), world axis 1">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 55 -->
    <ScalarVariable name="s3_normal[2]" valueReference="54" causality="parameter" variability="tunable" description="surface 3: outward normal (towards free space, normalised by the model), world axis 2">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 56 -->
    <ScalarVariable name="s3_normal[3]" valueReference="55" causality="parameter" variability="tunable" description="surface 3: outward normal (towards free space, normalised by the model), world axis 3">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 57 -->
    <ScalarVariable name="s4_preset" valueReference="56" causality="parameter" variability="tunable" description="surface 4 stiffness preset: 0 custom (use s4_K), 1 sponge 300 N/m, 2 book 3000 N/m, 3 desk 6000 N/m (seed 000, Table 1)">
      <Integer start="0" min="0" max="3"/>
    </ScalarVariable>
    <!-- index 58 -->
    <ScalarVariable name="s4_K" valueReference="57" causality="parameter" variability="tunable" description="surface 4 stiffness when s4_preset = 0">
      <Real unit="N/m" start="3000" min="0"/>
    </ScalarVariable>
    <!-- index 59 -->
    <ScalarVariable name="s4_D" valueReference="58" causality="parameter" variability="tunable" description="surface 4 damping">
      <Real unit="N.s/m" start="10" min="0"/>
    </ScalarVariable>
    <!-- index 60 -->
    <ScalarVariable name="s4_mu" valueReference="59" causality="parameter" variability="tunable" description="surface 4 Coulomb friction coefficient">
      <Real unit="1" start="0" min="0"/>
    </ScalarVariable>
    <!-- index 61 -->
    <ScalarVariable name="s4_point[1]" valueReference="60" causality="parameter" variability="tunable" description="surface 4: a point of the plane, world axis 1">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 62 -->
    <ScalarVariable name="s4_point[2]" valueReference="61" causality="parameter" variability="tunable" description="surface 4: a point of the plane, world axis 2">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 63 -->
    <ScalarVariable name="s4_point[3]" valueReference="62" causality="parameter" variability="tunable" description="surface 4: a point of the plane, world axis 3">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 64 -->
    <ScalarVariable name="s4_normal[1]" valueReference="63" causality="parameter" variability="tunable" description="surface 4: outward normal (towards free space, normalised by the model), world axis 1">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 65 -->
    <ScalarVariable name="s4_normal[2]" valueReference="64" causality="parameter" variability="tunable" description="surface 4: outward normal (towards free space, normalised by the model), world axis 2">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <!-- index 66 -->
    <ScalarVariable name="s4_normal[3]" valueReference="65" causality="parameter" variability="tunable" description="surface 4: outward normal (towards free space, normalised by the model), world axis 3">
      <Real unit="1" start="1"/>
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
      <Unknown index="13" dependencies="1 2 3"/>
      <Unknown index="14" dependencies="1 2 3"/>
      <Unknown index="15" dependencies="1 2 3"/>
      <Unknown index="16" dependencies="1 2 3"/>
      <Unknown index="17" dependencies="1 2 3 4 5 6"/>
      <Unknown index="18" dependencies="1 2 3 4 5 6"/>
      <Unknown index="19" dependencies="1 2 3 4 5 6"/>
      <Unknown index="20" dependencies="1 2 3 4 5 6"/>
      <Unknown index="21" dependencies=""/>
      <Unknown index="22" dependencies=""/>
      <Unknown index="23" dependencies=""/>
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
