<!-- Battery cover (GrOMP): a slide-on remote-control battery cover held in the gel-pad gripper,
     the remote body lying on the table (closing direction along world +x). The fixed part and
     the grasped part are separate fragments (remote_body.xml, battery_cover_part.xml). -->
<mujoco model="battery_cover">
  <include file="../common/scene.xml"/>
  <include file="../common/gripper.xml"/>
  <include file="remote_body.xml"/>
  <include file="battery_cover_part.xml"/>
  <worldbody>
    <camera name="task_cam" pos="-0.09 -0.13 0.11" xyaxes="0.880 -0.474 0 0.247 0.458 0.854" fovy="45"/>
    <camera name="side_cam" pos="-0.02 0 0.25" xyaxes="1 0 0 0 1 0" fovy="35"/>
  </worldbody>
</mujoco>
