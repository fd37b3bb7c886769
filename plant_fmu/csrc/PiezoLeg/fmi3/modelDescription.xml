<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="PiezoLeg"
  instantiationToken="{5d1f2a64-6c0e-4b7e-9a43-0f2d7c1e9b10}"
  description="Piezo-driven rotational mass-spring-damper leg joint (Edamana and Oldham, Section V), exact zero-order-hold stepping"
  generationTool="onoff-cosim"
  variableNamingConvention="flat">

  <ModelExchange
    modelIdentifier="PiezoLeg"
    needsCompletedIntegratorStep="false"
    canGetAndSetFMUState="true"/>

  <CoSimulation
    modelIdentifier="PiezoLeg"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true"
    providesIntermediateUpdate="false"
    canReturnEarlyAfterIntermediateUpdate="false"
    hasEventMode="false"/>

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
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time" unit="s"/>
    <Boolean name="u" valueReference="1" causality="input" variability="discrete" description="ON/OFF command (true: V_on applied)" start="false"/>
    <Float64 name="w" valueReference="2" causality="input" variability="continuous" description="Disturbance voltage added to the drive (per-period Gaussian and supply ripple)" unit="V" start="0"/>
    <Float64 name="theta" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Joint angle" unit="rad"/>
    <Float64 name="omega" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Joint angular velocity" unit="rad/s"/>
    <Float64 name="V" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Applied actuator voltage u*V_on + w" unit="V"/>
    <Int32 name="switches" valueReference="6" causality="output" variability="discrete" initial="calculated" description="OFF-to-ON transitions of the command so far"/>
    <Float64 name="E_act" valueReference="7" causality="output" variability="discrete" initial="calculated" description="Cumulative actuator charging energy, 1/2 C_act V_on^2 per OFF-to-ON transition" unit="J"/>
    <Float64 name="V_on" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="ON-state drive voltage" unit="V" start="20"/>
    <Float64 name="C_act" valueReference="9" causality="parameter" variability="fixed" initial="exact" description="Actuator capacitance" unit="F" min="0" start="1e-9"/>
    <Float64 name="theta0" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="Initial joint angle theta(0)" unit="rad" start="0"/>
    <Float64 name="omega0" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="Initial angular velocity omega(0)" unit="rad/s" start="0"/>
    <Float64 name="Ac11" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (1,1): d(theta)/dt per rad" unit="1/s" start="-23.730446519278395"/>
    <Float64 name="Ac12" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (1,2): d(theta)/dt per rad/s" start="1.001057015685336"/>
    <Float64 name="Ac21" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (2,1): stiffness over inertia, d(omega)/dt per rad" unit="1/s2" start="-2762927.583373343"/>
    <Float64 name="Ac22" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Continuous state matrix entry (2,2): damping over inertia, d(omega)/dt per rad/s" unit="1/s" start="-320.11281971861035"/>
    <Float64 name="Bc1" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Continuous input matrix entry 1: d(theta)/dt per volt" unit="rad/(V.s)" start="-0.0005148819519519482"/>
    <Float64 name="Bc2" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Continuous input matrix entry 2: piezo torque over inertia, d(omega)/dt per volt" unit="rad/(V.s2)" start="25795.22158942"/>
    <Float64 name="der(theta)" valueReference="18" causality="local" variability="continuous" initial="calculated" description="Time derivative of the joint angle" unit="rad/s" derivative="3"/>
    <Float64 name="der(omega)" valueReference="19" causality="local" variability="continuous" initial="calculated" description="Time derivative of the angular velocity" unit="rad/s2" derivative="4"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="3"/>
    <Output valueReference="4"/>
    <Output valueReference="5"/>
    <Output valueReference="6"/>
    <Output valueReference="7"/>
    <ContinuousStateDerivative valueReference="18"/>
    <ContinuousStateDerivative valueReference="19"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="5"/>
    <InitialUnknown valueReference="6"/>
    <InitialUnknown valueReference="7"/>
    <InitialUnknown valueReference="18"/>
    <InitialUnknown valueReference="19"/>
  </ModelStructure>

</fmiModelDescription>
