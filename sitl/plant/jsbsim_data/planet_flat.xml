<?xml version="1.0"?>
<!-- A non-rotating, spherical "planet" so large (radius 1e9 m) that it is flat to within
     micrometres over a manoeuvre, with GM set for g = 9.81 m/s^2 at its surface: the same
     uniform-gravity flat world as the native plant. sitl/plant/jsbsim_engine.py rewrites GM
     for the vehicle's gravity. -->
<planet name="flat">
  <equatorial_radius unit="M">1.0e9</equatorial_radius>
  <polar_radius unit="M">1.0e9</polar_radius>
  <rotation_rate unit="RAD/SEC">0.0</rotation_rate>
  <GM unit="M3/SEC2">9.81e18</GM>
  <J2>0.0</J2>
</planet>
