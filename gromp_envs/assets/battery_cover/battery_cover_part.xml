<!-- Battery cover: the grasped part, a slide-on battery cover of a TV remote control.

     Units: metres. Body "object" is free; its frame follows the grasp convention of the project
     (at in-hand pose (0, 0, 0) it coincides with the tool frame): x across the cover (the pinch
     direction), y along the closing direction, z into the remote (down for a cover lying
     outer-face up). The geometry is written in the frame "battery_cover" (xyaxes below): the
     centre of the top plate, x the closing direction, y across, z up (outer face).

     Dimensions: top plate 45 x 35 x 2 mm; side skirts 1.5 mm thick reaching 4 mm below the
     plate (they wrap the remote body; the pads grasp their outer faces); along the bottom of
     each skirt an inward rail 41 mm long, 1.0 mm wide, 0.8 mm thick (z in [-5.0, -4.2] mm);
     under the back end of the plate the latch tab (3 x 4 x 1.2 mm). Sites: "battery_latch_tab"
     on the tab's back face, "battery_cover_grip" at the nominal pinch point (9 mm above and
     14 mm behind the plate centre: the pads, 26 mm tall and 34 mm long, grip the outer faces
     of the skirts and the plate edge with their bottom 5 mm and end 1 mm above the skirts'
     bottom, clear of the remote body; they run past the cover's back end, so the skirts' end
     lies on the gel).
     The gel pads touch only "battery_grip", the hull of the skirts' outer faces (contype 0,
     conaffinity 2, massless); the cover's real pieces (contype 4) touch the remote body but not
     the pads, which keeps one contact patch per pad. -->
<mujoco model="battery_cover_part">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="battery_part">
      <geom type="box" contype="4" conaffinity="1" condim="3" friction="0.3 0.005 0.0001"
            solref="0.002 1" solimp="0.95 0.99 0.0002 0.5 2" density="1050" material="battery_cover"/>
      <default class="battery_part_visual">
        <geom contype="0" conaffinity="0" group="1" density="0"/>
      </default>
    </default>
  </default>
  <asset>
    <material name="battery_cover" rgba="0.20 0.20 0.23 1" specular="0.4"/>
    <material name="battery_cover_mark" rgba="0.35 0.35 0.40 1"/>
  </asset>
  <worldbody>
    <body name="object" childclass="battery_part">
      <freejoint name="object_free"/>
      <frame name="battery_cover" xyaxes="0 1 0 1 0 0">
        <site name="battery_latch_tab" pos="-0.022 0 -0.0016" type="sphere" size="0.0003"
              rgba="1 1 0 0.5" group="5"/>
        <site name="battery_cover_grip" pos="-0.014 0 0.009" type="sphere" size="0.0005"
              rgba="0 0 1 0.5" group="5"/>
        <geom name="battery_plate" pos="0 0 0" size="0.0225 0.0175 0.001"/>
        <geom name="battery_skirt_left" pos="0 0.01675 -0.003" size="0.0225 0.00075 0.002"/>
        <geom name="battery_skirt_right" pos="0 -0.01675 -0.003" size="0.0225 0.00075 0.002"/>
        <geom name="battery_rail_left" pos="0 0.0155 -0.0046" size="0.0205 0.0005 0.0004"/>
        <geom name="battery_rail_right" pos="0 -0.0155 -0.0046" size="0.0205 0.0005 0.0004"/>
        <geom name="battery_tab" pos="-0.0205 0 -0.0016" size="0.0015 0.002 0.0006"/>
        <!-- what the gel pads touch: the outer faces of the skirts and the plate edge (pads only,
             no mass) -->
        <geom name="battery_grip" pos="0 0 -0.002" size="0.0225 0.0175 0.003" contype="0"
              conaffinity="2" density="0" group="3"/>
        <!-- finger grip ridges on the outer face (visual only) -->
        <geom name="battery_grip_mark0" class="battery_part_visual" pos="-0.018 0 0.00105"
              size="0.0004 0.008 0.0001" material="battery_cover_mark"/>
        <geom name="battery_grip_mark1" class="battery_part_visual" pos="-0.0165 0 0.00105"
              size="0.0004 0.008 0.0001" material="battery_cover_mark"/>
        <geom name="battery_grip_mark2" class="battery_part_visual" pos="-0.015 0 0.00105"
              size="0.0004 0.008 0.0001" material="battery_cover_mark"/>
      </frame>
    </body>
  </worldbody>
</mujoco>
