"""Offscreen RGB frames of one MuJoCo camera, with the model's own visual settings.

Used by :mod:`torchrl_r2.envs.metaworld`. Why not ``mujoco.Renderer``: it fixes its
OpenGL backend when mujoco is first imported, and torchrl already imports mujoco
(``torchrl.envs`` probes ``mujoco.mjx``), so a ``MUJOCO_GL`` set afterwards (as our
env modules do) would be ignored and a headless machine would try GLFW. gymnasium's
``OffScreenViewer``, which the R2-Dreamer reference renders Meta-World with, also
reads back a depth buffer on every frame that the reference throws away.
:class:`FrameRenderer` reads ``MUJOCO_GL`` when it is built, reads back RGB only, and
otherwise uses the same scene, camera and context settings as gymnasium's viewer.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["FrameRenderer"]


def _gl_context(size: int):
    """An OpenGL context from the backend that ``MUJOCO_GL`` names now (default ``"egl"``)."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise ValueError(f"MUJOCO_GL must be 'egl', 'osmesa' or 'glfw' to render; got {backend!r}.")
    return GLContext(size, size)


class FrameRenderer:
    """Renders square RGB frames of a fixed camera into a reused buffer.

    Each :meth:`render` makes this renderer's GL context current and leaves it so
    (several envs may render in one thread). An ``MjrContext`` freed meanwhile under
    the wrong context deletes this one's GL objects and the frames come out wrong:
    gymnasium's viewer leaves its ``MjrContext`` to the garbage collector, so code that
    also renders with gymnasium in the same process must free that one under
    gymnasium's own context (as ``benchmarks/bench_env.py`` does).

    Args:
        model (mujoco.MjModel): the model; its visual settings are read once, here.
        size (int): frame height and width in pixels (at most the model's offscreen
            buffer, 640x480 by default).
        camera_id (int): the fixed camera to render.
        shadow_size (int, optional): shadow-map size for this renderer; ``None``
            keeps ``model.vis.quality.shadowsize``. The model is left unchanged.
            Defaults to ``None``.
        reflections (bool, optional): MuJoCo's planar-reflection pass. Defaults to ``True``.

    Examples:
        >>> import mujoco
        >>> model = mujoco.MjModel.from_xml_string(
        ...     "<mujoco><worldbody><light pos='0 0 2'/><geom type='sphere' size='0.1'/>"
        ...     "<camera name='top' pos='0 0 1'/></worldbody></mujoco>"
        ... )
        >>> data = mujoco.MjData(model)
        >>> mujoco.mj_forward(model, data)
        >>> renderer = FrameRenderer(model, 16, camera_id=0)
        >>> frame = renderer.render(data)
        >>> print(frame.shape, frame.dtype, frame.max() > 0)
        (16, 16, 3) uint8 True
        >>> renderer.close()
    """

    def __init__(self, model, size: int, camera_id: int, *, shadow_size: int | None = None, reflections: bool = True):
        import mujoco

        self._mujoco, self._model = mujoco, model
        self._gl = _gl_context(size)
        self._gl.make_current()
        # The context reads the shadow-map size from the model once, here.
        model_shadow_size = model.vis.quality.shadowsize
        if shadow_size is not None:
            model.vis.quality.shadowsize = shadow_size
        try:
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        finally:
            model.vis.quality.shadowsize = model_shadow_size
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=1000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = reflections
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id
        self._rect = mujoco.MjrRect(0, 0, size, size)
        self._rgb = np.empty((size, size, 3), dtype=np.uint8)

    def render(self, data) -> np.ndarray:
        """Renders ``data``'s state.

        Args:
            data (mujoco.MjData): the simulation state.

        Returns:
            np.ndarray: uint8 ``(size, size, 3)`` as OpenGL reads it, bottom row first
            (``frame[::-1]`` is upright). A view of a buffer the next render overwrites.
        """
        mujoco = self._mujoco
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self._model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._context)
        return self._rgb

    def close(self) -> None:
        """Frees the GL objects (under this renderer's own context) and the context."""
        self._gl.make_current()
        self._context.free()
        self._gl.free()
