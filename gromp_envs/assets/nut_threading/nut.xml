<!-- Nut threading: the grasped object, an M20 x 2.5 hex nut (30 mm across flats, 16 mm thick).

     Units: metres. Body "object" is a free body whose origin is the nut's centre; object z is the
     thread axis (the nut's faces are z = -8 mm and z = +8 mm). Two flats face object +x and -x,
     so a parallel-jaw grasp along object x pinches two opposite flats.

     The gripping shape is a solid hexagonal prism (three boxes whose union is the prism, for
     multi-point box-box contact with the gel pads). It has contype 8 / conaffinity 3: it touches
     the gel pads (contype 2), the fingers, the table and the bolt head (contype 1) but never the
     bolt's shank (contype 4 / conaffinity 3); boxes 1 and 2 have conaffinity 1, so only box 0
     (whose corners are the hexagon's, carrying the two flats facing the pads) touches the pads:
     one contact patch per pad. The nut meets the bolt only through its
     internal thread: capsule teeth on a right-handed helix of 2.5 mm lead (class "nut_thread",
     added in Python by gromp_envs.tasks.nut_threading.add_thread_geoms; by default 8 teeth per
     turn over the whole thickness).

     Mass and inertia of a steel ISO 4032 M20 nut (about 55 g) are given explicitly; the geoms
     carry no mass. -->
<mujoco model="nut_threading_nut">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="nut_body">
      <geom type="box" contype="8" conaffinity="3" condim="3" friction="0.3 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.001 0.5 2" material="nut_steel" mass="0"/>
    </default>
    <default class="nut_thread">
      <!-- same steel-on-steel contact as class "bolt_thread" -->
      <geom type="capsule" contype="4" conaffinity="4" condim="3" friction="0.3 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.001 0.5 2" material="nut_steel" mass="0"
            group="2"/>
    </default>
  </default>
  <asset>
    <material name="nut_steel" rgba="0.80 0.66 0.38 1" specular="0.6" shininess="0.6"/>
  </asset>
  <worldbody>
    <body name="object">
      <freejoint name="object_free"/>
      <inertial pos="0 0 0" mass="0.055" diaginertia="5.7e-6 5.7e-6 9.0e-6"/>
      <geom name="nut_hex0" class="nut_body" size="0.015 0.00866025 0.008"/>
      <geom name="nut_hex1" class="nut_body" size="0.015 0.00866025 0.008" euler="0 0 1.04719755"
            conaffinity="1"/>
      <geom name="nut_hex2" class="nut_body" size="0.015 0.00866025 0.008" euler="0 0 2.09439510"
            conaffinity="1"/>
      <site name="nut_bottom" pos="0 0 -0.008" type="sphere" size="0.0005" rgba="1 0 0 0.5"
            group="5"/>
    </body>
  </worldbody>
</mujoco>
