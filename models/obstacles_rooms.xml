<!--
  Obstacle map "rooms": two 1 m thick inner walls crossing at the centre of the 100 x 100
  arena split it into four rooms; each half-wall has a doorway 8 m wide (x or y from 20 to
  28 and from 72 to 80). The walls block motion (contacts) and sight (ray casts). Only the
  geoms' type, centre (x, y) and size are read (crs_mujoco/sim/obstacle_maps.py); the
  height is drawing only.
-->
<mujoco model="obstacles_rooms">
  <default>
    <default class="obstacle">
      <geom type="box" rgba="0.35 0.33 0.3 1"/>
    </default>
  </default>
  <worldbody>
    <!-- the east-west wall, y = 50 -->
    <geom name="wall_ew_west" class="obstacle" pos="10 50 0.5" size="10 0.5 0.5"/>
    <geom name="wall_ew_middle" class="obstacle" pos="50 50 0.5" size="22 0.5 0.5"/>
    <geom name="wall_ew_east" class="obstacle" pos="90 50 0.5" size="10 0.5 0.5"/>
    <!-- the north-south wall, x = 50 -->
    <geom name="wall_ns_south" class="obstacle" pos="50 10 0.5" size="0.5 10 0.5"/>
    <geom name="wall_ns_middle" class="obstacle" pos="50 50 0.5" size="0.5 22 0.5"/>
    <geom name="wall_ns_north" class="obstacle" pos="50 90 0.5" size="0.5 10 0.5"/>
  </worldbody>
</mujoco>
