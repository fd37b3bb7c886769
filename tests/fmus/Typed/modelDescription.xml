<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Typed"
  guid="{2b9e4c71-8d3a-4f05-b6e2-91c7d0a4f3e8}"
  description="The paper's leg joint with an Enumeration command (test plant of onoff-cosim)"
  generationTool="onoff-cosim tests"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="Typed" canHandleVariableCommunicationStepSize="true"/>

  <TypeDefinitions>
    <SimpleType name="Switch">
      <Enumeration>
        <Item name="Off" value="0"/>
        <Item name="On" value="1"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>

  <LogCategories>
    <Category name="logEvents"/>
    <Category name="logStatusError"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="2.5e-3" stepSize="1e-5"/>

  <ModelVariables>
    <!-- 1 --><ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"><Real/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="u" valueReference="1" causality="input" variability="discrete"><Enumeration declaredType="Switch" start="0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="w" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="theta" valueReference="3" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="omega" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="switches" valueReference="5" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="polarity" valueReference="6" causality="parameter" variability="fixed" initial="exact"><Integer start="1"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="theta0" valueReference="7" causality="parameter" variability="fixed" initial="exact"><Real start="0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="omega0" valueReference="8" causality="parameter" variability="fixed" initial="exact"><Real start="0"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
