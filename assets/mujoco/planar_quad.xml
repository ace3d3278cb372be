<!--
  The planar quadrotor of planar-offboard as a MuJoCo model (docs/MUJOCO.md).

  World: x = north, y = west, z = up (MuJoCo's z-up, right-handed).
  Body:  x = forward (the vehicle faces north), y = left, z = up (FLU).

  The body lives in the vertical x-z plane: joints
    slide "x"     along world x   qpos = north (m)          = planar x
    slide "z"     along world z   qpos = altitude (m)       = planar y
    hinge "pitch" about world +y  qpos = planar theta (rad) = -(FRD pitch)
  A positive rotation about +y (west, the vehicle's left) turns the body's up
  axis toward +x: nose down, thrust tilted north, i.e. exactly planar theta of
  docs/CONVENTIONS.md. FRD pitch (nose up positive, about the right wing) is
  -qpos[pitch]; FRD pitch rate is -qvel[pitch].

  Mass 1.0 kg and pitch inertia 0.25 kg m^2 are set with <inertial> (the geoms
  carry no mass). Rotor 0 FRONT at body x = +0.25 m, rotor 1 BACK at
  x = -0.25 m (L = 0.5 m); each rotor is a <motor> on its site whose gear is
  the site's +z (body up): ctrl = that rotor's thrust in N. The bridge sets the
  ctrl (PX4's motor model, lag, limits); the model itself does not clamp it.
  Planar torque M = -(0.25 T0 - 0.25 T1): back > front pitches nose down.

  Landing gear: two skids (spheres) 0.10 m below the body origin at x = +-0.2 m
  rest on the floor plane at z = -0.10 m, so the body origin is at altitude 0
  on the ground (the bridge removes the remaining contact penetration, about
  0.1 mm with this solref, when it loads the model). Only the skids collide.

  Linear drag: the slide joints' damping (N s/m, world frame), 0 by default;
  the bridge sets it (its drag option).
-->
<mujoco model="planar_quad">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="RK4" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" density="0" rgba="0.3 0.3 0.35 1"/>
    <site size="0.01"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45"/>
    <material name="grid" texture="grid" texrepeat="20 20"/>
  </asset>

  <worldbody>
    <light pos="0 -4 6" dir="0 0.6 -1"/>
    <geom name="floor" type="plane" size="50 50 0.1" pos="0 0 -0.10" material="grid"
          contype="1" conaffinity="1" friction="1 0.005 0.0001"/>

    <body name="quad" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="z" type="slide" axis="0 0 1" damping="0"/>
      <joint name="pitch" type="hinge" axis="0 1 0" damping="0"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.2 0.25 0.2"/>

      <!-- frame, arms and rotor discs: visual only -->
      <geom name="hub" type="box" size="0.05 0.05 0.02"/>
      <geom name="arm" type="capsule" fromto="-0.25 0 0 0.25 0 0" size="0.01"/>
      <geom name="disc0" type="cylinder" pos="0.25 0 0.015" size="0.1 0.004" rgba="0.8 0.2 0.2 0.6"/>
      <geom name="disc1" type="cylinder" pos="-0.25 0 0.015" size="0.1 0.004" rgba="0.2 0.2 0.8 0.6"/>
      <geom name="leg0" type="capsule" fromto="0.05 0 0 0.2 0 -0.09" size="0.006"/>
      <geom name="leg1" type="capsule" fromto="-0.05 0 0 -0.2 0 -0.09" size="0.006"/>

      <!-- landing skids: the only colliding geoms; bottoms at z = -0.10 -->
      <geom name="skid0" type="sphere" pos="0.2 0 -0.09" size="0.01" contype="1" conaffinity="1"
            solref="0.01 1" friction="1 0.005 0.0001" rgba="0.1 0.1 0.1 1"/>
      <geom name="skid1" type="sphere" pos="-0.2 0 -0.09" size="0.01" contype="1" conaffinity="1"
            solref="0.01 1" friction="1 0.005 0.0001" rgba="0.1 0.1 0.1 1"/>

      <site name="imu" pos="0 0 0"/>
      <site name="rotor0" pos="0.25 0 0"/>
      <site name="rotor1" pos="-0.25 0 0"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="rotor0" site="rotor0" gear="0 0 1 0 0 0"/>
    <motor name="rotor1" site="rotor1" gear="0 0 1 0 0 0"/>
  </actuator>

  <sensor>
    <!-- in the imu site's frame (FLU): specific force, +9.81 up at rest -->
    <accelerometer name="accel" site="imu"/>
    <gyro name="gyro" site="imu"/>
  </sensor>
</mujoco>
