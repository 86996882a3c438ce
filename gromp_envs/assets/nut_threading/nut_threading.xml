<!-- Nut threading (GrOMP): an M20 hex nut held in the gel-pad gripper, an M20 x 2.5 bolt standing
     on its head on the table at the origin, axis vertical. The fixed part (bolt.xml) and the
     grasped part (nut.xml) are separate fragments; the helical thread ridges are added by
     gromp_envs.tasks.nut_threading from the thread parameters. -->
<mujoco model="nut_threading">
  <include file="../common/scene.xml"/>
  <include file="../common/gripper.xml"/>
  <include file="bolt.xml"/>
  <include file="nut.xml"/>
  <worldbody>
    <camera name="task_cam" pos="0.0 -0.20 0.14" xyaxes="1 0 0 0 0.35 0.94" fovy="45"/>
    <camera name="side_cam" pos="0.16 0 0.06" xyaxes="0 1 0 0 0 1" fovy="40"/>
  </worldbody>
</mujoco>
