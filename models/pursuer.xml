<!--
  Body template for one pursuer: a planar point mass on two slide joints (x east,
  y north), with one sphere geom.  Python attaches one copy per pursuer, named
  pursuer_0, pursuer_1, ...  The motors are there for the force-limited physical
  dynamics; the grid-exact dynamics disables actuation and drives the joints'
  velocities directly.
-->
<mujoco model="pursuer">
  <default>
    <default class="pursuer">
      <joint type="slide" damping="0" armature="0" limited="false"/>
      <geom type="sphere" size="0.4" mass="1" contype="1" conaffinity="1"/>
      <motor ctrlrange="-1 1" gear="4"/>
    </default>
  </default>
  <worldbody>
    <body name="body" pos="0 0 0.4" childclass="pursuer">
      <joint name="x" axis="1 0 0"/>
      <joint name="y" axis="0 1 0"/>
      <geom name="sphere" rgba="0.86 0.24 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="x" joint="x" class="pursuer"/>
    <motor name="y" joint="y" class="pursuer"/>
  </actuator>
</mujoco>
