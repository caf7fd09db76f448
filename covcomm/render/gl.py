"""Headless OpenGL for MuJoCo's renderer: a context, an offscreen buffer, RGB frames.

``mujoco.Renderer`` chooses its OpenGL backend once, when ``mujoco`` is first imported (from
``MUJOCO_GL``; GLFW, which needs a display, when it is unset). A renderer that must work in a
process that imported ``mujoco`` long before (a test session, a notebook) creates its context
itself, as ``mujoco.Renderer`` does inside: :class:`Offscreen` takes the backend from
``MUJOCO_GL`` at the time it is made, EGL by default (headless, no display; Mesa's software
rasteriser when there is no GPU), and draws with the same calls (``mjv_updateScene``,
``mjr_render``, ``mjr_readPixels``) plus ``mjr_overlay`` for a text label.

If the backend cannot be loaded or gives no context, :class:`GLBackendError` says in one line
which backend failed, why, and what to install.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

__all__ = ["BACKENDS", "GLBackendError", "Offscreen", "backend_name"]

#: Values of ``MUJOCO_GL`` understood here (module ``mujoco.<name>`` provides the context).
BACKENDS = ("egl", "osmesa", "glfw")

_INSTALL = {
    "egl": "install EGL and Mesa (Debian/Ubuntu: apt-get install libegl1 libopengl0 "
    "libgl1-mesa-dri), "
    "or set MUJOCO_GL=osmesa with libosmesa6 installed",
    "osmesa": "install OSMesa (Debian/Ubuntu: apt-get install libosmesa6), or unset MUJOCO_GL "
    "to use EGL",
    "glfw": "GLFW needs a display; unset MUJOCO_GL to render headless with EGL",
}


class GLBackendError(RuntimeError):
    """No OpenGL context could be made for offscreen rendering (one line, with the remedy)."""


def backend_name() -> str:
    """The backend :class:`Offscreen` will use: ``MUJOCO_GL`` if set, else ``"egl"``.

    Raises
    ------
    GLBackendError
        ``MUJOCO_GL`` names no backend of :data:`BACKENDS`.
    """
    name = os.environ.get("MUJOCO_GL", "").strip().lower() or "egl"
    if name not in BACKENDS:
        raise GLBackendError(
            f"MUJOCO_GL={name!r} is not an offscreen OpenGL backend; use one of "
            f"{', '.join(BACKENDS)} (default egl)"
        )
    return name


def _context(name: str, width: int, height: int) -> Any:
    context = None
    try:
        module = importlib.import_module(f"mujoco.{name}")
        # Freed by Offscreen.close, never by the garbage collector: MuJoCo's contexts free in
        # __del__, which fails noisily ("Exception ignored in ...") when __init__ did.
        owned = type(f"_Owned{module.GLContext.__name__}", (module.GLContext,), {})
        owned.__del__ = lambda self: None  # type: ignore[method-assign]
        context = owned(width, height)
        context.make_current()
    except Exception as e:  # ImportError, OSError, PyOpenGL's errors, RuntimeError
        if context is not None:
            context.free()
        reason = " ".join(str(e).split()) or type(e).__name__
        raise GLBackendError(
            f"no OpenGL context for offscreen rendering: MUJOCO_GL={name} failed "
            f"({type(e).__name__}: {reason[:200]}); {_INSTALL[name]}"
        ) from None
    return context


class Offscreen:
    """An OpenGL context and MuJoCo render context drawing ``model`` into RGB arrays.

    Parameters
    ----------
    model : mujoco.MjModel
        Its ``vis.global_.offwidth``/``offheight`` must be at least ``width``/``height``.
    width, height : int
        Pixels.
    max_geom : int
        Capacity of the ``MjvScene`` (model geoms plus overlays).

    Raises
    ------
    GLBackendError
        No context (see :func:`backend_name`).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int,
        height: int,
        *,
        max_geom: int,
        font_scale: int | None = None,
    ) -> None:
        self.backend = backend_name()
        self.width, self.height = int(width), int(height)
        self._model = model
        self._gl = _context(self.backend, self.width, self.height)
        if font_scale is None:
            font_scale = 150 if height >= 360 else 100
        self._mjr: mujoco.MjrContext | None = mujoco.MjrContext(model, int(font_scale))
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self.scene = mujoco.MjvScene(model, maxgeom=int(max_geom))
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_HAZE"):
            self.scene.flags[int(getattr(mujoco.mjtRndFlag, flag))] = 0
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._buffer = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def update(
        self, data: mujoco.MjData, camera: mujoco.MjvCamera, option: mujoco.MjvOption
    ) -> mujoco.MjvScene:
        """Fill :attr:`scene` from ``data`` (add overlays to it before :meth:`render`)."""
        mujoco.mjv_updateScene(
            self._model, data, option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene
        )
        return self.scene

    @property
    def context(self) -> mujoco.MjrContext:
        """The MuJoCo render context (its font metrics: ``charHeight``, ``charWidth``)."""
        if self._mjr is None:
            raise RuntimeError("the render context is closed")
        return self._mjr

    def render(
        self, label: str = "", *, draw: Callable[[mujoco.MjrContext], None] | None = None
    ) -> np.ndarray:
        """Draw :attr:`scene`, with ``label`` in the top-left corner and ``draw(context)``
        (2-D drawing in pixels: ``mjr_rectangle``, ``mjr_text``) over it; (H, W, 3) uint8,
        row 0 at the top (a view of an internal buffer: copy it to keep it)."""
        if self._mjr is None:
            raise RuntimeError("render after close")
        self._gl.make_current()
        mujoco.mjr_render(self._rect, self.scene, self._mjr)
        if draw is not None:
            draw(self._mjr)
        if label:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self._rect,
                label,
                "",
                self._mjr,
            )
        mujoco.mjr_readPixels(self._buffer, None, self._rect, self._mjr)
        return self._buffer[::-1]  # OpenGL's rows run bottom to top

    def close(self) -> None:
        """Free the render context and the OpenGL context."""
        if self._mjr is not None:
            self._gl.make_current()
            self._mjr.free()
            self._mjr = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> Offscreen:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
