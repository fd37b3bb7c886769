<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="PiezoLegRC">
    <SourceFileSet language="C99">
      <SourceFile name="fmi2.c"/>
      <SourceFile name="instance.c"/>
      <SourceFile name="lti.c"/>
      <SourceFile name="model.c"/>
    </SourceFileSet>
  </BuildConfiguration>
</fmiBuildDescription>
