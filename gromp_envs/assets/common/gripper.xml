<!-- Floating parallel-jaw hand with two GelSlim-like gel pads (GrOMP common gripper).

     Frames: the body "hand" has its origin at the tool frame t (site "tool"): the pinch centre
     between the gel pads; tool z points along the fingers away from the wrist, the fingers close
     along tool x (left finger on +x). Each finger slides on a prismatic joint (q = 0: pads touching,
     q > 0: opening). The two joints are kept symmetric by an equality constraint and squeezed by a
     constant-force motor on the tendon q_left + q_right ("grip": ctrl = -F closes with F newtons
     per pad, ctrl = +F opens).

     The hand is a free body (6 DoF, no arm kinematics), gravity compensated (gravcomp), driven by a
     Cartesian impedance controller made of six position actuators with a site transmission on
     "tool" relative to the mocap body "target" (the commanded pose T_st): wrench =
     -K (pose error) - D (twist), saturated by forcerange. Gains and the grip force are overwritten
     from Python (gromp_envs.core.controller).

     Gel pad sites "left_gel" / "right_gel" sit on the centre of each pad's contact face: local x =
     gel image column direction u, local y = row direction v, local z = the pad's inward normal. -->
<mujoco model="gromp_gripper">
  <compiler angle="radian" autolimits="true"/>
  <asset>
    <mesh name="gel_pad" vertex="-0.002 -0.017 -0.013  0.002 -0.017 -0.013  -0.002 0.017 -0.013  0.002 0.017 -0.013
                                 -0.002 -0.017  0.013  0.002 -0.017  0.013  -0.002 0.017  0.013  0.002 0.017  0.013"/>
  </asset>
  <default>
    <default class="gripper">
      <geom material="dark" friction="0.5 0.005 0.0001" solref="0.004 1"/>
      <default class="gel">
        <!-- Soft silicone: compliant contact (about 1 mm penetration at 10 N), friction ~1.
             The pad is a convex mesh box (mesh "gel_pad"), not a box primitive: MuJoCo's
             dedicated box-box test returns a single corner point for a face pair tilted about
             two axes by a fraction of a degree, so a held part would balance on one point; the
             general convex (multi-CCD) path keeps the whole face patch.
             priority 1 makes the pad's parameters win over the other geom's in a contact.
             contype 2 / conaffinity 1: pads touch every default geom (contype 1) but not each
             other, and not geoms with contype 4 / conaffinity 1 (an object's inner convex pieces
             that cannot reach the pads; fewer redundant contacts). -->
        <geom type="mesh" mesh="gel_pad" material="gel" priority="1" condim="4"
              contype="2" conaffinity="1"
              friction="1.0 0.004 0.0001" solref="0.01 1" solimp="0.9 0.99 0.002 0.5 2"/>
      </default>
      <default class="finger_joint">
        <joint type="slide" range="0 0.04" damping="4" armature="0.05"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="target" mocap="true">
      <site name="target" type="sphere" size="0.003" rgba="0.1 0.9 0.2 0.4" group="5"/>
    </body>
    <body name="hand" childclass="gripper" gravcomp="1">
      <freejoint name="hand_free"/>
      <inertial pos="0 0 -0.07" mass="1.5" diaginertia="0.012 0.012 0.012"/>
      <site name="tool" type="sphere" size="0.003" rgba="0.9 0.1 0.1 0.5" group="5"/>
      <geom name="palm" type="box" pos="0 0 -0.065" size="0.066 0.022 0.012"/>
      <geom name="wrist" type="cylinder" pos="0 0 -0.097" size="0.035 0.02" material="metal"/>
      <!-- Follows the hand: looks at the pinch from the side, across the finger plane (tool -y),
           so the held part between the pads and the part below it stay in view as the hand
           turns (the nut's default view). -->
      <camera name="wrist_cam" pos="0 -0.14 -0.045" xyaxes="-1 0 0 0 0.42 -0.908" fovy="45"/>
      <body name="left_finger" gravcomp="1">
        <joint name="left_finger_joint" class="finger_joint" axis="1 0 0"/>
        <inertial pos="0.008 0 -0.02" mass="0.06" diaginertia="2e-5 2e-5 1e-5"/>
        <geom name="left_finger" type="box" pos="0.008 0 -0.02" size="0.004 0.017 0.033"/>
        <geom name="left_pad" class="gel" pos="0.002 0 0"/>
        <site name="left_gel" pos="0 0 0" xyaxes="0 -1 0 0 0 1" type="box"
              size="0.01575 0.011375 0.0002" rgba="1 0.5 0 0.3" group="5"/>
      </body>
      <body name="right_finger" gravcomp="1">
        <joint name="right_finger_joint" class="finger_joint" axis="-1 0 0"/>
        <inertial pos="-0.008 0 -0.02" mass="0.06" diaginertia="2e-5 2e-5 1e-5"/>
        <geom name="right_finger" type="box" pos="-0.008 0 -0.02" size="0.004 0.017 0.033"/>
        <geom name="right_pad" class="gel" pos="-0.002 0 0"/>
        <site name="right_gel" pos="0 0 0" xyaxes="0 1 0 0 0 1" type="box"
              size="0.01575 0.011375 0.0002" rgba="1 0.5 0 0.3" group="5"/>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="grip">
      <joint joint="left_finger_joint" coef="1"/>
      <joint joint="right_finger_joint" coef="1"/>
    </fixed>
  </tendon>
  <equality>
    <joint name="finger_sync" joint1="left_finger_joint" joint2="right_finger_joint"
           polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>
  <actuator>
    <motor name="grip" tendon="grip" ctrlrange="-60 60"/>
    <position name="imp_x" site="tool" refsite="target" gear="1 0 0 0 0 0" kp="3000" kv="150"
              forcerange="-120 120"/>
    <position name="imp_y" site="tool" refsite="target" gear="0 1 0 0 0 0" kp="3000" kv="150"
              forcerange="-120 120"/>
    <position name="imp_z" site="tool" refsite="target" gear="0 0 1 0 0 0" kp="3000" kv="150"
              forcerange="-120 120"/>
    <position name="imp_rx" site="tool" refsite="target" gear="0 0 0 1 0 0" kp="100" kv="2.5"
              forcerange="-12 12"/>
    <position name="imp_ry" site="tool" refsite="target" gear="0 0 0 0 1 0" kp="100" kv="2.5"
              forcerange="-12 12"/>
    <position name="imp_rz" site="tool" refsite="target" gear="0 0 0 0 0 1" kp="100" kv="2.5"
              forcerange="-12 12"/>
  </actuator>
</mujoco>
