"""MJCF composition and tiling: the arenas of both dynamics as one compiled MjModel.

`compose_env_mjcf` builds one arena with `n_pursuers` + `n_evaders` bodies from the
files in `models/` with dm_control's `mjcf`; `build_model` tiles `num_envs` copies of it
into one compiled `MjModel`, arenas side by side and nothing crossing between them, so
that one `mj_step` advances every env. How the bodies then move is the dynamics'
(`sim/grid.py`: the lattice; `sim/physical.py`: bodies with mass and contacts; the
seam between them and the batched shell: `sim/dynamics.py`).

The model's arena (MJCF `<size memory>`) is sized for what a step can need
(`arena_bytes`), not by MuJoCo's own guess, which grows with the square of the model.
"""

from __future__ import annotations

import ctypes
import functools
import gc
import math
import os
import re
import sys

import mujoco
import numpy as np

from crs_mujoco import resources
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.params import Params, as_params

ARENA_GAP_CELLS = 4
"""Empty cells between neighbouring tiled arenas."""
TILE_BLOCK = 32
"""Arenas per block when tiling (MjSpec attach grows quadratically in one flat spec)."""
GRID_DISABLE = (
    mujoco.mjtDisableBit.mjDSBL_GRAVITY
    | mujoco.mjtDisableBit.mjDSBL_ACTUATION
    | mujoco.mjtDisableBit.mjDSBL_CONTACT
    | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    | mujoco.mjtDisableBit.mjDSBL_SPRING
    | mujoco.mjtDisableBit.mjDSBL_DAMPER
)
"""What the grid dynamics' model turns off: it drives joint velocities itself (`sim/grid.py`)."""


def _mjcf():
    """dm_control's mjcf, imported without letting it load an OpenGL backend.

    dm_control chooses a GL backend from MUJOCO_GL when first imported; composing XML
    needs none, and loading one costs tens of MB (and warns without a display).
    Rendering in this package goes through `mujoco.Renderer`, which is unaffected.
    """
    if "dm_control._render" not in sys.modules:
        previous = os.environ.get("MUJOCO_GL")
        os.environ["MUJOCO_GL"] = "disable"
        try:
            from dm_control import mjcf
        finally:
            if previous is None:
                os.environ.pop("MUJOCO_GL", None)
            else:
                os.environ["MUJOCO_GL"] = previous
        return mjcf
    from dm_control import mjcf

    return mjcf


def agent_names(config: EnvConfig) -> list[str]:
    """`pursuer_0..`, then `evader_0..`: the agent ids and the order of bodies in a tile."""
    return [f"pursuer_{i}" for i in range(config.n_pursuers)] + [
        f"evader_{k}" for k in range(config.n_evaders)
    ]


