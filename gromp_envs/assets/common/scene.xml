<!-- Common scene shared by every GrOMP task: physics options, table, lights, materials.
     Units: metres, kilograms, seconds. The table top is the plane z = 0.
     The gripper (gripper.xml) and the task's parts are attached to this spec in Python
     (gromp_envs.core.mjcf). -->
<mujoco model="gromp_scene">
  <compiler angle="radian" autolimits="true"/>
  <!-- implicitfast integrates the controller's damping implicitly; elliptic cones with a high
       impratio give stiff static friction, and the no-slip post-solver removes the creep that
       MuJoCo's soft friction leaves (a friction-held grasp then sticks until the load reaches
       the friction limit, as a real one does). -->
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="100"
          noslip_iterations="10" noslip_tolerance="1e-10" gravity="0 0 -9.81"/>
  <size memory="8M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.62 0.70" rgb2="0.12 0.13 0.16"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.42 0.44 0.46" rgb2="0.36 0.38 0.40"
             width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="8 8" reflectance="0"/>
    <material name="metal" rgba="0.72 0.74 0.78 1" specular="0.6" shininess="0.6"/>
    <material name="dark" rgba="0.18 0.19 0.21 1"/>
    <material name="gel" rgba="0.85 0.82 0.70 1" specular="0.2"/>
    <material name="part" rgba="0.25 0.45 0.75 1" specular="0.3"/>
    <material name="fixture" rgba="0.55 0.57 0.60 1" specular="0.4"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.3 -0.3 0.8" dir="-0.3 0.3 -0.8" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill" pos="-0.4 0.2 0.6" dir="0.4 -0.2 -0.6" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="table" type="plane" size="0.6 0.6 0.01" material="table" friction="0.5 0.005 0.0001"/>
  </worldbody>
</mujoco>
