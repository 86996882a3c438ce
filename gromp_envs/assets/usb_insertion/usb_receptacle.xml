<!-- USB insertion: the grasped part, the female end of a USB-A extension cable (receptacle).

     Units: metres. Body "object" is free; its frame follows the grasp convention of the project
     (at in-hand pose (0, 0, 0) it coincides with the tool frame): x across the 16.5 mm width of
     the housing (the pinch direction), y along the connector axis pointing backwards (towards
     the cable: the receptacle mates along -y), z across the 9 mm height, away from the tongue.
     The geometry is written in the connector frame "usb_connector" (xyaxes below): centre of
     the plastic housing (36 x 16.5 x 9 mm), x out of the opening (the mating direction), y
     across the width, z across the height with the tongue on the +z side. Sites:
     "usb_receptacle_face" on the axis at the opening's front face, "usb_grasp" at the nominal
     grasp point (6 mm behind the housing centre).

     Dimensions: metal shell inner 12.30 x 4.80 mm (0.30 mm sheet), 13.0 mm deep, so the
     12.00 x 4.50 mm plug shell has 0.15 mm clearance per side. The tongue (11.00 x 1.70 mm,
     z in [0.10, 1.80] mm, tip recessed 1.0 mm) fits the plug's 11.40 x 2.00 mm slot with
     0.20 mm / 0.15 mm clearance per side; turned upside down it lands on the plug's contact
     blade after 1.5 mm. The mouth has a 0.5 mm radius lead-in (four capsules rounding the
     shell's front edges), as the flared lips of a real receptacle shell. The plug's overmould
     stops the insertion when the plug is 12.0 mm deep (housing face against it). The gel pads
     touch only "usb_rec_grip", the housing's outer hull (contype 0, conaffinity 2, massless);
     the real pieces (contype 4) touch the plug but not the pads: one contact patch per pad. -->
<mujoco model="usb_receptacle">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="usb_part">
      <geom type="box" contype="4" conaffinity="1" condim="3" friction="0.3 0.005 0.0001"
            solref="0.002 1" solimp="0.95 0.99 0.0002 0.5 2" density="1300" material="usb_housing"/>
      <default class="usb_shell">
        <geom density="7900" material="usb_receptacle_metal"/>
      </default>
      <default class="usb_lead_in">
        <geom type="capsule" size="0.0005" density="7900" material="usb_receptacle_metal"/>
      </default>
      <default class="usb_part_visual">
        <geom contype="0" conaffinity="0" group="1" density="0"/>
      </default>
    </default>
  </default>
  <asset>
    <material name="usb_housing" rgba="0.10 0.10 0.11 1" specular="0.2"/>
    <material name="usb_receptacle_metal" rgba="0.78 0.79 0.82 1" specular="0.6" shininess="0.6"/>
    <material name="usb_tongue" rgba="0.15 0.35 0.80 1" specular="0.2"/>
  </asset>
  <worldbody>
    <body name="object" childclass="usb_part">
      <freejoint name="object_free"/>
      <frame name="usb_connector" xyaxes="0 -1 0 -1 0 0">
        <site name="usb_receptacle_face" pos="0.018 0 0" type="sphere" size="0.0005"
              rgba="1 0 0 0.5" group="5"/>
        <site name="usb_grasp" pos="-0.006 0 0" type="sphere" size="0.0005" rgba="0 0 1 0.5"
              group="5"/>
        <!-- metal shell, x in [5, 17.5] mm (the last 0.5 mm is the rounded lead-in) -->
        <geom name="usb_rec_shell_top" class="usb_shell" pos="0.01125 0 0.00255"
              size="0.00625 0.00645 0.00015"/>
        <geom name="usb_rec_shell_bottom" class="usb_shell" pos="0.01125 0 -0.00255"
              size="0.00625 0.00645 0.00015"/>
        <geom name="usb_rec_shell_left" class="usb_shell" pos="0.01125 0.0063 0"
              size="0.00625 0.00015 0.0024"/>
        <geom name="usb_rec_shell_right" class="usb_shell" pos="0.01125 -0.0063 0"
              size="0.00625 0.00015 0.0024"/>
        <!-- lead-in: capsules of radius 0.5 mm tangent to the cavity walls at x = 17.5 mm -->
        <geom name="usb_rec_lead_top" class="usb_lead_in" fromto="0.0175 -0.00645 0.0029 0.0175 0.00645 0.0029"/>
        <geom name="usb_rec_lead_bottom" class="usb_lead_in" fromto="0.0175 -0.00645 -0.0029 0.0175 0.00645 -0.0029"/>
        <geom name="usb_rec_lead_left" class="usb_lead_in" fromto="0.0175 0.00665 -0.0029 0.0175 0.00665 0.0029"/>
        <geom name="usb_rec_lead_right" class="usb_lead_in" fromto="0.0175 -0.00665 -0.0029 0.0175 -0.00665 0.0029"/>
        <!-- plastic housing around the shell, x in [5, 17.5] mm -->
        <geom name="usb_rec_housing_top" pos="0.01125 0 0.0036" size="0.00625 0.00825 0.0009"/>
        <geom name="usb_rec_housing_bottom" pos="0.01125 0 -0.0036" size="0.00625 0.00825 0.0009"/>
        <geom name="usb_rec_housing_left" pos="0.01125 0.00735 0" size="0.00625 0.0009 0.0027"/>
        <geom name="usb_rec_housing_right" pos="0.01125 -0.00735 0" size="0.00625 0.0009 0.0027"/>
        <!-- front face plates, x in [17.5, 18] mm, outside the lead-in -->
        <geom name="usb_rec_face_top" pos="0.01775 0 0.0037" size="0.00025 0.00825 0.0008"/>
        <geom name="usb_rec_face_bottom" pos="0.01775 0 -0.0037" size="0.00025 0.00825 0.0008"/>
        <geom name="usb_rec_face_left" pos="0.01775 0.00745 0" size="0.00025 0.0008 0.0029"/>
        <geom name="usb_rec_face_right" pos="0.01775 -0.00745 0" size="0.00025 0.0008 0.0029"/>
        <!-- solid back of the housing, x in [-18, 5] mm (the cavity's back wall at x = 5 mm) -->
        <geom name="usb_rec_back" pos="-0.0065 0 0" size="0.0115 0.00825 0.0045"/>
        <!-- tongue, x in [5, 17] mm, z in [0.10, 1.80] mm -->
        <geom name="usb_rec_tongue" pos="0.011 0 0.00095" size="0.006 0.0055 0.00085"
              material="usb_tongue"/>
        <!-- what the gel pads touch: the housing's outer hull (pads only, no mass) -->
        <geom name="usb_rec_grip" pos="0 0 0" size="0.018 0.00825 0.0045" contype="0" conaffinity="2"
              density="0" group="3"/>
        <geom name="usb_rec_cable" class="usb_part_visual" type="cylinder"
              fromto="-0.018 0 0 -0.045 0 0" size="0.0025" material="usb_housing"/>
      </frame>
    </body>
  </worldbody>
</mujoco>
