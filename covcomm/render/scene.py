"""The MuJoCo scene a run is replayed in, and the overlays drawn on it each frame.

The model is the run's MuJoCo world (:class:`covcomm.sim.mujoco_world.MujocoWorld` built from
the scenario: the arena's walls, the AP masts, N robots) with, for rendering only:

- a floor patch over the arena's bounding box whose texture is the density φ (colormap
  ``YlOrBr`` at 90 % over white, as in the figures: the smallest φ in the arena at the lightest,
  the largest at the darkest; outside the polygon the slate floor colour);
- an orthographic camera looking straight down, x to the right and y up as in the figures,
  framing the arena and its walls with a small margin;
- lights that add up to 1 on an upward face, so the density's colours come out as they are;
- the robots scaled to the scenario's ``robot.body_radius_m`` when it is not the chassis radius
  of ``diffdrive.xml`` (kinematic runs may use other robots).

Each frame the free joints are placed from the replayed poses (no physics step) and user geoms
are added to the ``MjvScene``: the Voronoi cells of the recorded points (dark lines,
:func:`covcomm.geometry.voronoi`), the channel's links with R_ij > 0 (green, width ∝ R_ij,
:func:`covcomm.channel.links`; the routing T_ij of each step is not recorded, so the links show
what the channel offers, not what was used), the safe cells F_i (blue: each Voronoi edge moved
inward by ρ, eq. 19–21, where the controller keeps its point), and a disc on each controlled
point (white when the robot took a motion step at that instant, magenta when it stood still).
Bands of ``bands_px`` pixels above and below the arena leave room for text
(:mod:`covcomm.render.frame`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from covcomm.arena import Arena
from covcomm.channel import Channel, links
from covcomm.geometry import Tessellation, safe_cells, voronoi
from covcomm.halfspaces import halfspace_vertices
from covcomm.scenario import Scenario
from covcomm.sim.mujoco_world import MujocoWorld

__all__ = [
    "CELL_RGBA",
    "LINK_RGBA",
    "MOVING_RGBA",
    "SAFE_RGBA",
    "STILL_RGBA",
    "ReplayScene",
    "density_texture",
    "safe_polygons",
]

_FLOOR_RGB = (0.36, 0.40, 0.44)  # the slate of arena.xml's floor checker
_CELL_RGBA = (0.12, 0.12, 0.12, 0.9)
_LINK_RGB = (0.17, 0.63, 0.17)  # tab:green, the figures' link colour
MOVING_RGBA = (1.0, 1.0, 1.0, 1.0)
STILL_RGBA = (1.0, 0.0, 1.0, 1.0)  # magenta: no other part of the scene has it
#: The ρ-shrunk safe cells F_i: blue, which neither the density (YlOrBr) nor the links have.
SAFE_RGBA = (0.1, 0.35, 0.95, 1.0)
CELL_RGBA = _CELL_RGBA
LINK_RGBA = (*_LINK_RGB, 0.9)
_MARGIN = 0.04  # of the arena's larger side, around the walls
# Widths in pixels of the output (converted to metres with the view's scale).
_CELL_PX = 0.75  # half-width of a cell edge
_LINK_PX = 1.5  # half-width of a link with R = 1
_POINT_PX = 3.0  # disc radius
_SAFE_PX = 0.6  # half-width of a safe cell's edge
_Z_CELL, _Z_SAFE, _Z_LINK = 0.0015, 0.002, 0.0025  # m above the floor: under the robots
_Z_DENSITY = 0.0005


def density_texture(scenario: Scenario, width_px: int, height_px: int) -> np.ndarray:
    """φ over the arena's bounding box as an RGB image, (height_px, width_px, 3) uint8.

    Row 0 is the top (largest y), as MuJoCo maps a 2-D texture onto a plane seen from above.
    Texel centres are sampled; texels outside the arena polygon get the floor colour.
    """
    from matplotlib import colormaps

    xmin, ymin, xmax, ymax = scenario.arena().bounds
    xs = xmin + (np.arange(width_px) + 0.5) * (xmax - xmin) / width_px
    ys = ymax - (np.arange(height_px) + 0.5) * (ymax - ymin) / height_px
    q = np.stack(np.meshgrid(xs, ys), axis=-1)  # (H, W, 2), row 0 at y max
    phi = scenario.density()(q)
    inside = scenario.arena().contains(q.reshape(-1, 2)).reshape(phi.shape)
    lo, hi = (float(phi[inside].min()), float(phi[inside].max())) if inside.any() else (0, 1)
    level = np.clip((phi - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros_like(phi)
    # As the figures draw it: YlOrBr from the smallest to the largest φ in the arena, at
    # 90 % opacity over white.
    rgb = 0.9 * colormaps["YlOrBr"](level)[..., :3] + 0.1
    rgb[~inside] = _FLOOR_RGB
    return np.round(rgb * 255).astype(np.uint8)


def _scale_robots(spec: mujoco.MjSpec, scale: float) -> None:
    """Scale every robot body, geom and site about its parent frame (rendering only)."""
    for body in spec.bodies:
        if body.name.startswith("robot"):
            body.pos = np.asarray(body.pos) * scale
    for item in list(spec.geoms) + list(spec.sites):
        if item.name.startswith("robot"):
            item.pos = np.asarray(item.pos) * scale
            item.size = np.asarray(item.size) * scale


class ReplayScene:
    """The replay model of a scenario, posed frame by frame, with the overlays.

    Parameters
    ----------
    scenario : Scenario
    width, height : int
        Output size in pixels (also the offscreen buffer's size).

    Attributes
    ----------
    model, data : the render model and its state (kinematics only, never stepped)
    camera : mujoco.MjvCamera
        The fixed top camera.
    option : mujoco.MjvOption
        Sites hidden (the controlled points are drawn as overlays).
    metres_per_pixel : float
    """

    def __init__(
        self, scenario: Scenario, *, width: int, height: int, bands_px: tuple[int, int] = (0, 0)
    ) -> None:
        self._scenario = scenario
        self._rho_m = float(scenario.motion.safety_margin_m)
        self.bands_px = (int(bands_px[0]), int(bands_px[1]))
        self._arena = scenario.arena()
        self._aps = scenario.access_points()
        self._channel: Channel = scenario.channel()
        n = scenario.robots.count
        world = MujocoWorld(
            n,
            arena_vertices=self._arena.vertices,
            access_points=self._aps,
            access_point_radius_m=scenario.access_points.radius_m,
            timestep_s=scenario.physics.timestep_s,
            control_period_s=scenario.motion.control_period_s,
            lookahead_m=scenario.robot.lookahead_m,
        )
        spec = world.spec
        scale = scenario.robot.body_radius_m / world.body_radius_m
        if abs(scale - 1.0) > 1e-12:
            _scale_robots(spec, scale)
        self._rest_z = float(spec.body("robot0/chassis").pos[2])
        spec.visual.global_.offwidth = int(width)
        spec.visual.global_.offheight = int(height)
        # No multisampling: 4x costs 2.2x the frame time in Mesa's software rasteriser
        # (72 vs 32 ms at 640x640, 14 robots) for edges that H.264 softens anyway.
        spec.visual.quality.offsamples = 0
        # Coarser primitives: a robot seen from above is a disc of a few pixels; 12 slices and
        # 4 stacks (MuJoCo's defaults 28 and 16) cut a frame's rasterisation by about a third.
        spec.visual.quality.numslices = 12
        spec.visual.quality.numstacks = 4
        spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
        spec.visual.headlight.diffuse = [0.3, 0.3, 0.3]
        for light in spec.lights:
            light.diffuse = [0.3, 0.3, 0.3]
            light.specular = [0.0, 0.0, 0.0]
        self._add_density(spec, width, height)
        self.metres_per_pixel, view = self._add_camera(spec, width, height)
        self._view, self._size = view, (int(width), int(height))
        # The infinite floor plane is drawn as a grid out to the far clip plane, which costs
        # more than the rest of the scene in a software rasteriser: a finite patch under the
        # view instead, with one grid cell per 0.5 m (enough for a light from straight above).
        floor = spec.geom("floor")
        floor.pos = [view[0], view[1], 0.0]
        floor.size = [0.5 * view[2] + 0.1, 0.5 * view[3] + 0.1, 0.5]
        self.model = model = spec.compile()
        self.data = mujoco.MjData(model)
        self._roots = np.array([model.joint(f"robot{i}/root").qposadr[0] for i in range(n)])
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = model.camera("covcomm_top").id
        self.option = mujoco.MjvOption()
        self.option.sitegroup[:] = 0

    def _add_density(self, spec: mujoco.MjSpec, width: int, height: int) -> None:
        xmin, ymin, xmax, ymax = self._arena.bounds
        side = min(1024, 2 * max(width, height))  # texels along the larger side
        aspect = (xmax - xmin) / (ymax - ymin)
        tw = max(2, round(side * min(1.0, aspect)))
        th = max(2, round(side * min(1.0, 1.0 / aspect)))
        texture = spec.add_texture(
            name="covcomm_density", type=mujoco.mjtTexture.mjTEXTURE_2D, width=tw, height=th
        )
        texture.nchannel = 3
        texture.data = density_texture(self._scenario, tw, th).tobytes()
        material = spec.add_material(
            name="covcomm_density", texuniform=False, texrepeat=[1, 1], specular=0.0
        )
        material.reflectance = 0.0
        material.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "covcomm_density"
        spec.worldbody.add_geom(
            name="covcomm_density",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.5 * (xmax - xmin), 0.5 * (ymax - ymin), 0.5],
            pos=[0.5 * (xmin + xmax), 0.5 * (ymin + ymax), _Z_DENSITY],
            material="covcomm_density",
            contype=0,
            conaffinity=0,
            group=2,
        )

    def _add_camera(
        self, spec: mujoco.MjSpec, width: int, height: int
    ) -> tuple[float, tuple[float, float, float, float]]:
        """An orthographic camera straight down; returns metres per pixel and the view
        (centre x, centre y, width, height), m."""
        walls = [g for g in spec.geoms if g.name.startswith("wall")]
        pad = max(2.0 * float(g.size[1]) for g in walls) if walls else 0.0
        xmin, ymin, xmax, ymax = self._arena.bounds
        margin = pad + _MARGIN * max(xmax - xmin, ymax - ymin)
        w_m, h_m = xmax - xmin + 2 * margin, ymax - ymin + 2 * margin
        top, bottom = self.bands_px
        free = max(height - top - bottom, 1) / height  # the part of the height for the arena
        view_h = max(h_m / free, w_m * height / width)  # the view's vertical extent, m
        # bands of text above and below: the arena's centre moves down by (top − bottom) / 2
        cy = 0.5 * (ymin + ymax) + 0.5 * (top - bottom) * view_h / height
        spec.worldbody.add_camera(
            name="covcomm_top",
            pos=[0.5 * (xmin + xmax), cy, 3.0 + max(w_m, h_m)],
            quat=[1.0, 0.0, 0.0, 0.0],  # looks down -z, image x = world x, image y = world y
            proj=mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC,
            fovy=view_h,  # orthographic: the vertical extent in metres
        )
        view_w = view_h * width / height
        return view_h / height, (0.5 * (xmin + xmax), cy, view_w, view_h)

    def to_pixel(self, points: np.ndarray) -> np.ndarray:
        """Image coordinates (column, row) of world points (..., 2) m, row 0 at the top.

        Pixel (c, r) covers columns [c, c + 1) and rows [r, r + 1): a point's centre pixel is
        the floor of its coordinates.
        """
        p = np.asarray(points, dtype=float)
        cx, cy, _, _ = self._view
        w, h = self._size
        mpp = self.metres_per_pixel
        col = 0.5 * w + (p[..., 0] - cx) / mpp
        row = 0.5 * h - (p[..., 1] - cy) / mpp
        return np.stack([col, row], axis=-1)

    def pose(self, centres: np.ndarray, headings: np.ndarray) -> None:
        """Place the chassis: centres (N, 2) m on the floor, headings (N,) rad."""
        qpos, roots = self.data.qpos, self._roots
        qpos[roots] = centres[:, 0]
        qpos[roots + 1] = centres[:, 1]
        qpos[roots + 2] = self._rest_z
        half = 0.5 * np.asarray(headings, dtype=float)
        qpos[roots + 3] = np.cos(half)
        qpos[roots + 4] = 0.0
        qpos[roots + 5] = 0.0
        qpos[roots + 6] = np.sin(half)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def overlay(
        self, scene: mujoco.MjvScene, positions: np.ndarray, moving: np.ndarray | None
    ) -> int:
        """Add the cells, safe cells, links and point discs for ``positions`` (N, 2) m to
        ``scene``.

        Returns
        -------
        int
            Overlay geoms that did not fit in the scene (0 normally).
        """
        mpp = self.metres_per_pixel
        add = _Adder(scene)
        try:
            tess = voronoi(positions, self._arena)
        except (ValueError, RuntimeError):  # points outside the arena or coincident
            tess = None
        if tess is not None:
            shared = tess.edge_other > tess.edge_cell  # each shared edge once; walls are drawn
            for a, b in zip(tess.edge_start[shared], tess.edge_end[shared], strict=True):
                add.segment(a, b, _Z_CELL, _CELL_PX * mpp, _CELL_RGBA)
            for polygon in safe_polygons(tess, self._arena, self._rho_m):
                for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
                    add.segment(a, b, _Z_SAFE, _SAFE_PX * mpp, SAFE_RGBA)
        lk = links(positions, self._aps, self._channel)
        nodes = np.concatenate([positions, self._aps.reshape(-1, 2)], axis=0)
        once = (lk.dst >= lk.n_robots) | (lk.src < lk.dst)
        for i, j, r in zip(lk.src[once], lk.dst[once], lk.reliability[once], strict=True):
            add.segment(nodes[i], nodes[j], _Z_LINK, _LINK_PX * mpp * r, LINK_RGBA)
        top = self._rest_z + 0.03  # above the chassis
        for i, p in enumerate(positions):
            still = moving is not None and not moving[i]
            add.disc(p, top, _POINT_PX * mpp, STILL_RGBA if still else MOVING_RGBA)
        return add.dropped


def safe_polygons(tess: Tessellation, arena: Arena, rho_m: float) -> list[np.ndarray]:
    """The safe cells F_i (each Voronoi edge moved inward by ρ, eq. 19–21) as polygons,
    (V_i, 2) m each; a robot whose F_i is empty gets none."""
    cells = safe_cells(tess, arena, rho_m)
    vertices, counts = halfspace_vertices(cells.normal, cells.offset, cells.cell_start)
    starts = np.concatenate([[0], np.cumsum(counts)])
    return [vertices[a:b] for a, b in zip(starts[:-1], starts[1:], strict=True) if b - a >= 3]


class _Adder:
    """Appends user geoms to an ``MjvScene`` while there is room."""

    def __init__(self, scene: mujoco.MjvScene) -> None:
        self.scene = scene
        self.dropped = 0
        self._eye = np.eye(3).ravel()

    def _next(self) -> mujoco.MjvGeom | None:
        if self.scene.ngeom >= self.scene.maxgeom:
            self.dropped += 1
            return None
        return self.scene.geoms[self.scene.ngeom]

    def segment(
        self, a: np.ndarray, b: np.ndarray, z: float, half_width: float, rgba: tuple[float, ...]
    ) -> None:
        """A flat strip from ``a`` to ``b`` (2-D, m) at height ``z``: a thin box, rotated."""
        dx, dy = float(b[0] - a[0]), float(b[1] - a[1])
        length = float(np.hypot(dx, dy))
        if half_width <= 0 or length == 0:
            return
        g = self._next()
        if g is None:
            return
        c, s = dx / length, dy / length
        mujoco.mjv_initGeom(
            g,
            mujoco.mjtGeom.mjGEOM_BOX,
            np.array([0.5 * length, half_width, 2e-4]),
            np.array([0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), z]),
            np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]),
            np.asarray(rgba, dtype=np.float32),
        )
        self.scene.ngeom += 1

    def disc(self, p: np.ndarray, z: float, radius: float, rgba: tuple[float, ...]) -> None:
        g = self._next()
        if g is None:
            return
        mujoco.mjv_initGeom(
            g,
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            np.array([radius, radius, 0.001]),
            np.array([p[0], p[1], z]),
            self._eye,
            np.asarray(rgba, dtype=np.float32),
        )
        self.scene.ngeom += 1
