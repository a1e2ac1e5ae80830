"""Offscreen rendering of a MuJoCo model: RGB (uint8), depth (metres along the camera axis) and
geom segmentation from any named camera, with one GL context and scene reused across frames.

Speed on the CPU (EGL on Mesa llvmpipe) comes from the model's visual settings, which
``RenderConfig`` applies to the model before the GL context is made. Measured with
``ela bench render --ablate`` on the arm + 5 objects scene at 128x128 RGB, in frames per CPU second:
fast ~800-1000; with shadows back (the 4096 shadow map) ~22, 4x multisampling back 0.5x, MuJoCo's
28 slices / 16 stacks per primitive back 0.4x, 4 quads per box side back 0.86x, reflections ~1x.
MuJoCo's default quality gives ~14, so the fast settings are ~55-75x faster at 128x128 and ~30x at
224x224. llvmpipe rasterizes in the calling thread (``LP_NUM_THREADS=0``): at these sizes a
rasterizer thread costs more hand-off than it saves, and a Ray actor keeps to its one core.
``quality="default"`` keeps MuJoCo's own settings, for comparison.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import threading
import weakref

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("LP_NUM_THREADS", "0")  # llvmpipe rasterizes in the calling thread (read at load)

from dataclasses import dataclass  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402


def _gl_context_class():
    """The GL context class of MUJOCO_GL (EGL when unset), chosen now: ``import mujoco`` picks one
    when it is imported, which may have been before MUJOCO_GL was set."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.gl_context import GLContext
    return GLContext


_SHARED = threading.local()  # per thread: (backend, width, height) -> the GL context its renderers share
_LIVE: weakref.WeakSet[Renderer] = weakref.WeakSet()  # renderers not closed yet (close_all at exit)
_close_all_registered = False


def _shared_gl_context(width: int, height: int):
    """The calling thread's GL context for ``width`` x ``height`` renderers, made on first use and kept
    for the process: llvmpipe spends ~0.15 s on the first MjrContext of every new GL context (about
    half of what building and rendering one sim scene costs), and later ones take ~5 ms."""
    global _close_all_registered
    contexts = _SHARED.__dict__.setdefault("contexts", {})
    key = (os.environ.get("MUJOCO_GL", "egl").lower(), width, height)  # OSMesa's buffer has a size
    if key not in contexts:
        contexts[key] = _gl_context_class()(width, height)
        if not _close_all_registered:
            # after the first context, so after mujoco.egl's own eglTerminate hook: atexit runs hooks
            # last-in first-out, so the renderers are freed while the EGL display still exists
            atexit.register(close_all)
            _close_all_registered = True
    return contexts[key]


def close_all() -> None:
    """Close every renderer still open (registered with atexit). Without it, a renderer that lives to
    interpreter teardown (held by a long-lived object, e.g. a Ray actor) is freed after the modules'
    globals are cleared, with the GL library half gone ("Exception ignored in Renderer.__del__")."""
    for renderer in list(_LIVE):
        try:
            renderer.close()
        except Exception:  # e.g. its context is current in a thread still running: drop it unfreed
            renderer._con = renderer._gl = None
            _LIVE.discard(renderer)


_ALONE_GROUP = 5  # geom group that only the geoms rendered alone are put in, for a moment


@dataclass
class RenderConfig:
    """Visual settings of the offscreen renderer; the defaults are the fast ones."""

    quality: str = "fast"  # "fast" (the settings below) | "default" (MuJoCo's own, for comparison)
    shadows: bool = False  # shadow maps (shadowsize 4096 in MuJoCo's default)
    offsamples: int = 0  # multisample anti-aliasing samples (4 in MuJoCo's default)
    reflections: bool = False  # planar reflections of reflective materials
    skybox: bool = False  # draw the skybox texture if the model has one
    max_lights: int = 2  # lights left on, the rest are switched off (-1 = all)
    numslices: int = 12  # slices of spheres, cylinders and capsules (28 in MuJoCo's default)
    numstacks: int = 8  # stacks of spheres and capsules (16 in MuJoCo's default)
    numquads: int = 1  # quads per side of boxes and planes (4 in MuJoCo's default)
    max_geom: int = 2000  # capacity of the abstract scene (geoms per frame)