def compose_env_mjcf(config: EnvConfig, obstacles=()):
    """One arena with its agents, as a dm_control `mjcf.RootElement`.

    Where the floor, the drawn boundary lines, the walls and the camera go comes from
    the config's `Arena`; how thick and high they are, from `models/arena.xml`.
    `obstacles` (dicts of `game/obstacles.py`, physical mode): a contact geom
    `obstacle_{i}` each, a box or a cylinder for a disc, on a static body of its own
    (`STATIC_PREFIX`) at the obstacle's centre (`PhysicalArenas.set_obstacles` moves the
    body).
    """
    mjcf = _mjcf()
    models = resources.models_dir()
    arena = mjcf.from_path(str(models / "arena.xml"))
    arena.model = "crs_pursuit"
    shape = config.arena
    L, W = shape.size
    centre = shape.centre

    floor = arena.find("geom", "floor")
    floor.size = [L / 2, W / 2, floor.size[2]]
    floor.pos = [centre[0], centre[1], 0]
    for side, ((x0, y0), (x1, y1)) in shape.sides().items():
        horizontal = y0 == y1
        # the drawn boundary line lies on the side; a wall's inner face stands on it
        line = arena.find("geom", f"boundary_{side}")
        half = line.dclass.geom.size if line.size is None else line.size
        thick, height = half[0], half[2]
        mid = [(x0 + x1) / 2, (y0 + y1) / 2]
        if horizontal:
            line.size = [L / 2 + thick, thick, height]
        else:
            line.size = [thick, W / 2 + thick, height]
        line.pos = [mid[0], mid[1], height]
        wall = arena.find("geom", f"wall_{side}")
        if not shape.walled:
            wall.remove()
            continue
        half = wall.dclass.geom.size
        thick, height = half[0], half[2]
        outward = {"south": (0, -1), "north": (0, 1), "west": (-1, 0), "east": (1, 0)}[side]
        if horizontal:
            wall.size = [L / 2 + 2 * thick, thick, height]
        else:
            wall.size = [thick, W / 2 + 2 * thick, height]
        wall.pos = [mid[0] + outward[0] * thick, mid[1] + outward[1] * thick, height]
        if config.physical:  # on a static body of its own (STATIC_BODIES)
            size, pos, dclass = list(wall.size), list(wall.pos), wall.dclass
            wall.remove()
            body = arena.worldbody.add("body", name=f"{STATIC_PREFIX}wall_{side}", pos=pos)
            body.add("geom", name=f"wall_{side}", dclass=dclass, size=size)

    for i, o in enumerate(obstacles):
        x, y = o["center"]
        body = arena.worldbody.add(
            "body", name=f"{STATIC_PREFIX}obstacle_{i}", pos=[x, y, OBSTACLE_HEIGHT]
        )
        if o["shape"] == "box":
            kind, size = "box", [*o["half_size"], OBSTACLE_HEIGHT]
        else:
            kind, size = "cylinder", [o["radius"], OBSTACLE_HEIGHT]
        body.add(
            "geom",
            name=f"obstacle_{i}",
            type=kind,
            size=size,
            group=2,
            contype=1,
            conaffinity=1,
            rgba=OBSTACLE_RGBA,
        )

    camera = arena.find("camera", "top")
    camera.pos = [centre[0], centre[1], camera.pos[2] + shape.extent]
    camera.fovy = min(top_camera_extent(config), MJCF_FOVY_MAX)

    for name in agent_names(config):
        role = name.split("_")[0]
        body = mjcf.from_path(str(models / f"{role}.xml"))
        body.model = name
        arena.attach(body)
    return arena


OBSTACLE_HEIGHT = 0.5
"""Half-height of the obstacle geoms, metres (drawing only: the agents move in the plane)."""
OBSTACLE_RGBA = [0.35, 0.33, 0.3, 1]
"""The obstacle geoms' colour (that of the maps in `models/`)."""
TOP_CAMERA = "top"
"""Name of the arena's top-down camera (models/arena.xml)."""
STATIC_PREFIX = "static_"
"""Physical mode: every wall and obstacle geom sits on a body of its own (`static_<geom
name>`, no joints, so fixed). MuJoCo's broad phase pairs bodies by their bounding
boxes: on the world body, whose box spans every tiled arena, the walls would be paired
with every agent of every arena and sorted out geom by geom in the mid phase; on bodies
of their own, an agent meets only the walls and obstacles near it
(`benchmarks/physics_layout.py`)."""
CAMERA_MARGIN = 1.06
"""The top camera frames the arena's longer side times this."""
MJCF_FOVY_MAX = 179.99
"""The largest camera fovy written into the MJCF: MuJoCo's parser and compiler refuse
fovy >= 180 whatever the projection, although an orthographic camera's fovy is its
vertical extent in metres. An arena whose side is 170 cells or more (framed by more
than 180 m) gets this in its MJCF and its true extent in the compiled model
(`build_model`), which is what the renderer reads."""


def top_camera_extent(config: EnvConfig) -> float:
    """The vertical extent, metres, of the orthographic top camera: the whole arena."""
    return config.arena.extent * CAMERA_MARGIN


@functools.lru_cache(maxsize=64)
def check_buildable(config: EnvConfig) -> None:
    """Compile one env of `config`, so that a config MuJoCo cannot build is refused
    before anything is written: a ValueError, on one line, naming the arena size."""
    try:
        env_spec(config).compile()
    except ValueError as err:
        reason = "; ".join(line.strip() for line in str(err).splitlines() if line.strip())
        raise ValueError(
            f"EnvConfig.arena_size={list(config.arena_size)} cannot be simulated: "
            f"MuJoCo says: {reason}"
        ) from None


