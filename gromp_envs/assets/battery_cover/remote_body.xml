<!-- Battery cover: the fixed part, the battery end of a TV remote control lying on the table.

     Units: metres. Body "battery_body" is static; its origin is the bottom centre of the remote
     body on the table. Frame "battery_seat" (and site of the same name) is where the cover's
     frame sits when the cover is fully closed: x is the closing (sliding) direction, y across the
     remote, z up (normal to the cover's outer face).

     The cover slides on from the back (-x) like a drawer: its two inward-pointing side rails
     ride on the rail ledges (top at z = -5.0 mm) and enter the grooves under the compartment
     block (groove 1.0 mm tall for the 0.8 mm rail, 0.2 mm deep beyond the rail tip); the skirts
     straddle the 31.6 mm wide compartment block with 0.2 mm clearance per side, behind 0.5 mm
     radius lead-ins (capsules rounding the block's back corners). The front block (x > 22.5 mm)
     is the end stop. The latch: a tab under the cover's back end runs in a 5 mm channel and rides
     over the spring-loaded catch (body "battery_catch", slide joint "battery_catch_slide",
     1.2 mm travel, ramp of 27 deg on its back side); once the tab has passed, the catch springs
     up behind it and its vertical front face at x = -22.2 mm holds the cover closed.
     All pieces are convex boxes and capsules. -->
<mujoco model="battery_remote_body">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="battery_fixture">
      <!-- Moulded ABS: stiff contacts (timeconst = 2 x 1 ms timestep), friction 0.3. -->
      <geom type="box" condim="3" friction="0.3 0.005 0.0001" solref="0.002 1"
            solimp="0.95 0.99 0.0002 0.5 2" material="battery_remote"/>
    </default>
  </default>
  <asset>
    <material name="battery_remote" rgba="0.12 0.12 0.14 1" specular="0.3"/>
    <material name="battery_catch" rgba="0.85 0.45 0.10 1" specular="0.3"/>
  </asset>
  <worldbody>
    <body name="battery_body" pos="0 0 0" childclass="battery_fixture">
      <frame name="battery_seat" pos="0 0 0.020">
        <site name="battery_seat" type="sphere" size="0.0005" rgba="0 1 0 0.5" group="5"/>
        <!-- rail ledge (31 mm wide: the rails rest on its outer 0.5 mm; the pads pass 1 mm outside
             it), x in [-60, 22.5] mm, top z = -5.0 mm, and the core below it -->
        <geom name="battery_ledge" pos="-0.01875 0 -0.0055" size="0.04125 0.0155 0.0005"/>
        <geom name="battery_core" pos="-0.010 0 -0.013" size="0.050 0.013 0.007"/>
        <!-- groove bottom core between the rails, z in [-5, -4] mm -->
        <geom name="battery_groove_core" pos="0 0 -0.0045" size="0.0225 0.0148 0.0005"/>
        <!-- compartment block, z in [-4, -1.15] mm, split around the latch channel -->
        <geom name="battery_block_left" pos="0 0.0089 -0.002575" size="0.0225 0.0064 0.001425"/>
        <geom name="battery_block_right" pos="0 -0.0089 -0.002575" size="0.0225 0.0064 0.001425"/>
        <geom name="battery_block_edge_left" pos="0.00025 0.01555 -0.002575"
              size="0.02225 0.00025 0.001425"/>
        <geom name="battery_block_edge_right" pos="0.00025 -0.01555 -0.002575"
              size="0.02225 0.00025 0.001425"/>
        <geom name="battery_lead_left" type="capsule" size="0.0005"
              fromto="-0.022 0.0153 -0.0035 -0.022 0.0153 -0.00165"/>
        <geom name="battery_lead_right" type="capsule" size="0.0005"
              fromto="-0.022 -0.0153 -0.0035 -0.022 -0.0153 -0.00165"/>
        <geom name="battery_channel_bottom" pos="0 0 -0.00325" size="0.0225 0.0025 0.00075"/>
        <geom name="battery_channel_end" pos="0.00275 0 -0.001825" size="0.01975 0.0025 0.000675"/>
        <!-- front block (end stop), x in [22.5, 40] mm, flush with the closed cover -->
        <geom name="battery_front" pos="0.03125 0 -0.0095" size="0.00875 0.0175 0.0105"/>
        <body name="battery_catch">
          <joint name="battery_catch_slide" type="slide" axis="0 0 1" range="-0.0012 0"
                 stiffness="2000" springref="0" damping="5" armature="0.01"/>
          <inertial pos="-0.023 0 -0.0025" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
          <geom name="battery_catch_block" pos="-0.0227 0 -0.0025" size="0.0005 0.002 0.001"
                material="battery_catch"/>
          <geom name="battery_catch_ramp" pos="-0.023966 0 -0.002218" euler="0 -0.46365 0"
                size="0.001006 0.002 0.0003" material="battery_catch"/>
          <site name="battery_catch_face" pos="-0.0222 0 -0.0015" type="sphere" size="0.0003"
                rgba="1 0 0 0.5" group="5"/>
        </body>
      </frame>
    </body>
  </worldbody>
  <contact>
    <!-- the catch slides inside the body: no contact with its own housing (the parent is
         static, so MuJoCo's parent filter does not apply) -->
    <exclude body1="battery_body" body2="battery_catch"/>
  </contact>
</mujoco>
