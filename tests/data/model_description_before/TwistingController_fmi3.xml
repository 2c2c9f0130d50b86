<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0"
  modelName="TwistingController"
  description="Twisting sliding-mode controller u = -mu2 sign(x1) - mu1 sign(x2) (eq. u2def) with the pendulum friction/gravity compensator of eq. tau and Theorem 1 gain tuning (eqs. C1-C2)"
  instantiationToken="{9e03fed7-d573-d3ec-b3c3-37948954d42f}"
  generationTool="twist-fmi 0.1.0"
  variableNamingConvention="structured">
  <CoSimulation modelIdentifier="TwistingController" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false"/>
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
    <Float64 name="time" valueReference="0" description="Simulation time" causality="independent" variability="continuous" unit="s"/>
    <Float64 name="q" valueReference="1" description="Measured angular position q" causality="input" variability="continuous" unit="rad" start="0.0"/>
    <Float64 name="qd" valueReference="2" description="Measured angular velocity dq/dt" causality="input" variability="continuous" unit="rad/s" start="0.0"/>
    <Float64 name="x1" valueReference="3" description="Position error x1 = q - r (sampled)" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="x2" valueReference="4" description="Velocity error x2 = dq/dt (sampled)" causality="output" variability="continuous" initial="calculated" unit="rad/s"/>
    <Float64 name="u" valueReference="5" description="Twisting law u = -mu2 sign(x1) - mu1 sign(x2), sign(0) = 0 (eq. u2def)" causality="output" variability="continuous" initial="calculated" unit="rad/s2"/>
    <Float64 name="tau" valueReference="6" description="Torque u/b + fv x2 + m g l sin(x1 + r) (eq. tau); u if compensate = false" causality="output" variability="continuous" initial="calculated" unit="N.m"/>
    <Float64 name="V" valueReference="7" description="Lyapunov function V = mu2 |x1| + x2^2/2 (eq. LyapTwisting)" causality="output" variability="continuous" initial="calculated" unit="rad2/s2"/>
    <Float64 name="r" valueReference="8" description="Reference position r" causality="parameter" variability="tunable" unit="rad" start="0.0"/>
    <Float64 name="mu1" valueReference="9" description="Gain mu1 on sign(x2), used when tune = false" causality="parameter" variability="fixed" unit="rad/s2" start="6.63"/>
    <Float64 name="mu2" valueReference="10" description="Gain mu2 on sign(x1), used when tune = false" causality="parameter" variability="fixed" unit="rad/s2" start="33.24"/>
    <Boolean name="tune" valueReference="11" description="Compute mu1, mu2 from R, beta, rho, delta, N, Ts, margin with Theorem 1 (eqs. C1-C2)" causality="parameter" variability="fixed" start="false"/>
    <Float64 name="R" valueReference="12" description="Size of the initial domain G_R = {V &lt;= R} (eq. G1def)" causality="parameter" variability="fixed" unit="rad2/s2" start="2.0"/>
    <Float64 name="beta" valueReference="13" description="Tuning variable beta &gt; 1 (eq. Rbeta)" causality="parameter" variability="fixed" unit="1" start="5.0"/>
    <Float64 name="rho" valueReference="14" description="Tuning variable rho in (0, 1) (eq. Rbeta)" causality="parameter" variability="fixed" unit="1" start="0.5"/>
    <Float64 name="delta" valueReference="15" description="Tuning variable delta &gt; sqrt(2R)(beta+1)/(beta-1) (eq. Rbeta)" causality="parameter" variability="fixed" unit="1" start="3.1"/>
    <Float64 name="N" valueReference="16" description="Disturbance bound |w| &lt;= N (eq. disturbound)" causality="parameter" variability="fixed" unit="rad/s2" start="0.2"/>
    <Float64 name="Ts" valueReference="17" description="Prescribed convergence time Ts" causality="parameter" variability="fixed" unit="s" start="1.0"/>
    <Float64 name="margin" valueReference="18" description="Relative margin above the strict bounds of eqs. C1-C2 when tune = true" causality="parameter" variability="fixed" unit="1" start="0.01"/>
    <Boolean name="compensate" valueReference="19" description="Add the friction/gravity compensator of eq. tau; false: tau = u (any double integrator)" causality="parameter" variability="fixed" start="true"/>
    <Float64 name="m" valueReference="20" description="Pendulum mass m (Table 1)" causality="parameter" variability="fixed" unit="kg" start="0.0474"/>
    <Float64 name="l" valueReference="21" description="Distance l from the axis to the centre of mass (Table 1)" causality="parameter" variability="fixed" unit="m" start="0.11"/>
    <Float64 name="J" valueReference="22" description="Moment of inertia J about the centre of mass (Table 1)" causality="parameter" variability="fixed" unit="kg.m2" start="0.00311"/>
    <Float64 name="g" valueReference="23" description="Gravity acceleration g (Table 1)" causality="parameter" variability="fixed" unit="m/s2" start="9.81"/>
    <Float64 name="fv" valueReference="24" description="Viscous friction coefficient fv (Table 1)" causality="parameter" variability="fixed" unit="N.m.s/rad" start="0.000243"/>
    <Float64 name="sample_period" valueReference="25" description="Sampling period: 0 samples at every communication point; &gt; 0 samples on its own clock and holds the outputs between samples" causality="parameter" variability="fixed" unit="s" start="0.0"/>
    <Float64 name="mu1_used" valueReference="26" description="Gain mu1 in use (given or tuned)" causality="calculatedParameter" variability="fixed" initial="calculated" unit="rad/s2"/>
    <Float64 name="mu2_used" valueReference="27" description="Gain mu2 in use (given or tuned)" causality="calculatedParameter" variability="fixed" initial="calculated" unit="rad/s2"/>
    <Float64 name="T2" valueReference="28" description="Settling-time estimate T2 of eq. T2simplified for the gains in use (inf when mu1 &lt;= N or mu2 &lt;= mu1 - N)" causality="calculatedParameter" variability="fixed" initial="calculated" unit="s"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3" dependencies="1"/>
    <Output valueReference="4" dependencies="2"/>
    <Output valueReference="5" dependencies="1 2"/>
    <Output valueReference="6" dependencies="1 2"/>
    <Output valueReference="7" dependencies="1 2"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="5"/>
    <InitialUnknown valueReference="6"/>
    <InitialUnknown valueReference="7"/>
    <InitialUnknown valueReference="26"/>
    <InitialUnknown valueReference="27"/>
    <InitialUnknown valueReference="28"/>
  </ModelStructure>
</fmiModelDescription>