def env_spec(config: EnvConfig, obstacles=()) -> mujoco.MjSpec:
    """One env as an MjSpec: the dm_control composition (with `obstacles`, see
    `compose_env_mjcf`), with the top camera orthographic."""
    spec = mujoco.MjSpec.from_string(compose_env_mjcf(config, obstacles).to_xml_string())
    # dm_control's schema lacks the camera's `orthographic` attribute, so it is set here.
    spec.camera(TOP_CAMERA).proj = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
    _drop_attachment_bodies(spec, agent_names(config))
    _bake_defaults(spec)
    return spec


def _bake_defaults(spec: mujoco.MjSpec) -> None:
    """Drop the default classes once their values are in the elements.

    MjSpec resolves every element's attributes from its class when it is parsed, so the
    classes are only bookkeeping afterwards; dm_control's namespacing makes nine of them
    per env, which would be copied into every tile (about 120 KB each).
    """
    main = spec.default
    for group in (
        spec.bodies,
        spec.joints,
        spec.geoms,
        spec.sites,
        spec.actuators,
        spec.cameras,
        spec.lights,
        spec.materials,
    ):
        for element in group:
            element.classname = main
    for body in spec.bodies:
        body.childclass = ""
    # Children are listed after their parents: delete from the end.
    for name in reversed(_class_names(spec)):
        default = spec.find_default(name)
        if default is not None and name != main.name:
            spec.delete(default)


def _class_names(spec: mujoco.MjSpec) -> list[str]:
    """Names of the spec's default classes, from its MJCF (MjSpec has no list of them)."""
    return re.findall(r'<default class="([^"]*)"', spec.to_xml())


_MOVED = "moved__"


def _drop_attachment_bodies(spec: mujoco.MjSpec, names: list[str]) -> None:
    """Hang each agent body straight from the world instead of from dm_control's frame body.

    `mjcf.attach` wraps every attached model in an empty body; with a thousand tiled
    arenas those wrappers double the bodies that every mj_step walks. Each agent's
    subtree (body, joints, geoms, and the actuators on its joints) moves onto a frame
    at the wrapper's pose, and keeps its names.
    """
    spec.copy_during_attach = True
    for name in names:
        wrapper = spec.body(f"{name}/")
        if wrapper.geoms or wrapper.joints:
            raise RuntimeError(f"attachment body of {name} is not empty")
        frame = spec.worldbody.add_frame(pos=wrapper.pos, quat=wrapper.quat)
        frame.attach_body(spec.body(f"{name}/body"), _MOVED, "")
        spec.delete(wrapper)
    for group in (spec.bodies, spec.joints, spec.geoms, spec.sites, spec.actuators, spec.cameras):
        for element in group:
            if element.name.startswith(_MOVED):
                element.name = element.name[len(_MOVED) :]
    for actuator in spec.actuators:
        if actuator.target.startswith(_MOVED):
            actuator.target = actuator.target[len(_MOVED) :]


def env_xml(config: EnvConfig) -> str:
    """The MJCF of one env, as compiled (what logs attach as the scene's model)."""
    spec = env_spec(config)
    spec.compile()
    return spec.to_xml()


