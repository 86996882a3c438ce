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
    <!-- Views from behind the plug (-x), above: the plug and the receptacle between the pads
         both stay in view (the fingers close along world y). -->
    <camera name="task_cam" pos="-0.10 -0.05 0.10" xyaxes="0.399 -0.917 0 0.447 0.194 0.873" fovy="40"/>
    <camera name="side_cam" pos="-0.06 -0.10 0.09" xyaxes="0.800 -0.600 0 0.260 0.346 0.902" fovy="40"/>
  </worldbody>
</mujoco>
