<!-- USB insertion (GrOMP): the female end of a USB-A extension cable held in the gel-pad
     gripper, a male USB-A plug clamped horizontally on the table (axis along world x, opening
     towards +x, contact blade down). The fixed part and the grasped part are separate fragments
     (usb_plug.xml, usb_receptacle.xml) so each can be reused and checked on its own. -->
<mujoco model="usb_insertion">
  <include file="../common/scene.xml"/>
  <include file="../common/gripper.xml"/>
  <include file="usb_plug.xml"/>
  <include file="usb_receptacle.xml"/>
  <worldbody>
    <camera name="task_cam" pos="0.08 -0.11 0.10" xyaxes="0.809 0.588 0 -0.254 0.349 0.902" fovy="40"/>
    <camera name="side_cam" pos="0.0 0.0 0.20" xyaxes="1 0 0 0 1 0" fovy="30"/>
  </worldbody>
</mujoco>
