<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="PiezoLeg"
  guid="{5d1f2a64-6c0e-4b7e-9a43-0f2d7c1e9b10}"
  description="Piezo-driven rotational mass-spring-damper leg joint (Edamana and Oldham, Section V), exact zero-order-hold stepping"
  generationTool="onoff-cosim"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <ModelExchange
    modelIdentifier="PiezoLeg"
    completedIntegratorStepNotNeeded="true"
    canGetAndSetFMUstate="true"
    canNotUseMemoryManagementFunctions="true">
  </ModelExchange>

  <CoSimulation
    modelIdentifier="PiezoLeg"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true"
    canNotUseMemoryManagementFunctions="true">
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="rad"/>
    <Unit name="rad/s"><BaseUnit s="-1"/></Unit>
    <Unit name="rad/s2"><BaseUnit s="-2"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="F"><BaseUnit kg="-1" m="-2" s="4" A="2"/></Unit>
    <Unit name="J"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
    <Unit name="1/s2"><BaseUnit s="-2"/></Unit>
    <Unit name="rad/(V.s)"><BaseUnit kg="-1" m="-2" s="2" A="1"/></Unit>
    <Unit name="rad/(V.s2)"><BaseUnit kg="-1" m="-2" s="1" A="1"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logEvents" description="Log events"/>
    <Category name="logStatusError" description="Log error states"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="2.5e-3" tolerance="1e-10" stepSize="1e-5"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="u" valueReference="1" causality="input" variability="discrete" description="ON/OFF command (true: V_on applied)">
      <Boolean start="false"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="w" valueReference="2" causality="input" variability="continuous" description="Disturbance voltage added to the drive (per-period Gaussian and supply ripple)">
      <Real unit="V" start="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="theta" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Joint angle">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="omega" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Joint angular velocity">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="V" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Applied actuator voltage u*V_on + w">
      <Real unit="V"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="switches" valueReference="6" causality="output" variability="discrete" initial="calculated" description="OFF-to-ON transitions of the command so far">
      <Integer/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="E_act" valueReference="7" causality="output" variability="discrete" initial="calculated" description="Cumulative actuator charging energy, 1/2 C_act V_on^2 per OFF-to-ON transition">
      <Real unit="J"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="V_on" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="ON-state drive voltage">
      <Real unit="V" start="20"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="C_act" valueReference="9" causality="parameter" variability="fixed" initial="exact" description="Actuator capacitance">
      <Real unit="F" start="1e-9" min="0"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="theta0" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="Initial joint angle theta(0)">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="omega0" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="Initial angular velocity omega(0)">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="Ac11" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (1,1): d(theta)/dt per rad">
      <Real unit="1/s" start="-23.730446519278395"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="Ac12" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (1,2): d(theta)/dt per rad/s">
      <Real start="1.001057015685336"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="Ac21" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (2,1): stiffness over inertia, d(omega)/dt per rad">
      <Real unit="1/s2" start="-2762927.583373343"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="Ac22" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (2,2): damping over inertia, d(omega)/dt per rad/s">
      <Real unit="1/s" start="-320.11281971861035"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="Bc1" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Continuous input matrix entry 1: d(theta)/dt per volt">
      <Real unit="rad/(V.s)" start="-0.0005148819519519482"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="Bc2" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Continuous input matrix entry 2: piezo torque over inertia, d(omega)/dt per volt">
      <Real unit="rad/(V.s2)" start="25795.22158942"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="der(theta)" valueReference="18" causality="local" variability="continuous" initial="calculated" description="Time derivative of the joint angle">
      <Real unit="rad/s" derivative="4"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="der(omega)" valueReference="19" causality="local" variability="continuous" initial="calculated" description="Time derivative of the angular velocity">
      <Real unit="rad/s2" derivative="5"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
    </Outputs>
    <Derivatives>
      <Unknown index="19"/>
      <Unknown index="20"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