def tile_origins(num_envs: int, arena_size: tuple[int, int], row: bool = False) -> np.ndarray:
    """World position (metres) of each env's lattice origin. Returns (B, 2) float64.

    Arenas are tiled in a square, or with `row` in one row along x (the physical mode:
    MuJoCo's broad phase sweeps along one axis, and only a row keeps the bodies of
    different arenas apart along it; measured in `benchmarks/physics_layout.py`)."""
    cols = num_envs if row else math.ceil(math.sqrt(num_envs))
    pitch = np.asarray(arena_size, dtype=np.float64) + ARENA_GAP_CELLS
    b = np.arange(num_envs)
    return np.stack([(b % cols) * pitch[0], (b // cols) * pitch[1]], -1)


DRAWING_ONLY = ("floor", "boundary_south", "boundary_north", "boundary_west", "boundary_east")
"""The geoms of `models/arena.xml` that are only drawn (no contacts)."""


def _strip_drawing(spec: mujoco.MjSpec) -> None:
    """Drop what only the videos draw (the floor, the boundary lines, the camera and the
    light) from an arena stepped by the physical mode: every mj_step would compute their
    poses for nothing (the videos compose an arena of their own)."""
    for name in DRAWING_ONLY:
        spec.delete(spec.geom(name))
    spec.delete(spec.camera(TOP_CAMERA))
    for light in list(spec.lights):
        spec.delete(light)


def tile_key(config: EnvConfig) -> tuple:
    """What an env's tile in a tiled model depends on: envs of equal keys get equal tiles."""
    return (config.arena_size, config.n_pursuers, config.n_evaders, config.boundary)


def build_model(
    config: EnvConfig | Params, num_envs: int, physical: bool = False, obstacles=None
) -> mujoco.MjModel:
    """Compile `num_envs` tiled copies of the env MJCF into one MjModel.

    With per-env `Params`, env b's tile is composed from its own config (its walls).
    Names inside env b are prefixed `block_{b // TILE_BLOCK}/env_{b}/`. `physical`
    keeps gravity, actuation and contacts on (`sim/physical.py`); otherwise the grid
    dynamics disables them. `obstacles`: one list of obstacle dicts, given to every
    arena (`compose_env_mjcf`; `PhysicalArenas.set_obstacles` moves them per env).
    """
    params = as_params(config)
    config = params.shape
    children: dict = {}

    def child_of(b: int) -> mujoco.MjSpec:
        cfg = params.config_of(b)
        key = tile_key(cfg)
        if key not in children:
            children[key] = env_spec(cfg, obstacles or ())
            if physical:
                _strip_drawing(children[key])
        return children[key]

    sizes = {}  # per distinct tile: (bodies, dofs, contacts)
    total = np.zeros(3, dtype=np.int64)
    for b in range(num_envs):
        tile = child_of(b)
        if id(tile) not in sizes:
            sizes[id(tile)] = _tile_size(tile, physical, config.agent_contacts)
        total += sizes[id(tile)]
    bodies, dofs, contacts = (int(v) for v in total)
    if physical and bodies + 1 > MAX_PHYSICAL_BODIES:
        raise ValueError(
            f"num_envs={num_envs} physical arenas make {bodies + 1} bodies in one model; "
            f"MuJoCo's broad phase takes at most {MAX_PHYSICAL_BODIES}"
        )
    child = child_of(0)
    origins = tile_origins(num_envs, config.arena_size, row=physical)
    world = mujoco.MjSpec.from_string(env_xml_header(child))
    world.memory = arena_bytes(bodies + 1, dofs, contacts, physical)
    for start in range(0, num_envs, TILE_BLOCK):
        block = mujoco.MjSpec.from_string(env_xml_header(child))
        for b in range(start, min(start + TILE_BLOCK, num_envs)):
            frame = block.worldbody.add_frame(pos=[*origins[b], 0.0])
            block.attach(child_of(b).copy(), frame=frame, prefix=f"env_{b}/")
        world.attach(
            block, frame=world.worldbody.add_frame(), prefix=f"block_{start // TILE_BLOCK}/"
        )
    period_s = child.option.timestep
    model = world.compile()
    extent = top_camera_extent(config)
    # beyond what an MJCF may say (see MJCF_FOVY_MAX); a physical model has no camera
    if extent > MJCF_FOVY_MAX and not physical:
        for b in range(num_envs):
            model.camera(f"block_{b // TILE_BLOCK}/env_{b}/{TOP_CAMERA}").fovy[0] = extent
    children.clear()
    del world, block, child
    gc.collect()
    _release_freed_memory()
    model.opt.timestep = period_s / config.physics_substeps
    if config.dynamics == "grid" and not physical:
        model.opt.disableflags |= int(GRID_DISABLE)
    return model


ARENA_BASE = 1 << 20
"""Bytes of every model's arena (MJCF `<size memory>`) beyond what `arena_bytes` counts."""
GRID_STACK_PER_DOF = 256
"""Arena bytes per degree of freedom under the grid dynamics (contacts and constraints
off, so the arena is mj_step's stack only: measured 72 bytes per dof)."""
PHYSICAL_STACK_PER_DOF = 1024
"""Arena bytes per degree of freedom in the physical mode, for the solver's stack."""
CONTACT_BYTES = 4096
"""Arena bytes per contact the physical mode can make: the contact, its four constraint
rows (pyramidal cone, condim 3) and their share of the solver's stack (measured about
1.6 kB)."""
BROADPHASE_PAIR_BYTES = 8
"""Arena bytes per pair of bodies: MuJoCo's broad phase reserves room on its stack for
every pair of bodies, nbody (nbody - 1) / 2 of them, and sorts them in as much again."""
MAX_PHYSICAL_BODIES = 65535
"""Most bodies one physical model may hold: MuJoCo's broad phase packs a pair of body
ids into one int, 16 bits each."""


def arena_bytes(nbody: int, nv: int, contacts: int, physical: bool) -> int:
    """The arena (MJCF `<size memory>`, bytes) that a tiled model of `nbody` bodies, `nv`
    dofs and at most `contacts` simultaneous contacts needs.

    MuJoCo's own guess (`memory="-1"`) grows with the square of the model (1.8 GB at
    1024 grid envs, 27 GB at 4096, where the allocation failed); the grid dynamics needs
    only its stack, linear in the dofs. The physical mode needs room for every contact
    the arenas can make at once and for the broad phase's pairs of bodies (quadratic:
    the reason a physical batch is split over models of a bounded size). An overflow of
    the stack is an error of MuJoCo's; one of contacts or constraints only a warning,
    which the physical dynamics turns into an error (`check_arena`).
    """
    if not physical:
        return ARENA_BASE + GRID_STACK_PER_DOF * nv
    pairs = nbody * (nbody - 1) // 2
    return (
        ARENA_BASE
        + BROADPHASE_PAIR_BYTES * pairs
        + PHYSICAL_STACK_PER_DOF * nv
        + CONTACT_BYTES * contacts
    )


_ARENA_FULL = (int(mujoco.mjtWarning.mjWARN_CONTACTFULL), int(mujoco.mjtWarning.mjWARN_CNSTRFULL))


def check_arena(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """A RuntimeError if MuJoCo ran out of arena for contacts or constraints since the
    data was made: it only warns, and drops what did not fit (the step is then wrong)."""
    if data.warning[_ARENA_FULL[0]].number or data.warning[_ARENA_FULL[1]].number:
        raise RuntimeError(
            f"MuJoCo's arena of {model.narena} bytes was too small for the contacts of a "
            f"physical step ({data.ncon} contacts, {data.nefc} constraint rows): "
            "crs_mujoco.sim.mjcf.arena_bytes undercounts them for this model"
        )


def _tile_size(child: mujoco.MjSpec, physical: bool, agent_contacts: bool) -> tuple[int, int, int]:
    """(bodies, dofs, most simultaneous contacts) of one tile: every agent against every
    static geom (walls, obstacles) and, with `agent_contacts`, every other agent, one
    contact a pair (sphere against box, cylinder or sphere)."""
    bodies = len(child.bodies) - 1  # less the world
    dofs = len(child.joints)
    if not physical:
        return bodies, dofs, 0
    agents = sum(1 for body in child.bodies if not body.name.startswith(STATIC_PREFIX)) - 1
    static = sum(
        1 for geom in child.geoms if geom.contype or geom.conaffinity
    ) - agents
    contacts = agents * static + (agents * (agents - 1) // 2 if agent_contacts else 0)
    return bodies, dofs, contacts


def _release_freed_memory() -> None:
    """Give the spec builder's freed heap back to the OS (glibc keeps ~600 MB otherwise)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing to do
        pass


def env_xml_header(child: mujoco.MjSpec) -> str:
    """An empty world carrying the env's global options (integrator, visual settings)."""
    integrator = {
        mujoco.mjtIntegrator.mjINT_EULER: "Euler",
        mujoco.mjtIntegrator.mjINT_RK4: "RK4",
        mujoco.mjtIntegrator.mjINT_IMPLICIT: "implicit",
        mujoco.mjtIntegrator.mjINT_IMPLICITFAST: "implicitfast",
    }[child.option.integrator]

    def vec(values) -> str:
        return " ".join(repr(float(v)) for v in values)

    light = child.visual.headlight
    return (
        f'<mujoco model="crs_pursuit_tiled"><option timestep="{child.option.timestep!r}" '
        f'integrator="{integrator}" gravity="{vec(child.option.gravity)}"/>'
        f'<visual><global offwidth="{child.visual.global_.offwidth}" '
        f'offheight="{child.visual.global_.offheight}"/>'
        f'<quality shadowsize="{child.visual.quality.shadowsize}"/>'
        f'<headlight ambient="{vec(light.ambient)}" diffuse="{vec(light.diffuse)}" '
        f'specular="{vec(light.specular)}" active="{int(light.active)}"/></visual></mujoco>'
    )
