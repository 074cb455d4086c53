"""Offscreen OpenGL for MuJoCo's renderer: choose and install a backend once per process.

GL backend (`select_gl_backend`): MuJoCo reads `MUJOCO_GL` when `mujoco` is imported and
picks GLFW when it is unset, which needs a display. `select_gl_backend` keeps a
`MUJOCO_GL` the user set; otherwise it tries EGL, then OSMesa, each in a short
subprocess (a failed EGL start would leave PyOpenGL bound to EGL in this process), and
installs the first that creates a context as the class `mujoco.Renderer` uses.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import subprocess
import sys
import warnings

import mujoco

GL_BACKENDS = ("egl", "osmesa")
"""Offscreen backends tried in order when MUJOCO_GL is not set."""
GL_PACKAGES = {
    "egl": "libegl1 libgl1 libgl1-mesa-dri (Mesa's EGL; llvmpipe renders without a GPU)",
    "osmesa": "libosmesa6",
}
"""Debian / Ubuntu packages each backend needs."""
_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"
_PROBE_TIMEOUT_S = 60
_selected: str | None = None


class GLFallbackWarning(RuntimeWarning):
    """EGL could not start; rendering falls back to the (slower) OSMesa software backend."""


def install_hint(backend: str) -> str:
    if backend in GL_PACKAGES:
        return f"on Debian / Ubuntu: sudo apt-get install {GL_PACKAGES[backend]}"
    return "set MUJOCO_GL=egl or MUJOCO_GL=osmesa for offscreen rendering"


def _probe(backend: str) -> str | None:
    """Try to create a `backend` GL context in a subprocess: None if it works, else why not."""
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=_PROBE_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return f"creating a context took over {_PROBE_TIMEOUT_S} s"
    if proc.returncode == 0:
        return None
    lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    return lines[-1] if lines else f"exit status {proc.returncode}"


_PYOPENGL_SERVES = {"linux": ("egl", "glx")}
"""PyOpenGL platforms that serve more than the backend they are named after: from
PyOpenGL 4, `LinuxPlatform` serves both EGL and GLX contexts (it asks each for the
current context at run time); before 4, EGL and GLX had platforms of their own."""


def _pyopengl_platform() -> str | None:
    """The platform PyOpenGL is already bound to in this process (lower case), if any."""
    platform = sys.modules.get("OpenGL.platform")
    bound = getattr(platform, "PLATFORM", None)
    if bound is None:
        return None
    name = type(bound).__name__.lower()
    return name.removesuffix("platform")


def _platform_serves(platform: str, backend: str) -> bool:
    """Whether a PyOpenGL platform (`_pyopengl_platform()`) can drive `backend`'s contexts."""
    return backend in _PYOPENGL_SERVES.get(platform, (platform,))


def _install(backend: str) -> None:
    """Make `backend`'s GLContext the class `mujoco.Renderer` creates (mujoco is imported)."""
    if backend in ("disable", "disabled", "off", "false", "0"):
        raise RuntimeError(
            f"MUJOCO_GL={backend!r} turns MuJoCo's rendering off; unset it or "
            "set MUJOCO_GL=egl (or osmesa) to render"
        )
    module_name = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}.get(backend)
    if module_name is None:  # glfw, glx, ...: MuJoCo chose it at import, from MUJOCO_GL
        return
    requested = os.environ.get("PYOPENGL_PLATFORM")
    if requested and requested.lower() != backend:
        raise RuntimeError(
            f"PYOPENGL_PLATFORM={requested!r} conflicts with the {backend} GL backend; "
            "unset PYOPENGL_PLATFORM"
        )
    bound = _pyopengl_platform()
    if bound is not None and not _platform_serves(bound, backend):
        raise RuntimeError(
            f"OpenGL is already loaded for {bound!r} in this process; start Python with "
            f"MUJOCO_GL={backend} to render with {backend}"
        )
    try:
        module = importlib.import_module(module_name)
        context_cls = module.GLContext
    except (ImportError, OSError, AttributeError) as err:
        raise RuntimeError(
            f"cannot load the {backend} GL backend ({err}); {install_hint(backend)}"
        ) from err
    from mujoco.rendering.classic import gl_context

    gl_context.GLContext = context_cls
    mujoco.GLContext = context_cls


LLVM_FIRST = ("triton",)
"""Modules that carry an LLVM of their own and crash the process (a segfault while
importing) when imported after Mesa's software renderer has loaded its LLVM: triton,
which torch imports the first time an optimizer is made (`torch._dynamo`). Imported
before it, both work."""


def _load_llvm_users_first() -> None:
    """Import each installed module of LLVM_FIRST before a Mesa context exists, so that a
    process may render a frame and then train (make a torch optimizer)."""
    for name in LLVM_FIRST:
        if name in sys.modules or importlib.util.find_spec(name) is None:
            continue
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 (a broken install: it would not load later either)
            pass


def select_gl_backend() -> str:
    """Choose the offscreen GL backend once per process and return its name.

    `MUJOCO_GL` set by the user wins. Otherwise EGL is tried, then OSMesa (each in a
    subprocess that creates a context), the first that works is installed and
    `MUJOCO_GL` is set to it; falling back to OSMesa warns (`GLFallbackWarning`) with
    the reason and the packages EGL needs. Raises RuntimeError, naming the packages,
    when none works.
    """
    global _selected
    if _selected is not None:
        return _selected
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested in ("", "egl", "osmesa"):  # Mesa's backends (llvmpipe) load its LLVM
        _load_llvm_users_first()
    if requested:
        _install(requested)
        _selected = requested
        return requested
    reasons: dict[str, str] = {}
    for backend in GL_BACKENDS:
        reason = _probe(backend)
        if reason is not None:
            reasons[backend] = reason
            continue
        _install(backend)
        os.environ["MUJOCO_GL"] = backend
        if reasons:
            failed = "; ".join(f"{b}: {r}" for b, r in reasons.items())
            warnings.warn(
                f"MuJoCo offscreen rendering: EGL is not available ({failed}); using "
                f"{backend} (software, slower). For EGL {install_hint('egl')}",
                GLFallbackWarning,
                stacklevel=2,
            )
        _selected = backend
        return backend
    tried = "\n".join(f"  {b}: {r}\n    fix: {install_hint(b)}" for b, r in reasons.items())
    raise RuntimeError(
        "no offscreen OpenGL backend works for MuJoCo (MUJOCO_GL is unset; tried "
        f"{', '.join(GL_BACKENDS)}):\n{tried}"
    )
