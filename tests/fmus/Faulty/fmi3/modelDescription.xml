<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Faulty"
  instantiationToken="{7c0e5f3a-1b2d-4e6f-9a8b-3c4d5e6f7a8b}"
  description="The paper's leg joint with a fault switched on by parameters (tests only)"
  generationTool="onoff-cosim tests"
  variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Faulty" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUState="true"/>
  <DefaultExperiment startTime="0" stopTime="2.5e-3" stepSize="1e-5"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Boolean name="u" valueReference="1" causality="input" variability="discrete" start="false"/>
    <Float64 name="w" valueReference="2" causality="input" variability="continuous" start="0"/>
    <Float64 name="theta" valueReference="3" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="omega" valueReference="4" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="theta0" valueReference="5" causality="parameter" variability="fixed" initial="exact" start="0"/>
    <Float64 name="omega0" valueReference="6" causality="parameter" variability="fixed" initial="exact" start="0"/>
    <Int32 name="fault" valueReference="7" causality="parameter" variability="fixed" initial="exact" start="0"/>
    <Float64 name="fault_time" valueReference="8" causality="parameter" variability="fixed" initial="exact" start="0"/>
    <Float64 name="fault_above" valueReference="9" causality="parameter" variability="fixed" initial="exact" start="-1e300"/>
    <Float64 name="phi" valueReference="10" causality="local" variability="continuous" initial="exact" start="0"/>
    <Float64 name="dphi" valueReference="11" causality="local" variability="continuous" initial="exact" start="0"/>
    <Float64 name="theta_neg" valueReference="12" causality="output" variability="continuous" initial="calculated" description="minus theta (an export whose output is the negated state)"/>
    <Float64 name="theta_sensor" valueReference="13" causality="output" variability="continuous" initial="calculated" description="a sensor with a gain and a bias: 0.5 theta + 0.01"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3"/>
    <Output valueReference="4"/>
    <Output valueReference="12"/>
    <Output valueReference="13"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="12"/>
    <InitialUnknown valueReference="13"/>
  </ModelStructure>
</fmiModelDescription>
