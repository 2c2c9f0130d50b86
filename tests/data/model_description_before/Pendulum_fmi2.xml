<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0"
  modelName="Pendulum"
  description="Simple pendulum of eq. pend, q'' = b (tau - fv q' - m g l sin q + d(t) + d_ext), b = 1/(m l^2 + J), with d(t) = A sin(w t) (eq. hit)"
  guid="{1cbc28bf-573e-c599-7594-c490222cd3bf}"
  generationTool="twist-fmi 0.1.0"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="Pendulum" canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
      <File name="fmu.c"/>
      <File name="fmi2.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </ModelExchange>
  <CoSimulation modelIdentifier="Pendulum" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
      <File name="fmu.c"/>
      <File name="fmi2.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="1/(kg.m2)"/>
    <Unit name="N.m"/>
    <Unit name="N.m.s/rad"/>
    <Unit name="kg"/>
    <Unit name="kg.m2"/>
    <Unit name="m"/>
    <Unit name="m/s2"/>
    <Unit name="rad"/>
    <Unit name="rad/s"/>
    <Unit name="rad/s2"/>
    <Unit name="s"/>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="Errors: the parameter or call and the condition it broke"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logAll" description="Everything else (with debug logging on)"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="2.0" stepSize="1e-3"/>
  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="tau" valueReference="1" description="Actuator torque tau" causality="input" variability="continuous">
      <Real unit="N.m" start="0.0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="d_ext" valueReference="2" description="External disturbance torque, added to d(t)" causality="input" variability="continuous">
      <Real unit="N.m" start="0.0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="q" valueReference="3" description="Angular position q (continuous state)" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="qd" valueReference="4" description="Angular velocity dq/dt (continuous state)" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="omega" valueReference="5" description="Disturbance in double-integrator units, b (d(t) + d_ext) (eq. varphipendulum)" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad/s2"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="der(q)" valueReference="6" description="Derivative of q" variability="continuous" initial="calculated">
      <Real unit="rad/s" derivative="3"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="der(qd)" valueReference="7" description="Derivative of dq/dt (eq. pend)" variability="continuous" initial="calculated">
      <Real unit="rad/s2" derivative="4"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="m" valueReference="8" description="Pendulum mass m (Table 1)" causality="parameter" variability="fixed">
      <Real unit="kg" start="0.0474"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="l" valueReference="9" description="Distance l from the axis to the centre of mass (Table 1)" causality="parameter" variability="fixed">
      <Real unit="m" start="0.11"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="J" valueReference="10" description="Moment of inertia J about the centre of mass (Table 1)" causality="parameter" variability="fixed">
      <Real unit="kg.m2" start="0.00311"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="g" valueReference="11" description="Gravity acceleration g (Table 1)" causality="parameter" variability="fixed">
      <Real unit="m/s2" start="9.81"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="fv" valueReference="12" description="Viscous friction coefficient fv (Table 1)" causality="parameter" variability="fixed">
      <Real unit="N.m.s/rad" start="0.000243"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="A" valueReference="13" description="Amplitude A of d(t) = A sin(w t) (eq. hit)" causality="parameter" variability="fixed">
      <Real unit="N.m" start="0.0007"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="w" valueReference="14" description="Angular frequency w of d(t) = A sin(w t) (eq. hit)" causality="parameter" variability="fixed">
      <Real unit="rad/s" start="2.0"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="q0" valueReference="15" description="Initial angular position q(0)" causality="parameter" variability="fixed">
      <Real unit="rad" start="0.0"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="qd0" valueReference="16" description="Initial angular velocity dq/dt(0)" causality="parameter" variability="fixed">
      <Real unit="rad/s" start="1.6"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="max_step" valueReference="17" description="Largest internal RK4 step in Co-Simulation; each communication step is split into equal substeps" causality="parameter" variability="fixed">
      <Real unit="s" start="0.0001"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="b" valueReference="18" description="Input gain b = 1/(m l^2 + J) (eq. pend)" causality="calculatedParameter" variability="fixed" initial="calculated">
      <Real unit="1/(kg.m2)"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies="3"/>
      <Unknown index="4" dependencies="4"/>
      <Unknown index="5"/>
    </Outputs>
    <Derivatives>
      <Unknown index="6" dependencies="4"/>
      <Unknown index="7"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="18"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
