<!--
  Obstacle map "pillars": nine round pillars of radius 3 m on a 3 x 3 lattice, 25 m apart,
  for the 100 x 100 arena. Each pillar blocks motion (contacts) and sight (ray casts).
  Only the geoms' type, centre (x, y) and size are read (crs_mujoco/sim/obstacle_maps.py);
  the height is drawing only.
-->
<mujoco model="obstacles_pillars">
  <default>
    <default class="obstacle">
      <geom type="cylinder" rgba="0.35 0.33 0.3 1"/>
    </default>
  </default>
  <worldbody>
    <geom name="pillar_sw" class="obstacle" pos="25 25 0.5" size="3 0.5"/>
    <geom name="pillar_s" class="obstacle" pos="50 25 0.5" size="3 0.5"/>
    <geom name="pillar_se" class="obstacle" pos="75 25 0.5" size="3 0.5"/>
    <geom name="pillar_w" class="obstacle" pos="25 50 0.5" size="3 0.5"/>
    <geom name="pillar_c" class="obstacle" pos="50 50 0.5" size="3 0.5"/>
    <geom name="pillar_e" class="obstacle" pos="75 50 0.5" size="3 0.5"/>
    <geom name="pillar_nw" class="obstacle" pos="25 75 0.5" size="3 0.5"/>
    <geom name="pillar_n" class="obstacle" pos="50 75 0.5" size="3 0.5"/>
    <geom name="pillar_ne" class="obstacle" pos="75 75 0.5" size="3 0.5"/>
  </worldbody>
</mujoco>
