<?xml version="1.0"?>
<!--
  Minimal JSBSim aircraft for the aerial manipulator: a rigid body with mass and inertia, four
  rotor-hub forces and one yaw moment whose magnitudes Python sets each step, plus a body force
  and moment at the CG for the arm's reaction wrench, wind, and the paper-mode inputs.
  Mass, inertia and hub locations below are those of firmware_params/vehicles/aerial_manipulator.toml;
  sitl/plant/jsbsim_engine.py rewrites them from whichever vehicle file is in use.
  Frames: locations in the structural frame (x aft, y right, z up, metres); directions in the
  body frame (x forward, y right, z down). Run-time magnitudes are NOT unit-converted: lbf, lbf*ft.
-->
<fdm_config name="aerial_manipulator" version="2.0" release="ALPHA">
  <metrics>
    <wingarea unit="M2">0.1</wingarea>
    <wingspan unit="M">0.6</wingspan>
    <chord unit="M">0.2</chord>
    <location name="AERORP" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <location name="EYEPOINT" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <location name="VRP" unit="M"><x>0</x><y>0</y><z>0</z></location>
  </metrics>
  <mass_balance>
    <ixx unit="KG*M2">0.05</ixx>
    <iyy unit="KG*M2">0.05</iyy>
    <izz unit="KG*M2">0.09</izz>
    <ixy unit="KG*M2">0</ixy>
    <ixz unit="KG*M2">0</ixz>
    <iyz unit="KG*M2">0</iyz>
    <emptywt unit="KG">2.0</emptywt>
    <location name="CG" unit="M"><x>0</x><y>0</y><z>0</z></location>
  </mass_balance>
  <ground_reactions/>
  <propulsion/>
  <aerodynamics>
    <axis name="X"/>
    <axis name="Y"/>
    <axis name="Z"/>
    <axis name="ROLL"/>
    <axis name="PITCH"/>
    <axis name="YAW"/>
  </aerodynamics>
  <external_reactions>
    <property>fcs/rotor1-lbs</property>
    <property>fcs/rotor2-lbs</property>
    <property>fcs/rotor3-lbs</property>
    <property>fcs/rotor4-lbs</property>
    <property>fcs/yaw-lbsft</property>
    <property>fcs/fx-lbs</property>
    <property>fcs/fy-lbs</property>
    <property>fcs/fz-lbs</property>
    <property>fcs/mx-lbsft</property>
    <property>fcs/my-lbsft</property>
    <property>fcs/mz-lbsft</property>
    <force name="rotor1" frame="BODY">
      <function><property>fcs/rotor1-lbs</property></function>
      <location unit="M"><x>-0.212132</x><y>0.212132</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor2" frame="BODY">
      <function><property>fcs/rotor2-lbs</property></function>
      <location unit="M"><x>0.212132</x><y>-0.212132</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor3" frame="BODY">
      <function><property>fcs/rotor3-lbs</property></function>
      <location unit="M"><x>-0.212132</x><y>-0.212132</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor4" frame="BODY">
      <function><property>fcs/rotor4-lbs</property></function>
      <location unit="M"><x>0.212132</x><y>0.212132</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <moment name="yaw" frame="BODY">
      <function><property>fcs/yaw-lbsft</property></function>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </moment>
    <force name="fx" frame="BODY">
      <function><property>fcs/fx-lbs</property></function>
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </force>
    <force name="fy" frame="BODY">
      <function><property>fcs/fy-lbs</property></function>
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>0</x><y>1</y><z>0</z></direction>
    </force>
    <force name="fz" frame="BODY">
      <function><property>fcs/fz-lbs</property></function>
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </force>
    <moment name="mx" frame="BODY">
      <function><property>fcs/mx-lbsft</property></function>
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </moment>
    <moment name="my" frame="BODY">
      <function><property>fcs/my-lbsft</property></function>
      <direction><x>0</x><y>1</y><z>0</z></direction>
    </moment>
    <moment name="mz" frame="BODY">
      <function><property>fcs/mz-lbsft</property></function>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </moment>
  </external_reactions>
</fdm_config>
