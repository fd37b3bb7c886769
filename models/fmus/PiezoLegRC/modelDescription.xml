<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="PiezoLegRC"
  guid="{b3e0c7a2-48d1-4f6e-8c55-2a9e1d7f4c63}"
  description="Piezo leg joint with the actuator charging through the drive resistance as a third state"
  generationTool="onoff-cosim"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="PiezoLegRC" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true" canNotUseMemoryManagementFunctions="true">
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="rad"/>
    <Unit name="rad/s"><BaseUnit s="-1"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="J"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="F"><BaseUnit kg="-1" m="-2" s="4" A="2"/></Unit>
    <Unit name="rad/(V.s2)"><BaseUnit kg="-1" m="-2" s="1" A="1"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logEvents" description="Log events"/>
    <Category name="logStatusError" description="Log error states"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="2.5e-3" stepSize="1e-5"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="drive" valueReference="1" causality="input" variability="continuous" description="Drive voltage from the ON-OFF switch (0 or the supply voltage)">
      <Real unit="V" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="supply_ripple" valueReference="2" causality="input" variability="continuous" description="Disturbance on the supply: per-period noise and ripple">
      <Real unit="V" start="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="angle" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Joint angle">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="rate" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Joint angular rate">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="v_piezo" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Voltage across the piezo capacitance">
      <Real unit="V"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="supply_energy" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Energy drawn from the supply so far">
      <Real unit="J"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="omega_n" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="Natural frequency of the joint">
      <Real unit="rad/s" start="1662.2"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="zeta" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="Damping ratio">
      <Real start="0.0963"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="gain" valueReference="9" causality="parameter" variability="fixed" initial="exact" description="Angular acceleration per volt on the piezo">
      <Real unit="rad/(V.s2)" start="25795"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="tau" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="Charging time constant R_drive * C_piezo">
      <Real unit="s" start="5e-6"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="C_piezo" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="Piezo capacitance">
      <Real unit="F" start="1e-9"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="angle_start" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Initial angle">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="rate_start" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Initial angular rate">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="angle_stop" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Mechanical stop: |angle| beyond it is an error">
      <Real unit="rad" start="1"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="v_piezo_start" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Initial voltage across the piezo">
      <Real unit="V" start="0"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
