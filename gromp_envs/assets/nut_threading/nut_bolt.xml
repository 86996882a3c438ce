<!-- Nut threading without a gripper: the shared scene, the M20 bolt on the table at the origin and
     the free M20 nut 5 mm above the end of its thread. Used to study and test the thread physics
     on their own (gromp_envs.tasks.nut_threading.nut_bolt_spec adds the helical ridges). -->
<mujoco model="nut_bolt">
  <include file="../common/scene.xml"/>
  <include file="bolt.xml"/>
  <include file="nut.xml"/>
</mujoco>
