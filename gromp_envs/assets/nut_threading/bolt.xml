<!-- Nut threading: the fixed part, an M20 x 2.5 hex bolt standing on its head, axis vertical.

     Units: metres. Body "bolt" is static (no joint): its origin is the centre of the head's bottom
     face, resting on the table plane; bolt z is the thread axis, pointing up. The head is a
     30 mm across-flats, 12.5 mm hexagonal prism (three boxes whose union is the prism); the
     threaded shank starts on top of it (z = 12.5 mm) and is 30 mm long. Site "bolt_thread_top"
     marks the axis point at the end of the thread.

     Only the head, the core of the shank and its end face live here. The helical thread ridge
     (a chain of capsules along a right-handed helix of 2.5 mm lead, built by
     gromp_envs.tasks.nut_threading.add_thread_geoms because its size depends on the parameters)
     is added to this body in Python with class "bolt_thread".

     Collision bits (common gripper: pads contype 2 / conaffinity 1, other geoms 1 / 1): the shank
     and its thread ridge have contype 4 / conaffinity 3. They collide with the fingers, the pads
     and the nut's thread ridge (contype 4 / conaffinity 4), but not with the nut's gripping prism
     (contype 8 / conaffinity 3), which has no hole: the nut touches the shank through its
     threads only. The head (default bits 1 / 1) is the opposite: the nut's face stops on it,
     its ridge does not (a screwed-down nut then has a few face contacts instead of dozens of
     ridge-on-head ones). -->
<mujoco model="nut_threading_bolt">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="bolt_thread">
      <!-- Steel on steel, lightly oiled (mu 0.3). Nearly hard contact: timeconst 4 ms (stable at
           timesteps up to 2 ms), impedance 0.99 within 1 mm, i.e. about 20 micrometres of
           penetration at 30 N. -->
      <geom type="capsule" contype="4" conaffinity="3" condim="3" friction="0.3 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.001 0.5 2" material="bolt_steel" group="2"/>
    </default>
    <default class="bolt_visual">
      <geom contype="0" conaffinity="0" group="1" mass="0" material="bolt_steel"/>
    </default>
  </default>
  <asset>
    <material name="bolt_steel" rgba="0.70 0.72 0.75 1" specular="0.7" shininess="0.7"/>
  </asset>
  <worldbody>
    <body name="bolt" pos="0 0 0">
      <!-- head: a hexagonal prism for the eye, a 28 mm cylinder for contact; it has the default
           collision bits (1 / 1) so it stops the nut's prism (not its thread ridge) -->
      <geom name="bolt_head_collision" type="cylinder" pos="0 0 0.00625" size="0.014 0.00625"
            condim="3" friction="0.3 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001 0.5 2"
            rgba="0 0 0 0" group="3"/>
      <geom name="bolt_head0" class="bolt_visual" type="box" pos="0 0 0.00625"
            size="0.015 0.00866025 0.00625"/>
      <geom name="bolt_head1" class="bolt_visual" type="box" pos="0 0 0.00625"
            size="0.015 0.00866025 0.00625" euler="0 0 1.04719755"/>
      <geom name="bolt_head2" class="bolt_visual" type="box" pos="0 0 0.00625"
            size="0.015 0.00866025 0.00625" euler="0 0 2.09439510"/>
      <!-- core of the threaded shank: minor radius 8.6 mm, z in [12.5, 42.5] mm -->
      <geom name="bolt_core" class="bolt_thread" type="cylinder" pos="0 0 0.0275"
            size="0.0086 0.015"/>
      <site name="bolt_thread_top" pos="0 0 0.0425" type="sphere" size="0.0005" rgba="0 1 0 0.5"
            group="5"/>
    </body>
  </worldbody>
</mujoco>
