<!-- Peg insertion (GrOMP): a hexagonal peg held in the gel-pad gripper, a hexagonal hole in a
     narrow collar standing on the table (empty space around the mouth).

     The collar body sits on the table at the origin; its six wall boxes, the bottom plug and the
     peg's three boxes are added by gromp_envs.tasks.peg_insertion from the task's size keywords
     (across flats, clearance, depth), so the geometry stays parameterised. The object body frame
     is at the peg's centre with z along the peg axis (towards the tip that goes in first) and x
     normal to the two flats held by the pads. -->
<mujoco model="peg_insertion">
  <include file="../common/scene.xml"/>
  <include file="../common/gripper.xml"/>
  <default>
    <default class="hard">
      <!-- Machined aluminium / printed parts: stiff contacts (0.1 mm scale), friction 0.3. -->
      <geom type="box" friction="0.3 0.005 0.0001" solref="0.002 1" solimp="0.95 0.99 0.0005 0.5 2"
            condim="3"/>
    </default>
  </default>
  <worldbody>
    <body name="collar" pos="0 0 0" childclass="hard">
      <site name="hole_bottom" type="sphere" size="0.002" rgba="1 0 0 0.5" group="5"/>
      <site name="hole_mouth" type="sphere" size="0.002" rgba="0 0 1 0.5" group="5"/>
    </body>
    <body name="object" childclass="hard">
      <freejoint name="object_free"/>
      <site name="peg_tip" type="sphere" size="0.002" rgba="1 1 0 0.5" group="5"/>
    </body>
    <camera name="task_cam" pos="0.0 -0.26 0.17" xyaxes="1 0 0 0 0.12 0.26" fovy="45"/>
    <camera name="side_cam" pos="0.09 -0.17 0.05" xyaxes="0.884 0.468 0 0 0 1" fovy="40"/>
  </worldbody>
</mujoco>
