<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0"
  modelName="Pendulum"
  description="Simple pendulum of eq. pend, q'' = b (tau - fv q' - m g l sin q + d(t) + d_ext), b = 1/(m l^2 + J), with d(t) = A sin(w t) (eq. hit)"
  instantiationToken="{1cbc28bf-573e-c599-7594-c490222cd3bf}"
  generationTool="twist-fmi 0.1.0"
  variableNamingConvention="structured">
  <ModelExchange modelIdentifier="Pendulum" canGetAndSetFMUState="true" canSerializeFMUState="true"/>
  <CoSimulation modelIdentifier="Pendulum" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false"/>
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
    <Float64 name="time" valueReference="0" description="Simulation time" causality="independent" variability="continuous" unit="s"/>
    <Float64 name="tau" valueReference="1" description="Actuator torque tau" causality="input" variability="continuous" unit="N.m" start="0.0"/>
    <Float64 name="d_ext" valueReference="2" description="External disturbance torque, added to d(t)" causality="input" variability="continuous" unit="N.m" start="0.0"/>
    <Float64 name="q" valueReference="3" description="Angular position q (continuous state)" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="qd" valueReference="4" description="Angular velocity dq/dt (continuous state)" causality="output" variability="continuous" initial="calculated" unit="rad/s"/>
    <Float64 name="omega" valueReference="5" description="Disturbance in double-integrator units, b (d(t) + d_ext) (eq. varphipendulum)" causality="output" variability="continuous" initial="calculated" unit="rad/s2"/>
    <Float64 name="der(q)" valueReference="6" description="Derivative of q" causality="local" variability="continuous" initial="calculated" unit="rad/s" derivative="3"/>
    <Float64 name="der(qd)" valueReference="7" description="Derivative of dq/dt (eq. pend)" causality="local" variability="continuous" initial="calculated" unit="rad/s2" derivative="4"/>
    <Float64 name="m" valueReference="8" description="Pendulum mass m (Table 1)" causality="parameter" variability="fixed" unit="kg" start="0.0474"/>
    <Float64 name="l" valueReference="9" description="Distance l from the axis to the centre of mass (Table 1)" causality="parameter" variability="fixed" unit="m" start="0.11"/>
    <Float64 name="J" valueReference="10" description="Moment of inertia J about the centre of mass (Table 1)" causality="parameter" variability="fixed" unit="kg.m2" start="0.00311"/>
    <Float64 name="g" valueReference="11" description="Gravity acceleration g (Table 1)" causality="parameter" variability="fixed" unit="m/s2" start="9.81"/>
    <Float64 name="fv" valueReference="12" description="Viscous friction coefficient fv (Table 1)" causality="parameter" variability="fixed" unit="N.m.s/rad" start="0.000243"/>
    <Float64 name="A" valueReference="13" description="Amplitude A of d(t) = A sin(w t) (eq. hit)" causality="parameter" variability="fixed" unit="N.m" start="0.0007"/>
    <Float64 name="w" valueReference="14" description="Angular frequency w of d(t) = A sin(w t) (eq. hit)" causality="parameter" variability="fixed" unit="rad/s" start="2.0"/>
    <Float64 name="q0" valueReference="15" description="Initial angular position q(0)" causality="parameter" variability="fixed" unit="rad" start="0.0"/>
    <Float64 name="qd0" valueReference="16" description="Initial angular velocity dq/dt(0)" causality="parameter" variability="fixed" unit="rad/s" start="1.6"/>
    <Float64 name="max_step" valueReference="17" description="Largest internal RK4 step in Co-Simulation; each communication step is split into equal substeps" causality="parameter" variability="fixed" unit="s" start="0.0001"/>
    <Float64 name="b" valueReference="18" description="Input gain b = 1/(m l^2 + J) (eq. pend)" causality="calculatedParameter" variability="fixed" initial="calculated" unit="1/(kg.m2)"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3" dependencies="3"/>
    <Output valueReference="4" dependencies="4"/>
    <Output valueReference="5" dependencies="0 2"/>
    <ContinuousStateDerivative valueReference="6" dependencies="4"/>
    <ContinuousStateDerivative valueReference="7" dependencies="0 3 4 1 2"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="5"/>
    <InitialUnknown valueReference="6"/>
    <InitialUnknown valueReference="7"/>
    <InitialUnknown valueReference="18"/>
  </ModelStructure>
</fmiModelDescription>
