"""The former home of the MJCF composition and the grid dynamics, under their old names.

The composition and tiling of the arenas is `crs_mujoco.sim.mjcf`, the grid-exact
dynamics `crs_mujoco.sim.grid` (`TiledPhysics` is `grid.GridDynamics`), the seam
between the dynamics and the batched shell `crs_mujoco.sim.dynamics`. The names that
code outside `crs_mujoco.sim` imports from here stay importable.
"""

from crs_mujoco.sim.grid import GridDynamics as TiledPhysics
from crs_mujoco.sim.mjcf import TOP_CAMERA, agent_names, check_buildable, env_spec, env_xml

__all__ = ["TOP_CAMERA", "TiledPhysics", "agent_names", "check_buildable", "env_spec", "env_xml"]
