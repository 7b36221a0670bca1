<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="haptic"
  guid="{c2a9f7d3-6e1b-4a58-8d42-haptic000001}"
  description="3-DOF haptic master (Phantom Premium 1.5 class, seed 001) held by a human-arm impedance following an intent trajectory"
  generationTool="cosim"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="haptic" canHandleVariableCommunicationStepSize="true"/>

  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="F_fb[1]" valueReference="0" causality="input" variability="continuous" description="feedback force commanded to the device, axis x">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="F_fb[2]" valueReference="1" causality="input" variability="continuous" description="feedback force commanded to the device, axis y">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="F_fb[3]" valueReference="2" causality="input" variability="continuous" description="feedback force commanded to the device, axis z">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="p[1]" valueReference="3" causality="output" variability="continuous" initial="calculated" description="tip position, axis x">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="p[2]" valueReference="4" causality="output" variability="continuous" initial="calculated" description="tip position, axis y">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="p[3]" valueReference="5" causality="output" variability="continuous" initial="calculated" description="tip position, axis z">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="v[1]" valueReference="6" causality="output" variability="continuous" initial="calculated" description="tip velocity, axis x">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="v[2]" valueReference="7" causality="output" variability="continuous" initial="calculated" description="tip velocity, axis y">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="v[3]" valueReference="8" causality="output" variability="continuous" initial="calculated" description="tip velocity, axis z">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="F_applied[1]" valueReference="9" causality="output" variability="continuous" initial="calculated" description="force the device applies after saturation to |F| &lt;= F_max, axis x">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="F_applied[2]" valueReference="10" causality="output" variability="continuous" initial="calculated" description="force the device applies after saturation to |F| &lt;= F_max, axis y">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="F_applied[3]" valueReference="11" causality="output" variability="continuous" initial="calculated" description="force the device applies after saturation to |F| &lt;= F_max, axis z">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="F_h[1]" valueReference="12" causality="output" variability="continuous" initial="calculated" description="force of the human arm on the tip, axis x">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="F_h[2]" valueReference="13" causality="output" variability="continuous" initial="calculated" description="force of the human arm on the tip, axis y">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="F_h[3]" valueReference="14" causality="output" variability="continuous" initial="calculated" description="force of the human arm on the tip, axis z">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="x_d[1]" valueReference="15" causality="output" variability="continuous" initial="calculated" description="the human's intended tip position, axis x">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="x_d[2]" valueReference="16" causality="output" variability="continuous" initial="calculated" description="the human's intended tip position, axis y">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="x_d[3]" valueReference="17" causality="output" variability="continuous" initial="calculated" description="the human's intended tip position, axis z">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="saturated" valueReference="18" causality="output" variability="discrete" initial="calculated" description="1 while |F_fb| &gt; F_max (the force is scaled down), else 0">
      <Integer />
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="m_d" valueReference="19" causality="parameter" variability="fixed" description="apparent mass of the device at the tip (Phantom Premium 1.5 spec: &lt; 75 g)">
      <Real unit="kg" start="0.075" min="0"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="b_d" valueReference="20" causality="parameter" variability="fixed" description="viscous damping of the device (chosen)">
      <Real unit="N.s/m" start="0.01" min="0"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="F_c" valueReference="21" causality="parameter" variability="fixed" description="Coulomb back-drive friction of the device (Phantom Premium 1.5 spec: 0.04 N)">
      <Real unit="N" start="0.04" min="0"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="v_eps" valueReference="22" causality="parameter" variability="fixed" description="friction regularisation speed (chosen)">
      <Real unit="m/s" start="0.001" min="1e-9"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="F_max" valueReference="23" causality="parameter" variability="tunable" description="force saturation, the device's peak force (Phantom Premium 1.5 spec: 8.5 N)">
      <Real unit="N" start="8.5" min="0"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="ws_center[1]" valueReference="24" causality="parameter" variability="fixed" description="workspace centre, axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="ws_center[2]" valueReference="25" causality="parameter" variability="fixed" description="workspace centre, axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="ws_center[3]" valueReference="26" causality="parameter" variability="fixed" description="workspace centre, axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="ws_size[1]" valueReference="27" causality="parameter" variability="fixed" description="workspace extent along x (Phantom Premium 1.5: 19.5 x 27 x 37.5 cm, W x H x D)">
      <Real unit="m" start="0.195" min="0"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="ws_size[2]" valueReference="28" causality="parameter" variability="fixed" description="workspace extent along y (Phantom Premium 1.5: 19.5 x 27 x 37.5 cm, W x H x D)">
      <Real unit="m" start="0.27" min="0"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="ws_size[3]" valueReference="29" causality="parameter" variability="fixed" description="workspace extent along z (Phantom Premium 1.5: 19.5 x 27 x 37.5 cm, W x H x D)">
      <Real unit="m" start="0.375" min="0"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="K_ws" valueReference="30" causality="parameter" variability="fixed" description="stiffness of the mechanical stops at the workspace bounds (chosen)">
      <Real unit="N/m" start="20000.0" min="0"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="D_ws" valueReference="31" causality="parameter" variability="fixed" description="damping of the mechanical stops (chosen)">
      <Real unit="N.s/m" start="20.0" min="0"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="m_h" valueReference="32" causality="parameter" variability="fixed" description="mass of the human hand and arm moving with the tip (chosen)">
      <Real unit="kg" start="0.5" min="0"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="K_h" valueReference="33" causality="parameter" variability="tunable" description="stiffness of the human arm about the intended position (chosen)">
      <Real unit="N/m" start="400.0" min="0"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="B_h" valueReference="34" causality="parameter" variability="tunable" description="damping of the human arm (chosen)">
      <Real unit="N.s/m" start="20.0" min="0"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="intent" valueReference="35" causality="parameter" variability="fixed" description="intent trajectory: 0 hold at center, 1 waypoints, 2 circle, 3 figure-eight">
      <Integer start="2" min="0" max="3"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="center[1]" valueReference="36" causality="parameter" variability="fixed" description="centre of the hold / circle / figure-eight intent, axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="center[2]" valueReference="37" causality="parameter" variability="fixed" description="centre of the hold / circle / figure-eight intent, axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="center[3]" valueReference="38" causality="parameter" variability="fixed" description="centre of the hold / circle / figure-eight intent, axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 40 -->
    <ScalarVariable name="radius" valueReference="39" causality="parameter" variability="fixed" description="circle radius; figure-eight half-width along the plane's first axis (half that along the second)">
      <Real unit="m" start="0.03" min="0"/>
    </ScalarVariable>
    <!-- index 41 -->
    <ScalarVariable name="period" valueReference="40" causality="parameter" variability="fixed" description="time of one circle or figure-eight">
      <Real unit="s" start="4.0" min="1e-6"/>
    </ScalarVariable>
    <!-- index 42 -->
    <ScalarVariable name="plane" valueReference="41" causality="parameter" variability="fixed" description="plane of the circle / figure-eight: 0 x-y, 1 y-z, 2 z-x">
      <Integer start="0" min="0" max="2"/>
    </ScalarVariable>
    <!-- index 43 -->
    <ScalarVariable name="n_wp" valueReference="42" causality="parameter" variability="fixed" description="number of waypoints used (1..4)">
      <Integer start="2" min="1" max="4"/>
    </ScalarVariable>
    <!-- index 44 -->
    <ScalarVariable name="wp_t[1]" valueReference="43" causality="parameter" variability="fixed" description="time of waypoint 1 (increasing)">
      <Real unit="s" start="0.0"/>
    </ScalarVariable>
    <!-- index 45 -->
    <ScalarVariable name="wp_t[2]" valueReference="44" causality="parameter" variability="fixed" description="time of waypoint 2 (increasing)">
      <Real unit="s" start="1.0"/>
    </ScalarVariable>
    <!-- index 46 -->
    <ScalarVariable name="wp_t[3]" valueReference="45" causality="parameter" variability="fixed" description="time of waypoint 3 (increasing)">
      <Real unit="s" start="2.0"/>
    </ScalarVariable>
    <!-- index 47 -->
    <ScalarVariable name="wp_t[4]" valueReference="46" causality="parameter" variability="fixed" description="time of waypoint 4 (increasing)">
      <Real unit="s" start="3.0"/>
    </ScalarVariable>
    <!-- index 48 -->
    <ScalarVariable name="wp1[1]" valueReference="47" causality="parameter" variability="fixed" description="waypoint 1, axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 49 -->
    <ScalarVariable name="wp1[2]" valueReference="48" causality="parameter" variability="fixed" description="waypoint 1, axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 50 -->
    <ScalarVariable name="wp1[3]" valueReference="49" causality="parameter" variability="fixed" description="waypoint 1, axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 51 -->
    <ScalarVariable name="wp2[1]" valueReference="50" causality="parameter" variability="fixed" description="waypoint 2, axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 52 -->
    <ScalarVariable name="wp2[2]" valueReference="51" causality="parameter" variability="fixed" description="waypoint 2, axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 53 -->
    <ScalarVariable name="wp2[3]" valueReference="52" causality="parameter" variability="fixed" description="waypoint 2, axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 54 -->
    <ScalarVariable name="wp3[1]" valueReference="53" causality="parameter" variability="fixed" description="waypoint 3, axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 55 -->
    <ScalarVariable name="wp3[2]" valueReference="54" causality="parameter" variability="fixed" description="waypoint 3, axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 56 -->
    <ScalarVariable name="wp3[3]" valueReference="55" causality="parameter" variability="fixed" description="waypoint 3, axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 57 -->
    <ScalarVariable name="wp4[1]" valueReference="56" causality="parameter" variability="fixed" description="waypoint 4, axis x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 58 -->
    <ScalarVariable name="wp4[2]" valueReference="57" causality="parameter" variability="fixed" description="waypoint 4, axis y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 59 -->
    <ScalarVariable name="wp4[3]" valueReference="58" causality="parameter" variability="fixed" description="waypoint 4, axis z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 60 -->
    <ScalarVariable name="substeps" valueReference="59" causality="parameter" variability="fixed" description="minimum RK4 sub-steps per communication step (more are taken when the stiffest spring needs them)">
      <Integer start="1" min="1"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies="1 2 3"/>
      <Unknown index="11" dependencies="1 2 3"/>
      <Unknown index="12" dependencies="1 2 3"/>
      <Unknown index="13" dependencies=""/>
      <Unknown index="14" dependencies=""/>
      <Unknown index="15" dependencies=""/>
      <Unknown index="16" dependencies=""/>
      <Unknown index="17" dependencies=""/>
      <Unknown index="18" dependencies=""/>
      <Unknown index="19" dependencies="1 2 3"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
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
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
