<!-- Battery cover (GrOMP): a slide-on remote-control battery cover held in the gel-pad gripper,
     the remote body lying on the table (closing direction along world +x). The fixed part and
     the grasped part are separate fragments (remote_body.xml, battery_cover_part.xml). -->
<mujoco model="battery_cover">
  <include file="../common/scene.xml"/>
  <include file="../common/gripper.xml"/>
  <include file="remote_body.xml"/>
  <include file="battery_cover_part.xml"/>
  <worldbody>
    <!-- Views along the closing direction from beyond the remote (+x), above: the remote body
         and the cover between the pads both stay in view (the fingers close along world y). -->
    <camera name="task_cam" pos="0.12 -0.05 0.11" xyaxes="0.336 0.942 0 -0.507 0.181 0.843" fovy="40"/>
    <camera name="side_cam" pos="0.10 -0.10 0.12" xyaxes="0.640 0.768 0 -0.429 0.357 0.830" fovy="40"/>
  </worldbody>
</mujoco>
