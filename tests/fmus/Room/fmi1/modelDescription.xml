<?xml version="1.0" encoding="UTF-8"?>
<!-- The test room as an FMI 1.0 co-simulation FMU (the same physics and binary glue as its FMI
     2.0 description; without its Implementation element it is the FMI 1.0 model-exchange FMU). FMI 1.0
     says causality input/output/internal and variability parameter; it has no time variable. -->
<fmiModelDescription
  fmiVersion="1.0"
  modelName="Room"
  modelIdentifier="Room"
  guid="{2f6b1c9e-8d4a-4b3e-a5c7-9e1d2c3b4a5f}"
  description="A room heated against an outside temperature: an affine plant (tests only)"
  generationTool="onoff-cosim tests"
  variableNamingConvention="flat"
  numberOfContinuousStates="2"
  numberOfEventIndicators="0">
  <DefaultExperiment startTime="0" stopTime="2400" tolerance="1e-8"/>
  <ModelVariables>
    <ScalarVariable name="heater" valueReference="1" causality="input" description="heater power"><Real start="0" min="0" max="2"/></ScalarVariable>
    <ScalarVariable name="draft" valueReference="2" causality="input" description="a heat gain on the air"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="T_out" valueReference="3" causality="input" description="outside temperature"><Real start="16"/></ScalarVariable>
    <ScalarVariable name="T_air" valueReference="4" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="T_wall" valueReference="5" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="T_air0" valueReference="6" variability="parameter"><Real start="16"/></ScalarVariable>
    <ScalarVariable name="T_wall0" valueReference="7" variability="parameter"><Real start="16"/></ScalarVariable>
    <ScalarVariable name="heater_at_start" valueReference="8" causality="output" variability="discrete" description="the heater input as initialisation saw it"><Real/></ScalarVariable>
    <ScalarVariable name="der(T_air)" valueReference="9"><Real/></ScalarVariable>
    <ScalarVariable name="der(T_wall)" valueReference="10"><Real/></ScalarVariable>
  </ModelVariables>
  <Implementation>
    <CoSimulation_StandAlone>
      <Capabilities canHandleVariableCommunicationStepSize="true" canHandleEvents="true" canRejectSteps="false"
        canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
        canSignalEvents="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true"/>
    </CoSimulation_StandAlone>
  </Implementation>
</fmiModelDescription>
