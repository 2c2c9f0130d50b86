<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0"
  modelName="TwistingController"
  description="Twisting sliding-mode controller u = -mu2 sign(x1) - mu1 sign(x2) (eq. u2def) with the pendulum friction/gravity compensator of eq. tau and Theorem 1 gain tuning (eqs. C1-C2)"
  guid="{9e03fed7-d573-d3ec-b3c3-37948954d42f}"
  generationTool="twist-fmi 0.1.0"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="TwistingController" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
      <File name="fmu.c"/>
      <File name="fmi2.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="1"/>
    <Unit name="N.m"/>
    <Unit name="N.m.s/rad"/>
    <Unit name="kg"/>
    <Unit name="kg.m2"/>
    <Unit name="m"/>
    <Unit name="m/s2"/>
    <Unit name="rad"/>
    <Unit name="rad/s"/>
    <Unit name="rad/s2"/>
    <Unit name="rad2/s2"/>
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
    <ScalarVariable name="q" valueReference="1" description="Measured angular position q" causality="input" variability="continuous">
      <Real unit="rad" start="0.0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="qd" valueReference="2" description="Measured angular velocity dq/dt" causality="input" variability="continuous">
      <Real unit="rad/s" start="0.0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="x1" valueReference="3" description="Position error x1 = q - r (sampled)" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="x2" valueReference="4" description="Velocity error x2 = dq/dt (sampled)" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="u" valueReference="5" description="Twisting law u = -mu2 sign(x1) - mu1 sign(x2), sign(0) = 0 (eq. u2def)" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad/s2"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="tau" valueReference="6" description="Torque u/b + fv x2 + m g l sin(x1 + r) (eq. tau); u if compensate = false" causality="output" variability="continuous" initial="calculated">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="V" valueReference="7" description="Lyapunov function V = mu2 |x1| + x2^2/2 (eq. LyapTwisting)" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad2/s2"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="r" valueReference="8" description="Reference position r" causality="parameter" variability="tunable">
      <Real unit="rad" start="0.0"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="mu1" valueReference="9" description="Gain mu1 on sign(x2), used when tune = false" causality="parameter" variability="fixed">
      <Real unit="rad/s2" start="6.63"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="mu2" valueReference="10" description="Gain mu2 on sign(x1), used when tune = false" causality="parameter" variability="fixed">
      <Real unit="rad/s2" start="33.24"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="tune" valueReference="11" description="Compute mu1, mu2 from R, beta, rho, delta, N, Ts, margin with Theorem 1 (eqs. C1-C2)" causality="parameter" variability="fixed">
      <Boolean start="false"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="R" valueReference="12" description="Size of the initial domain G_R = {V &lt;= R} (eq. G1def)" causality="parameter" variability="fixed">
      <Real unit="rad2/s2" start="2.0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="beta" valueReference="13" description="Tuning variable beta &gt; 1 (eq. Rbeta)" causality="parameter" variability="fixed">
      <Real unit="1" start="5.0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="rho" valueReference="14" description="Tuning variable rho in (0, 1) (eq. Rbeta)" causality="parameter" variability="fixed">
      <Real unit="1" start="0.5"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="delta" valueReference="15" description="Tuning variable delta &gt; sqrt(2R)(beta+1)/(beta-1) (eq. Rbeta)" causality="parameter" variability="fixed">
      <Real unit="1" start="3.1"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="N" valueReference="16" description="Disturbance bound |w| &lt;= N (eq. disturbound)" causality="parameter" variability="fixed">
      <Real unit="rad/s2" start="0.2"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="Ts" valueReference="17" description="Prescribed convergence time Ts" causality="parameter" variability="fixed">
      <Real unit="s" start="1.0"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="margin" valueReference="18" description="Relative margin above the strict bounds of eqs. C1-C2 when tune = true" causality="parameter" variability="fixed">
      <Real unit="1" start="0.01"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="compensate" valueReference="19" description="Add the friction/gravity compensator of eq. tau; false: tau = u (any double integrator)" causality="parameter" variability="fixed">
      <Boolean start="true"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="m" valueReference="20" description="Pendulum mass m (Table 1)" causality="parameter" variability="fixed">
      <Real unit="kg" start="0.0474"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="l" valueReference="21" description="Distance l from the axis to the centre of mass (Table 1)" causality="parameter" variability="fixed">
      <Real unit="m" start="0.11"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="J" valueReference="22" description="Moment of inertia J about the centre of mass (Table 1)" causality="parameter" variability="fixed">
      <Real unit="kg.m2" start="0.00311"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="g" valueReference="23" description="Gravity acceleration g (Table 1)" causality="parameter" variability="fixed">
      <Real unit="m/s2" start="9.81"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="fv" valueReference="24" description="Viscous friction coefficient fv (Table 1)" causality="parameter" variability="fixed">
      <Real unit="N.m.s/rad" start="0.000243"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="sample_period" valueReference="25" description="Sampling period: 0 samples at every communication point; &gt; 0 samples on its own clock and holds the outputs between samples" causality="parameter" variability="fixed">
      <Real unit="s" start="0.0"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="mu1_used" valueReference="26" description="Gain mu1 in use (given or tuned)" causality="calculatedParameter" variability="fixed" initial="calculated">
      <Real unit="rad/s2"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="mu2_used" valueReference="27" description="Gain mu2 in use (given or tuned)" causality="calculatedParameter" variability="fixed" initial="calculated">
      <Real unit="rad/s2"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="T2" valueReference="28" description="Settling-time estimate T2 of eq. T2simplified for the gains in use (inf when mu1 &lt;= N or mu2 &lt;= mu1 - N)" causality="calculatedParameter" variability="fixed" initial="calculated">
      <Real unit="s"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies="1"/>
      <Unknown index="4" dependencies="2"/>
      <Unknown index="5" dependencies="1 2"/>
      <Unknown index="6" dependencies="1 2"/>
      <Unknown index="7" dependencies="1 2"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="26"/>
      <Unknown index="27"/>
      <Unknown index="28"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
