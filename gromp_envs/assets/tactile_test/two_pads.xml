<!--
  Tactile test scene: two GelSlim-like pads squeezing a free object.

  The world frame doubles as the tool frame of the project: fingers close along x (left finger
  on +x, right finger on -x), z points along the fingers. Each finger slides along x and is
  pushed inwards by a force motor (ctrl = grip force in N, negative opens). The object is a free
  body held by friction only (no gravity): tests place it and load it with an external force /
  torque (gromp_envs.tactile.scene.PressScene). The contact model is the one of the task scenes
  (elliptic cones, no-slip post-solver, convex-mesh pads). Gel sites follow the project
  contract: x = u (18 cells), y = v (13 cells), z = inward normal; left u = -y, right u = +y,
  v = +z.
-->
<mujoco model="tactile_two_pads">
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 0" cone="elliptic" impratio="100" integrator="implicitfast"
          noslip_iterations="10" noslip_tolerance="1e-10"/>
  <default>
    <geom friction="1.0 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.0005" condim="4"/>
    <joint damping="4" armature="0.001"/>
  </default>
  <asset>
    <mesh name="pad" vertex="-0.002 -0.0175 -0.013  0.002 -0.0175 -0.013  -0.002 0.0175 -0.013
                             0.002 0.0175 -0.013  -0.002 -0.0175 0.013  0.002 -0.0175 0.013
                             -0.002 0.0175 0.013  0.002 0.0175 0.013"/>
  </asset>
  <worldbody>
    <light pos="0 -0.2 0.3" dir="0 0.5 -1"/>
    <body name="object" pos="0 0 0">
      <freejoint name="object_free"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="4e-6 4e-6 4e-6"/>
      <geom name="object_geom" type="box" size="0.008 0.008 0.006" rgba="0.8 0.6 0.2 1"/>
    </body>
    <body name="left_finger" pos="0.0107 0 0">
      <joint name="left_slide" type="slide" axis="-1 0 0" range="-0.006 0.006"/>
      <geom name="left_pad" type="mesh" mesh="pad" mass="0.05" rgba="0.2 0.6 0.7 1"/>
      <site name="left_gel" pos="-0.002 0 0" xyaxes="0 -1 0 0 0 1" size="0.001"/>
    </body>
    <body name="right_finger" pos="-0.0107 0 0">
      <joint name="right_slide" type="slide" axis="1 0 0" range="-0.006 0.006"/>
      <geom name="right_pad" type="mesh" mesh="pad" mass="0.05" rgba="0.2 0.6 0.7 1"/>
      <site name="right_gel" pos="0.002 0 0" xyaxes="0 1 0 0 0 1" size="0.001"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="left_grip" joint="left_slide" ctrlrange="-30 30"/>
    <motor name="right_grip" joint="right_slide" ctrlrange="-30 30"/>
  </actuator>
</mujoco>
