<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Room"
  guid="{2f6b1c9e-8d4a-4b3e-a5c7-9e1d2c3b4a5f}"
  description="A room heated against an outside temperature: an affine plant (tests only)"
  generationTool="onoff-cosim tests"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="Room" completedIntegratorStepNotNeeded="true" canGetAndSetFMUstate="true"/>
  <CoSimulation modelIdentifier="Room" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true"/>
  <DefaultExperiment startTime="0" stopTime="2400" stepSize="6"/>
  <ModelVariables>
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="heater" valueReference="1" causality="input" variability="continuous" description="heater power"><Real start="0" min="0" max="2"/></ScalarVariable>
    <ScalarVariable name="draft" valueReference="2" causality="input" variability="continuous" description="a heat gain on the air"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="T_out" valueReference="3" causality="input" variability="continuous" description="outside temperature"><Real start="16"/></ScalarVariable>
    <ScalarVariable name="T_air" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="T_wall" valueReference="5" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="T_air0" valueReference="6" causality="parameter" variability="fixed" initial="exact"><Real start="16"/></ScalarVariable>
    <ScalarVariable name="T_wall0" valueReference="7" causality="parameter" variability="fixed" initial="exact"><Real start="16"/></ScalarVariable>
    <ScalarVariable name="heater_at_start" valueReference="8" causality="output" variability="discrete" initial="calculated" description="the heater input as initialisation saw it"><Real/></ScalarVariable>
    <ScalarVariable name="der(T_air)" valueReference="9" causality="local" variability="continuous" initial="calculated"><Real derivative="5"/></ScalarVariable>
    <ScalarVariable name="der(T_wall)" valueReference="10" causality="local" variability="continuous" initial="calculated"><Real derivative="6"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="9"/>
    </Outputs>
    <Derivatives>
      <Unknown index="10"/>
      <Unknown index="11"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
