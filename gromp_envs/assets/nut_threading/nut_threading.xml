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
    <!-- Two fixed views at right angles, each across the middle of the fingers' turning range
         (for some start yaws the fingers hide the nut in one of them); the default view is the
         gripper's wrist_cam, which turns with the hand. -->
    <camera name="task_cam" pos="0.103 -0.135 0.12" xyaxes="0.795 0.607 0 -0.272 0.356 0.894" fovy="40"/>
    <camera name="side_cam" pos="-0.135 -0.103 0.13" xyaxes="0.607 -0.795 0 0.388 0.296 0.873" fovy="40"/>
  </worldbody>
</mujoco>
