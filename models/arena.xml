<!--
  One pursuit arena: the floor, the drawn boundary, the walls (present only when
  boundary="wall"), a light and the top-down orthographic camera.

  The lattice spans 0..L x 0..W cells; one cell is one metre and one control step is
  one `timestep`.  Python (crs_mujoco/sim/mjcf.py) resizes the floor, boundary lines,
  walls and camera to the configured arena size and attaches the agents; every
  other number here (heights, thicknesses, colours, solver options) is read from this
  file.
-->
<mujoco model="arena">
  <compiler angle="radian" autolimits="true"/>
  <!-- timestep: the control period (seconds).  Euler with no forces integrates a
       constant velocity exactly, which the grid-exact dynamics relies on. -->
  <option timestep="1.0" integrator="Euler" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="960" offheight="960"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.55 0.55 0.55" specular="0 0 0"/>
  </visual>

  <asset>
    <!-- plain colours, no textures: the arena is tiled a thousand times in one model -->
    <material name="floor" rgba="0.92 0.92 0.9 1" reflectance="0"/>
    <material name="boundary" rgba="0.15 0.15 0.15 1"/>
    <material name="wall" rgba="0.45 0.45 0.5 1"/>
  </asset>

  <default>
    <default class="boundary">
      <!-- drawn only: never collides -->
      <geom type="box" material="boundary" contype="0" conaffinity="0" group="1"
            size="0.15 0.15 0.02"/>
    </default>
    <default class="wall">
      <geom type="box" material="wall" contype="1" conaffinity="1" group="2"
            size="0.5 0.5 0.6"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 60" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="1 1 0.1" material="floor"
          contype="0" conaffinity="0" group="0"/>
    <geom name="boundary_south" class="boundary"/>
    <geom name="boundary_north" class="boundary"/>
    <geom name="boundary_west" class="boundary"/>
    <geom name="boundary_east" class="boundary"/>
    <geom name="wall_south" class="wall"/>
    <geom name="wall_north" class="wall"/>
    <geom name="wall_west" class="wall"/>
    <geom name="wall_east" class="wall"/>
    <!-- looks straight down; pos and fovy (the orthographic extent, metres) are set
         from the arena size so that the whole arena is framed.  It is made
         orthographic when the model is compiled (crs_mujoco/sim/mjcf.py): dm_control's
         MJCF schema does not know the `orthographic` attribute yet. -->
    <camera name="top" mode="fixed" fovy="1" pos="0 0 50"
            xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
