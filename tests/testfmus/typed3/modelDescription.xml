<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="typed3" instantiationToken="{b1c3e2a4-7d5f-4e8a-9c01-3f2e6d7a8b93}"
  description="Test FMU: Float64, Int32, Boolean, String, Binary and arrays, direct feedthrough, fmi3Discard at discard_at"
  generationTool="robofish tests" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="typed3" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="r_in" valueReference="1" causality="input" variability="continuous" start="0"/>
    <Int32 name="i_in" valueReference="2" causality="input" variability="discrete" start="0"/>
    <Boolean name="b_in" valueReference="3" causality="input" variability="discrete" start="false"/>
    <String name="s_in" valueReference="4" causality="input" variability="discrete"><Start value=""/></String>
    <Binary name="x_in" valueReference="5" causality="input" variability="discrete"><Start value=""/></Binary>
    <Float64 name="a_in" valueReference="6" causality="input" variability="continuous" start="0 0 0">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="r_sum" valueReference="10" causality="output" variability="continuous" initial="exact" start="0"
      description="integral of r_in"/>
    <Float64 name="r_echo" valueReference="11" causality="output" variability="continuous" initial="calculated"
      description="2 r_in + i_in"/>
    <Int32 name="count" valueReference="12" causality="output" variability="discrete" initial="exact" start="0"
      description="steps done"/>
    <Int32 name="i_echo" valueReference="13" causality="output" variability="discrete" initial="calculated"
      description="i_in + count"/>
    <Boolean name="odd" valueReference="14" causality="output" variability="discrete" initial="exact" start="false"
      description="count is odd"/>
    <Boolean name="b_echo" valueReference="15" causality="output" variability="discrete" initial="calculated"
      description="not b_in"/>
    <String name="s_echo" valueReference="16" causality="output" variability="discrete" initial="calculated"
      description="label:s_in:count"/>
    <Binary name="x_echo" valueReference="17" causality="output" variability="discrete" initial="calculated"
      description="x_in reversed, then count % 256"/>
    <Float64 name="a_out" valueReference="18" causality="output" variability="continuous" initial="calculated"
      description="a_in[k] (count + 1) + k">
      <Dimension start="3"/>
    </Float64>
    <Int32 name="pair" valueReference="19" causality="output" variability="discrete" initial="calculated"
      description="count, -i_in">
      <Dimension start="2"/>
    </Int32>
    <String name="label" valueReference="20" causality="parameter" variability="fixed"
      description="prefix of s_echo"><Start value="typed3"/></String>
    <Float64 name="discard_at" valueReference="21" causality="parameter" variability="fixed" start="1e300" unit="s"
      description="the step that would pass this time returns fmi3Discard"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="10"/>
    <Output valueReference="11" dependencies="1 2"/>
    <Output valueReference="12"/>
    <Output valueReference="13" dependencies="2"/>
    <Output valueReference="14"/>
    <Output valueReference="15" dependencies="3"/>
    <Output valueReference="16" dependencies="4"/>
    <Output valueReference="17" dependencies="5"/>
    <Output valueReference="18" dependencies="6"/>
    <Output valueReference="19" dependencies="2"/>
    <InitialUnknown valueReference="11" dependencies="1 2"/>
    <InitialUnknown valueReference="13" dependencies="2"/>
    <InitialUnknown valueReference="15" dependencies="3"/>
    <InitialUnknown valueReference="16" dependencies="4"/>
    <InitialUnknown valueReference="17" dependencies="5"/>
    <InitialUnknown valueReference="18" dependencies="6"/>
    <InitialUnknown valueReference="19" dependencies="2"/>
  </ModelStructure>
</fmiModelDescription>
