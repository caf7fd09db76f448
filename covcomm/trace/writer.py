"""The trace writer: checks its inputs, opens the ``.rrd`` file, logs the static scene, buffers
every ``stride``-th step and sends the rows every ``flush_every`` logged steps and on close,
then checks the file's footer.
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from covcomm.sim.registry import world_kind
from covcomm.trace.chunks import ChunkSender
from covcomm.trace.rows import RowBuffers, checked_edges, checked_halfspaces
from covcomm.trace.scene import blueprint, log_static

__all__ = ["FLUSH_TIMEOUT_S", "LIVE_FLUSH_TIMEOUT_S", "OPEN_TIMEOUT_S", "TraceWriter", "live_url"]

#: Longest wait for rerun's writer to put buffered rows on disk, s.
FLUSH_TIMEOUT_S = 60.0
#: Longest wait for rerun to open the file and write its header and blueprint, s.
OPEN_TIMEOUT_S = 20.0
#: Longest wait, when a live stream closes, for its last rows to reach the viewer, s.
LIVE_FLUSH_TIMEOUT_S = 10.0
#: The URL schemes of a rerun gRPC server (``rerun --serve-web``, ``--serve-grpc``, a viewer).
_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def live_url(target: str) -> str | None:
    """Where a live trace goes: ``"spawn"`` (None: spawn a local viewer), a port (``9876`` →
    ``rerun+http://127.0.0.1:9876/proxy``, as ``rerun --connect`` reads it) or a URL
    ``rerun[+http|+https]://HOST:PORT/proxy``.

    Raises
    ------
    ValueError
        Anything else (one line naming the value).

    Examples
    --------
    >>> live_url("9877")
    'rerun+http://127.0.0.1:9877/proxy'
    >>> live_url("spawn") is None
    True
    """
    text = str(target).strip()
    if text == "spawn":
        return None
    if text.isdigit() and 0 < int(text) < 65536:
        return f"rerun+http://127.0.0.1:{int(text)}/proxy"
    if text.startswith(_SCHEMES) and text.rstrip("/").endswith("/proxy"):
        return text
    raise ValueError(
        f"--live {target!r} must be a rerun gRPC URL (rerun+http://HOST:PORT/proxy, e.g. from "
        "`rerun --serve-web`), a port, or nothing (spawn a viewer)"
    )


def _checked_scene(
    arena_vertices: np.ndarray | Sequence[Sequence[float]],
    density_image: np.ndarray,
    extent: Sequence[float],
    access_points: np.ndarray | Sequence[Sequence[float]],
) -> tuple[np.ndarray, np.ndarray, tuple[float, ...], np.ndarray]:
    """The arena (M, 2), density image (H, W), extent and access points (K, 2) as arrays,
    checked (``ValueError`` naming the argument and what it got)."""
    arena = np.asarray(arena_vertices, dtype=float)
    if arena.ndim != 2 or arena.shape[1] != 2 or arena.shape[0] < 3:
        raise ValueError(f"arena_vertices must be (M>=3, 2), got {arena.shape}")
    img = np.asarray(density_image, dtype=float)
    if img.ndim != 2 or min(img.shape) < 1:
        raise ValueError(f"density_image must be (H, W), got {img.shape}")
    ext = tuple(float(v) for v in extent)
    if len(ext) != 4 or not (ext[2] > ext[0] and ext[3] > ext[1]):
        raise ValueError(f"extent must be (xmin, ymin, xmax, ymax) with max > min, got {extent}")
    aps = np.asarray(access_points, dtype=float).reshape(-1, 2)
    return arena, img, ext, aps


def _checked_counts(n_robots: int, stride: int, flush_every: int, world: str) -> None:
    """N, stride and flush_every at least 1 and ``world`` registered, else ``ValueError``."""
    if int(n_robots) < 1:
        raise ValueError(f"n_robots must be >= 1, got {n_robots}")
    if int(stride) < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if int(flush_every) < 1:
        raise ValueError(f"flush_every must be >= 1, got {flush_every}")
    world_kind(world)  # a registered world, else ValueError naming them


def _checked_links(
    link_src: np.ndarray, link_dst: np.ndarray, link_weight: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Copies of the link ends (L,) int and weights (L,), checked to be equally long."""
    src = np.array(link_src, dtype=np.int64)
    dst = np.array(link_dst, dtype=np.int64)
    w = np.array(link_weight, dtype=float)
    if not src.shape == dst.shape == w.shape or src.ndim != 1:
        raise ValueError(
            f"link_src, link_dst and link_weight must be (L,), got shapes {src.shape}, "
            f"{dst.shape} and {w.shape}"
        )
    return src, dst, w


class TraceWriter:
    """Write a covcomm run to a rerun ``.rrd`` file, one logged row per ``stride`` steps.

    No viewer is spawned and no port is opened: the recording goes straight to ``path``.
    Use as a context manager, or call :meth:`close`.

    Parameters
    ----------
    path : str or Path
        Output ``.rrd`` file (parent directories are created).
    arena_vertices : (M, 2) m
        Convex arena polygon, counter-clockwise.
    density_image : (H, W)
        φ sampled on a regular grid over ``extent``; row 0 at ``ymin`` (matplotlib's
        ``origin="lower"``), column 0 at ``xmin``. Colour-mapped with viridis.
    extent : (xmin, ymin, xmax, ymax) m
        Area covered by ``density_image``.
    access_points : (K, 2) m
    ap_keepout_m : float
        Radius around each AP that controlled points keep out of, m.
    two_rho_m : float
        2ρ, the guaranteed minimum separation of controlled points, m.
    alpha_mps : float
        Speed bound α, m/s.
    phi_mass : float
        ∫_A φ, the upper bound of H.
    n_robots : int
        N.
    stride : int
        Log every ``stride``-th call of :meth:`log_step` (the first call is always logged).
    world : str
        A registered world (:func:`covcomm.sim.world_names`), recorded as a recording
        property; worlds with rigid bodies usually pass headings and contacts.
    flush_every : int
        Logged steps buffered before they are sent to the file.
    chassis_radius_m : float
        Radius of the drawn chassis outline, m (e-puck: 0.035).
    link_radius_m : float
        Drawn radius of a link with T_ij R_ij = 1, m.
    recording_name : str, optional
        Shown in the viewer; default: the file stem.
    live : str, optional
        Stream to a rerun viewer instead of writing ``path`` (pass ``path=None``): a gRPC URL
        (``rerun+http://HOST:PORT/proxy``: a viewer, ``rerun --serve-web`` or
        ``rerun --serve-grpc``), or ``"spawn"`` to start a local viewer (:func:`live_url`).
        The same entities and the same blueprint as the file. Nothing in a live stream
        fails the run: :meth:`close` raises ``OSError`` if the last rows did not reach the
        viewer within :data:`LIVE_FLUSH_TIMEOUT_S`.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> with tempfile.TemporaryDirectory() as d, TraceWriter(
    ...     f"{d}/t.rrd", arena_vertices=[[0, 0], [1, 0], [1, 1], [0, 1]],
    ...     density_image=np.ones((4, 4)), extent=(0, 0, 1, 1), access_points=[[0.5, 0.5]],
    ...     ap_keepout_m=0.1, two_rho_m=0.16, alpha_mps=0.1, phi_mass=1.0, n_robots=1,
    ... ) as tw:
    ...     logged = tw.log_step(0, 0.0, positions=[[0.2, 0.2]], targets=[[0.2, 0.2]],
    ...                 cells=[np.array([[0, 0], [1, 0], [1, 1], [0, 1]])], safe_cells=[],
    ...                 link_src=[0], link_dst=[1], link_weight=[1.0], coverage=0.5,
    ...                 constraint=[0.0], multipliers=[0.0], rates=[0.5], moving=[True])
    ...     tw.logged_steps
    1
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None,
        *,
        arena_vertices: np.ndarray | Sequence[Sequence[float]],
        density_image: np.ndarray,
        extent: Sequence[float],
        access_points: np.ndarray | Sequence[Sequence[float]],
        ap_keepout_m: float,
        two_rho_m: float,
        alpha_mps: float,
        phi_mass: float,
        n_robots: int,
        stride: int = 1,
        world: str = "kinematic",
        flush_every: int = 250,
        chassis_radius_m: float = 0.035,
        link_radius_m: float = 0.012,
        recording_name: str | None = None,
        live: str | None = None,
    ) -> None:
        arena, img, ext, aps = _checked_scene(arena_vertices, density_image, extent, access_points)
        _checked_counts(n_robots, stride, flush_every, world)
        if (path is None) == (live is None):
            raise ValueError("TraceWriter writes a file (path) or streams live (live), not both")
        self.live = live
        self.url = None if live is None else live_url(live)
        self.path = Path(path) if path is not None else Path("live")
        self.n_robots = n = int(n_robots)
        self.n_aps = aps.shape[0]
        self.stride = int(stride)
        self.flush_every = int(flush_every)
        self.world = world
        self.alpha_mps = float(alpha_mps)
        self.two_rho_m = float(two_rho_m)
        self.phi_mass = float(phi_mass)
        self.ap_keepout_m = float(ap_keepout_m)
        self.chassis_radius_m = float(chassis_radius_m)
        self.link_radius_m = float(link_radius_m)
        self._calls = 0
        self._logged = 0
        self._closed = False
        self._prev_positions: np.ndarray | None = None
        self._prev_t = 0.0
        self._rows = RowBuffers(
            self.flush_every,
            n_robots=n,
            n_aps=self.n_aps,
            phi_mass=self.phi_mass,
            alpha_mps=self.alpha_mps,
        )

        if live is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rec = rr.RecordingStream("covcomm", send_properties=True)
        self._sender = ChunkSender(
            self._rec,
            n_robots=n,
            aps=aps,
            two_rho_m=self.two_rho_m,
            chassis_radius_m=self.chassis_radius_m,
            link_radius_m=self.link_radius_m,
        )
        if live is None:
            self._open_file(blueprint(arena))
        elif self.url is None:
            self._rec.spawn(default_blueprint=blueprint(arena), hide_welcome_screen=True)
        else:
            self._rec.connect_grpc(self.url, default_blueprint=blueprint(arena))
        self._rec.send_recording_name(recording_name or self.path.stem)
        self._rec.send_property("covcomm", rr.AnyValues(world=world, n_robots=n, stride=stride))
        log_static(
            self._rec,
            arena=arena,
            density_image=img,
            extent=ext,
            access_points=aps,
            ap_keepout_m=self.ap_keepout_m,
            n_robots=n,
            world=world,
        )

    def _open_file(self, blueprint: rrb.Blueprint) -> None:
        """``RecordingStream.save`` on a helper thread: rerun's native call never returns when
        its first write fails (a full disk), and would hold the process beyond Ctrl-C."""
        done, failed = threading.Event(), []

        def save() -> None:
            try:
                self._rec.save(self.path, default_blueprint=blueprint)
            except BaseException as e:  # noqa: BLE001 - handed to the caller
                failed.append(e)
            finally:
                done.set()

        threading.Thread(target=save, name="covcomm-trace-open", daemon=True).start()
        if not done.wait(OPEN_TIMEOUT_S):
            # The stuck native call would also block rerun's exit handler: the process could
            # never end. Every trace of this process is closed explicitly, so drop that handler.
            rr.unregister_shutdown()
            raise OSError(f"{self.path.name}: rerun could not start writing it (disk full?)")
        if failed:
            raise failed[0]

    # ------------------------------------------------------------------ static scene

    # ------------------------------------------------------------------ per step
    # ------------------------------------------------------------------ per step
    @property
    def logged_steps(self) -> int:
        """Rows logged so far (buffered or sent)."""
        return self._logged

    def log_step(
        self,
        step: int,
        t: float,
        *,
        positions: np.ndarray,
        targets: np.ndarray,
        cells: Sequence[np.ndarray] | None = None,
        voronoi_edges: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        safe_cells: Sequence[np.ndarray] | None = None,
        safe_halfspaces: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        link_src: np.ndarray,
        link_dst: np.ndarray,
        link_weight: np.ndarray,
        coverage: float,
        constraint: np.ndarray,
        multipliers: np.ndarray,
        rates: np.ndarray,
        moving: np.ndarray,
        point_speed: np.ndarray | None = None,
        headings: np.ndarray | None = None,
        body_positions: np.ndarray | None = None,
        contacts: Sequence[tuple[str, int, str, np.ndarray, float]] | None = None,
        failed: np.ndarray | None = None,
        dead_aps: np.ndarray | None = None,
        lost_src: np.ndarray | None = None,
        lost_dst: np.ndarray | None = None,
        lost_weight: np.ndarray | None = None,
        queues: np.ndarray | None = None,
    ) -> bool:
        """Record control step ``step`` at simulated time ``t`` (s), if it falls on the stride.

        Parameters
        ----------
        step : int
            Control-step index (the ``step`` timeline).
        t : float
            Simulated time, s (the ``sim_time`` timeline).
        positions, targets : (N, 2) m
            Controlled points x_i(t_k) and their targets x_i + δ_i.
        cells : list of (V_i, 2) m
            Voronoi cells V_i (open polygons; closed here), one per robot.
        voronoi_edges : (generators (N, 2) m, edge_start (E, 2) m, cell_start (N + 1,))
            Instead of ``cells``: the cells as a :class:`covcomm.geometry.Tessellation` holds
            them (``positions``, ``edge_start``, ``cell_start``; the edges of cell i are rows
            ``cell_start[i]:cell_start[i + 1]``, in any order). Each cell's edge starts are
            sorted counter-clockwise about its generator when the buffered rows are sent, all
            rows at once (the order ``Tessellation.polygons`` gives). One of ``cells`` and
            ``voronoi_edges`` is required.
        safe_cells : list of (F_i, 2) m, optional
            Safe cells F_i (eq. 20) as polygons; empty arrays allowed.
        safe_halfspaces : (normal (E, 2), offset (E,) m, cell_start (N + 1,)), optional
            Instead of ``safe_cells``: the halfspaces ``normal · q <= offset`` of every F_i
            (rows of cell i are ``cell_start[i]:cell_start[i + 1]``, as in
            :class:`covcomm.geometry.SafeCells`). They are turned into polygons
            (:func:`covcomm.halfspaces.halfspace_polygons`) when the buffered rows are sent, all
            rows at once, which costs a fraction of a per-step polygon computation. Neither
            given: no safe cells in this row.
        link_src, link_dst : (L,) int
            Node indices: 0..N−1 robots, N..N+K−1 access points.
        link_weight : (L,)
            T_ij R_ij; links with weight ≤ 0 are not drawn.
        coverage : float
            H (eq. 4).
        constraint, multipliers, rates : (N,)
            c_i (eq. 8), λ_i, r_i (eq. 5).
        moving : (N,) bool
            Robot moved this step (c_i ≥ 0 and a QP step was taken).
        point_speed : (N,) m/s, optional
            Speed of the controlled points; default ‖x_k − x_{k−1}‖ / (t_k − t_{k−1}) from the
            previous call (0 at the first).
        headings : (N,) rad, optional
            Chassis headings; with them ``robots/chassis`` is drawn.
        body_positions : (N, 2) m, optional
            Chassis centres (default: ``positions``).
        contacts : list of (kind, robot i, other, position (2,), penetration m), optional
            kind is ``robot_robot``, ``robot_wall`` or ``robot_ap``.
        failed : (N,) int, optional
            Message-passing runs: 0 working, 1 stopped, 2 silent (``faults/robots``); with it
            ``dead_aps`` and the lost messages are drawn.
        dead_aps : (K,) bool, optional
            Access points in an outage (``faults/aps``).
        lost_src, lost_dst, lost_weight : (P,), optional
            Node pairs (robots 0..N−1, APs N..) whose messages were lost this step and the
            fraction lost (``comms/lost``).
        queues : (N,) packets, optional
            Data packets queued per robot (``plots/queues``, with the team's backlog).

        Returns
        -------
        bool
            True if this call was logged.
        """
        if self._closed:
            raise RuntimeError(f"TraceWriter({self.path}) is closed")
        x = np.asarray(positions, dtype=float)
        voronoi_edges, safe_halfspaces = self._checked_cells(
            x, cells, voronoi_edges, safe_cells, safe_halfspaces
        )
        links = _checked_links(link_src, link_dst, link_weight)
        call = self._calls
        self._calls += 1
        speed = point_speed if point_speed is not None else self._finite_speed(x, t)
        if call % self.stride:
            return False

        rows = self._rows
        rows.add_series(
            step,
            t,
            positions=x,
            targets=targets,
            moving=moving,
            coverage=coverage,
            constraint=constraint,
            multipliers=multipliers,
            rates=rates,
            speed=speed,
            headings=headings,
            body_positions=body_positions,
        )
        rows.add_shapes(
            cells=cells,
            voronoi_edges=voronoi_edges,
            safe_cells=safe_cells,
            safe_halfspaces=safe_halfspaces,
            links=links,
            contacts=contacts,
        )
        rows.add_comms(
            failed=failed,
            dead_aps=dead_aps,
            lost_src=lost_src,
            lost_dst=lost_dst,
            lost_weight=lost_weight,
            queues=queues,
        )
        self._logged += 1
        if rows.commit():
            self._sender.send(rows)
        return True

    def _checked_cells(
        self,
        x: np.ndarray,
        cells: Sequence[np.ndarray] | None,
        voronoi_edges: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        safe_cells: Sequence[np.ndarray] | None,
        safe_halfspaces: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    ) -> tuple[
        tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    ]:
        """Check the positions ``x`` (N, 2) and that one form of each cell kind is given;
        return checked copies of ``voronoi_edges`` and ``safe_halfspaces`` (or None)."""
        n = self.n_robots
        if x.shape != (n, 2):
            raise ValueError(f"positions must be ({n}, 2), got {x.shape}")
        if (cells is None) == (voronoi_edges is None):
            raise ValueError("give cells or voronoi_edges (one of them)")
        if cells is not None and len(cells) != n:
            raise ValueError(f"cells must hold {n} polygons, got {len(cells)}")
        if safe_cells is not None and safe_halfspaces is not None:
            raise ValueError("give safe_cells or safe_halfspaces, not both")
        if voronoi_edges is not None:
            voronoi_edges = checked_edges(voronoi_edges, n)
        if safe_halfspaces is not None:
            safe_halfspaces = checked_halfspaces(safe_halfspaces, n)
        return voronoi_edges, safe_halfspaces

    def _finite_speed(self, x: np.ndarray, t: float) -> np.ndarray | None:
        """‖x − x_prev‖ / (t − t_prev) per robot, m/s, from the previous call (None at the first
        or when time did not advance); remembers ``x`` and ``t`` for the next call."""
        speed = None
        prev, dt = self._prev_positions, t - self._prev_t
        if prev is not None and dt > 0:
            d = x - prev
            speed = np.sqrt(np.einsum("ij,ij->i", d, d)) / dt
        self._prev_positions = x.copy()
        self._prev_t = float(t)
        return speed

    # ------------------------------------------------------------------ output
    def flush(self) -> None:
        """Send buffered rows and wait until they are written to the file.

        Raises
        ------
        OSError
            The writer failed or did not finish within :data:`FLUSH_TIMEOUT_S`.
        """
        if self._closed:
            return
        self._sender.send(self._rows)
        timeout = FLUSH_TIMEOUT_S if self.live is None else LIVE_FLUSH_TIMEOUT_S
        try:
            self._rec.flush(timeout_sec=timeout)
        except RuntimeError as e:  # rerun's writer thread died (a failed write) or timed out
            where = self.path.name if self.live is None else f"live view {self.url or 'spawned'}"
            raise OSError(f"{where}: {' '.join(str(e).split())}") from None

    def close(self) -> None:
        """Flush and finalise the file (footer with the chunk manifest). Idempotent.

        Raises
        ------
        OSError
            The file is incomplete: a write failed (a full disk, a file-size limit).
        """
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            self._rec.disconnect()
        if self.live is None:
            self._check_complete()

    def _check_complete(self) -> None:
        """A finalised file ends with its footer; rerun warns when it is missing."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                rr.chunk.RrdReader(self.path)
            except (OSError, ValueError) as e:
                raise OSError(f"{self.path.name}: incomplete: {e}") from None
        if any("footer" in str(w.message) for w in caught):
            raise OSError(f"{self.path.name}: incomplete, a write failed (disk full?)")

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
