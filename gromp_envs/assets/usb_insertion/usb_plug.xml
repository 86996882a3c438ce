<!-- USB insertion: the fixed part, a male USB-A connector (plug) held horizontally in a clamp.

     Units: metres. Body "usb_plug" is static (no joint): its origin is the bottom centre of the
     clamp, resting on the table plane. Frame "usb_plug_mouth" (and site of the same name) sits on
     the plug's axis at the front face of its metal shell: mouth x points out of the plug (the
     mating direction, towards the receptacle), y across the 12 mm width, z across the 4.5 mm
     height, with the contact blade on the -z side.

     Dimensions (USB 2.0 Standard-A plug): shell outer 12.00 x 4.50 mm, 12.0 mm long, stamped
     from 0.30 mm sheet (inner 11.40 x 3.90 mm). The plastic contact blade fills the inner width,
     is 1.90 mm thick against the -z wall and recessed 0.50 mm behind the mouth, leaving a 2.00 mm
     slot on the +z side for the receptacle's tongue. Every piece is a convex box so that
     box-box collision (multi-point manifolds) is used throughout. -->
<mujoco model="usb_plug">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="usb_fixture">
      <!-- Stiff, nearly hard contact for 0.3 mm sheet metal: timeconst = 2 x timestep (1 ms),
           impedance ramps to 0.99 within 0.2 mm of penetration. -->
      <geom type="box" condim="3" friction="0.3 0.005 0.0001" solref="0.002 1"
            solimp="0.95 0.99 0.0002 0.5 2" material="usb_metal"/>
    </default>
    <default class="usb_plug_visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>
  <asset>
    <material name="usb_metal" rgba="0.72 0.74 0.78 1" specular="0.6" shininess="0.6"/>
    <material name="usb_clamp" rgba="0.55 0.57 0.60 1" specular="0.4"/>
    <material name="usb_plug_plastic" rgba="0.08 0.08 0.09 1" specular="0.2"/>
    <material name="usb_blade" rgba="0.95 0.95 0.93 1" specular="0.2"/>
  </asset>
  <worldbody>
    <body name="usb_plug" pos="0 0 0">
      <frame name="usb_plug_mouth" pos="0 0 0.040">
        <site name="usb_plug_mouth" type="sphere" size="0.0005" rgba="0 1 0 0.5" group="5"/>
        <!-- the connector proper (shell and blade); the env may roll this frame about the axis -->
        <frame name="usb_plug_connector">
          <!-- metal shell: x in [-12, 0] mm -->
          <geom name="usb_plug_shell_top" class="usb_fixture" pos="-0.006 0 0.0021"
                size="0.006 0.006 0.00015"/>
          <geom name="usb_plug_shell_bottom" class="usb_fixture" pos="-0.006 0 -0.0021"
                size="0.006 0.006 0.00015"/>
          <geom name="usb_plug_shell_left" class="usb_fixture" pos="-0.006 0.00585 0"
                size="0.006 0.00015 0.00195"/>
          <geom name="usb_plug_shell_right" class="usb_fixture" pos="-0.006 -0.00585 0"
                size="0.006 0.00015 0.00195"/>
          <!-- contact blade: x in [-12, -0.5] mm, z in [-1.95, -0.05] mm -->
          <geom name="usb_plug_blade" class="usb_fixture" pos="-0.00625 0 -0.001"
                size="0.00575 0.0057 0.00095" material="usb_blade"/>
        </frame>
        <!-- overmould (16 x 8 mm) behind the shell: x in [-32, -12] mm; it is the insertion stop -->
        <geom name="usb_plug_overmould" class="usb_fixture" pos="-0.022 0 0"
              size="0.010 0.008 0.004" material="usb_plug_plastic"/>
        <!-- clamp block from the table up to the overmould: x in [-32, -14] mm -->
        <geom name="usb_plug_clamp" class="usb_fixture" pos="-0.023 0 -0.022"
              size="0.009 0.012 0.018" material="usb_clamp"/>
        <geom name="usb_plug_cable" class="usb_plug_visual" type="cylinder" fromto="-0.032 0 0 -0.060 0 0"
              size="0.0025" material="usb_plug_plastic"/>
      </frame>
    </body>
  </worldbody>
</mujoco>
