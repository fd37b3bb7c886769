<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Typed"
  instantiationToken="{2b9e4c71-8d3a-4f05-b6e2-91c7d0a4f3e8}"
  description="The paper's leg joint with Enumeration, Float32, UInt64, Int8 and array variables (test plant of onoff-cosim)"
  generationTool="onoff-cosim tests"
  variableNamingConvention="structured">

  <CoSimulation modelIdentifier="Typed" canHandleVariableCommunicationStepSize="true" hasEventMode="false"/>

  <TypeDefinitions>
    <EnumerationType name="Switch">
      <Item name="Off" value="0"/>
      <Item name="On" value="1"/>
    </EnumerationType>
  </TypeDefinitions>

  <LogCategories>
    <Category name="logEvents"/>
    <Category name="logStatusError"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="2.5e-3" stepSize="1e-5"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Enumeration name="u" valueReference="11" declaredType="Switch" causality="input" variability="discrete" start="0"/>
    <Float32 name="w" valueReference="12" causality="input" variability="continuous" start="0"/>
    <Float32 name="theta" valueReference="13" causality="output" variability="continuous"/>
    <Float64 name="omega" valueReference="4" causality="output" variability="continuous"/>
    <UInt64 name="switches" valueReference="15" causality="output" variability="discrete"/>
    <Int8 name="polarity" valueReference="16" causality="parameter" variability="fixed" start="1"/>
    <Float64 name="theta0" valueReference="7" causality="parameter" variability="fixed" start="0"/>
    <Float64 name="omega0" valueReference="8" causality="parameter" variability="fixed" start="0"/>
    <Float64 name="x" valueReference="9" causality="output" variability="continuous">
      <Dimension start="2"/>
    </Float64>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="13"/>
    <Output valueReference="4"/>
    <Output valueReference="15"/>
    <Output valueReference="9"/>
    <InitialUnknown valueReference="13"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="15"/>
    <InitialUnknown valueReference="9"/>
  </ModelStructure>
</fmiModelDescription>