class Renderer:
    """Renders one model at ``width`` x ``height`` pixels; create it in the thread that renders.

    Applies ``config`` to the model's visual options (shadows, lights, ...), so every renderer of the
    same model shares them.
    """

    def __init__(
        self, model: mujoco.MjModel, width: int = 128, height: int = 128, config: RenderConfig | None = None
    ):
        self.model, self.width, self.height = model, int(width), int(height)
        self.config = config or RenderConfig()
        if self.config.quality not in ("fast", "default"):
            raise ValueError(f"RenderConfig.quality={self.config.quality!r}; expected 'fast' or 'default'")
        self._apply_visual_settings()
        self._gl = _shared_gl_context(self.width, self.height)
        self._gl.make_current()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        _LIVE.add(self)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scn = mujoco.MjvScene(model, maxgeom=self.config.max_geom)
        self.option = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        self._depth = np.empty((self.height, self.width), np.float32)
        if self.config.quality == "fast":
            self._scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.config.shadows
            self._scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = self.config.reflections
            self._scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = self.config.skybox

    def _apply_visual_settings(self) -> None:
        vis = self.model.vis
        vis.global_.offwidth = max(self.width, 1) if self.config.quality == "fast" else max(640, self.width)
        vis.global_.offheight = (
            max(self.height, 1) if self.config.quality == "fast" else max(480, self.height)
        )
        if self.config.quality == "default":
            return
        vis.quality.shadowsize = 4096 if self.config.shadows else 0
        vis.quality.offsamples = self.config.offsamples
        vis.quality.numslices, vis.quality.numstacks = self.config.numslices, self.config.numstacks
        vis.quality.numquads = self.config.numquads
        if self.config.max_lights >= 0:
            self.model.light_active[self.config.max_lights :] = 0
        if not self.config.shadows:
            self.model.light_castshadow[:] = 0

    def _make_current(self) -> None:
        """This renderer's context and its own offscreen buffer (other renderers share the context)."""
        self._gl.make_current()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)

    def camera_id(self, camera: str | int) -> int:
        """The id of a named (or numbered) camera; an unknown name lists the known ones."""
        if isinstance(camera, str):
            cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cam_id < 0:
                known = [self.model.camera(i).name for i in range(self.model.ncam)]
                raise KeyError(f"unknown camera {camera!r}; the model has cameras {known}")
            return cam_id
        if not 0 <= camera < self.model.ncam:
            raise KeyError(f"camera id {camera} out of range [0, {self.model.ncam})")
        return int(camera)

    def _update(self, data: mujoco.MjData, camera: str | int) -> None:
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self.camera_id(camera)
        mujoco.mjv_updateScene(
            self.model, data, self.option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scn
        )

    def render(
        self, data: mujoco.MjData, camera: str | int = "front", depth: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(rgb [H, W, 3] uint8, depth [H, W] float32 metres or None) of ``data`` from ``camera``.

        Depth is the distance along the camera's viewing axis (z-depth, what the pinhole model and
        ``depth_to_points`` use), read from the same frame as the colours. Row 0 is the top row.
        """
        self._make_current()
        self._update(data, camera)
        mujoco.mjr_render(self._rect, self._scn, self._con)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, self._con)
        rgb = np.flipud(self._rgb).copy()
        return rgb, (self._metric_depth(np.flipud(self._depth)) if depth else None)

    def _metric_depth(self, buf: np.ndarray) -> np.ndarray:
        """Undo the reversed-Z perspective projection (mjDEPTH_ZEROFAR: 1 at near, 0 at far)."""
        extent = self.model.stat.extent
        near = np.float32(self.model.vis.map.znear * extent)
        far = np.float32(self.model.vis.map.zfar * extent)
        # window depth d = near (far - z) / (z (far - near))  =>  z = far near / (d (far - near) + near);
        # float32 keeps ~1e-7 relative error here (reversed Z is well conditioned)
        out = np.multiply(buf, far - near, dtype=np.float32)
        out += near
        np.divide(far * near, out, out=out)
        return out

    def segmentation(
        self, data: mujoco.MjData, camera: str | int = "front", only_geoms: list[int] | None = None
    ) -> np.ndarray:
        """Geom id per pixel [H, W] int32 (-1 where no geom is drawn) from ``camera``; with
        ``only_geoms`` the other geoms are left out (an object rendered alone)."""
        self._make_current()
        if only_geoms is None:
            self._update(data, camera)
        else:
            groups, shown = self.model.geom_group.copy(), self.option.geomgroup.copy()
            try:
                self.model.geom_group[:] = 0
                self.model.geom_group[list(only_geoms)] = _ALONE_GROUP
                self.option.geomgroup[:] = 0
                self.option.geomgroup[_ALONE_GROUP] = 1
                self._update(data, camera)
            finally:
                self.model.geom_group[:], self.option.geomgroup[:] = groups, shown
        flags = self._scn.flags
        saved = (flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR])
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(self._rect, self._scn, self._con)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = saved
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        img = np.flipud(self._rgb).astype(np.int32)
        segid = img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16)  # 0 = background, else segid + 1
        lut = np.full(self._scn.ngeom + 1, -1, np.int32)
        for i in range(self._scn.ngeom):
            g = self._scn.geoms[i]
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid
        return lut[np.clip(segid, 0, self._scn.ngeom)]

    def close(self) -> None:
        """Free the GL resources; the renderer cannot render afterwards."""
        if getattr(self, "_con", None) is not None:
            with self._gl.as_current():  # free this context's objects, not whichever is current now
                self._con.free()
            self._con = None
            _LIVE.discard(self)
        self._gl = None  # the shared context stays for the thread's next renderer

    def __del__(self) -> None:
        if getattr(self, "_con", None) is not None:  # at exit, close_all has closed it already
            with contextlib.suppress(Exception):  # collected in a thread that cannot make its context current
                self.close()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
