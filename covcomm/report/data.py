"""A run directory as the figures read it: what it holds, what it lacks, and why.

:func:`load_run` reads ``timeseries.npz``, ``summary.json`` and ``scenario.toml``. A run that
was interrupted or failed may hold fewer rows, no rows, or no ``timeseries.npz`` at all; that
is not an error here: :meth:`RunData.lacks` says, per figure, what is missing and why (the
reason names the run directory and its status), and the figures draw what they can. Only data
that cannot be read at all — a directory that is not a run directory, a file that exists but
does not parse — raises :class:`RunDataError`.

Rows (see ``docs/``): every array of row k refers to the instant t_k (``positions``,
``body_positions``, ``headings``, speeds, ``coverage``, ``rates``, ``constraint``,
``multipliers``) or to the control interval [t_k, t_k + Δt) (:data:`INTERVAL_KEYS`).
"""

from __future__ import annotations

import json
import math
import tomllib
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from covcomm.scenario import Scenario, ScenarioError, from_dict

__all__ = [
    "CONSTANT_KEYS",
    "CONTACT_KINDS",
    "INTERVAL_KEYS",
    "RunData",
    "ROW_SHAPES",
    "RunDataError",
    "load_run",
]

#: Arrays of ``timeseries.npz`` that are not per-row.
CONSTANT_KEYS = frozenset(
    {"access_points", "phi_mass", "routing_final", "routing_final_src", "routing_final_dst"}
    | {"routing_final_T"}
)
#: Per-row arrays whose row k describes the control interval [t_k, t_k + Δt), not t_k.
INTERVAL_KEYS = frozenset(
    {"min_point_separation", "min_body_gap", "max_point_speed", "tracking_error"}
    | {"contact_events", "moving", "status"}
)
#: Columns of ``contact_events`` (and keys of ``summary.json`` ``safety.contacts``).
CONTACT_KINDS = ("robot_robot", "robot_wall", "robot_ap")
#: The shape of one row of each per-row array the figures read ("N": the robot count).
ROW_SHAPES: dict[str, tuple[str | int, ...]] = {
    "t": (),
    "coverage": (),
    "min_point_separation": (),
    "min_body_gap": (),
    "positions": ("N", 2),
    "targets": ("N", 2),
    "body_positions": ("N", 2),
    "contact_events": (3,),
    **{
        k: ("N",)
        for k in ("moving", "rates", "constraint", "multipliers", "status", "tracking_error")
        + ("outside_safe", "max_point_speed", "headings", "point_speed", "body_speed")
    },
}
_STATUSES = ("complete", "interrupted", "failed")


class RunDataError(ValueError):
    """A run directory whose data cannot be read at all (one line, naming the path)."""


@dataclass(frozen=True, eq=False)
class RunData:
    """One run directory, loaded.

    Attributes
    ----------
    path : Path
        The run directory.
    name : str
        Scenario name (``scenario.toml`` ``name``, else ``summary.json`` ``scenario``, else
        the directory name).
    world : str
        ``summary.json`` ``world`` (``""`` when unknown); used in labels only.
    series : dict of str → ndarray
        The arrays of ``timeseries.npz`` (empty when there is none).
    scenario : Scenario or None
        ``scenario.toml`` as a :class:`~covcomm.scenario.Scenario`; None when absent or when
        it does not load (``scenario_problem`` says why).
    summary : dict
        Parsed ``summary.json`` (empty if absent).
    status : str or None
        ``"complete"``, ``"interrupted"`` or ``"failed"`` (``summary.json`` ``status``, else
        read from the older ``incomplete`` flag); None when there is no summary.
    error : str or None
        ``summary.json`` ``error``: the line a failed run ended with.
    series_problem : str or None
        Why ``series`` is empty (no ``timeseries.npz``), else None.
    scenario_problem : str or None
        Why ``scenario`` is None, else None.
    """

    path: Path
    name: str
    world: str
    series: dict[str, np.ndarray]
    scenario: Scenario | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    status: str | None = None
    error: str | None = None
    series_problem: str | None = None
    scenario_problem: str | None = None

    # ------------------------------------------------------------------ identity
    @property
    def label(self) -> str:
        """``name (world)``, for titles and legends."""
        return f"{self.name} ({self.world})" if self.world else self.name

    @property
    def status_note(self) -> str:
        """``""`` for a complete run, else what a title must say (``interrupted at t = 3.2 s``)."""
        if self.status in (None, "complete"):
            return ""
        end = self.end_time_s
        at = "" if end is None else f" at t = {end:.3g} s"
        if self.status == "failed":
            return f"failed{at}: {self.error}" if self.error else f"failed{at}"
        return f"{self.status}{at}"

    def title(self, what: str) -> str:
        """``label: what``, with the status note on a second line when the run is not complete."""
        note = self.status_note
        return f"{self.label}: {what}" + (f"\n[run {note}]" if note else "")

    def _why(self) -> str:
        status = f"run {self.status_note}" if self.status_note else ""
        return f" ({status})" if status else ""

    # ------------------------------------------------------------------ sizes
    @property
    def rows(self) -> int:
        """S, the logged rows (0 without ``timeseries.npz``)."""
        t = self.series.get("t")
        return 0 if t is None else int(t.shape[0])

    @property
    def n_robots(self) -> int:
        """N (from ``positions``, else the scenario, else 0)."""
        p = self.series.get("positions")
        if p is not None and p.ndim == 3:
            return int(p.shape[1])
        return 0 if self.scenario is None else self.scenario.robots.count

    @property
    def end_time_s(self) -> float | None:
        """End of the last logged control interval, s (``summary.json`` ``sim_time_s`` else
        t_{S-1} + Δt); None when unknown."""
        v = self.summary.get("sim_time_s")
        if isinstance(v, int | float) and math.isfinite(v):
            return float(v)
        if self.rows and self.dt_s is not None:
            return float(self.series["t"][-1]) + self.dt_s
        return None

    @property
    def dt_s(self) -> float | None:
        """Δt, the control period, s (scenario, else the spacing of ``t``)."""
        if self.scenario is not None:
            return float(self.scenario.motion.control_period_s)
        t = self.series.get("t")
        if t is not None and t.shape[0] > 1:
            return float(np.median(np.diff(t)))
        return None

    # ------------------------------------------------------------------ parameters
    def _summary_float(self, section: str, key: str) -> float | None:
        v = self.summary.get(section, {})
        v = v.get(key) if isinstance(v, dict) else None
        return float(v) if isinstance(v, int | float) and math.isfinite(v) else None

    @property
    def alpha_mps(self) -> float | None:
        """α, the speed bound, m/s."""
        if self.scenario is not None:
            return float(self.scenario.motion.speed_mps)
        return self._summary_float("speed", "alpha_mps")

    @property
    def two_rho_m(self) -> float | None:
        """2ρ, the guaranteed separation of controlled points, m."""
        if self.scenario is not None:
            return 2.0 * float(self.scenario.motion.safety_margin_m)
        return self._summary_float("safety", "two_rho_m")

    @property
    def routing_margin(self) -> float:
        """The routing margin (c_i is routed to stay ≥ margin; 0 when unknown)."""
        return 0.0 if self.scenario is None else float(self.scenario.routing.margin)

    @property
    def phi_mass(self) -> float | None:
        """∫_A φ (``phi_mass``, else ``summary.json`` ``coverage.phi_mass``)."""
        v = self.series.get("phi_mass")
        if v is not None and v.size == 1:
            return float(v)
        return self._summary_float("coverage", "phi_mass")

    @property
    def violation_bound(self) -> tuple[float, float] | None:
        """``(bound, transient_s)`` of the verdict's "violation bounded": after ``transient_s``
        every c_i ≥ −bound, bound = ``verdict.violation_fraction`` × ∫φ / N (the summary's
        ``verdict.violation_bounded.limit`` when there is no scenario); None when unknown."""
        n, mass = self.n_robots, self.phi_mass
        if self.scenario is not None and mass is not None and n > 0:
            v = self.scenario.verdict
            return float(v.violation_fraction) * mass / n, float(v.transient_s)
        entry = self.summary.get("verdict", {})
        entry = entry.get("violation_bounded") if isinstance(entry, dict) else None
        limit = entry.get("limit") if isinstance(entry, dict) else None
        transient = self._summary_float("communication", "transient_s")
        if isinstance(limit, int | float) and math.isfinite(limit) and transient is not None:
            return float(limit), transient
        return None

    @property
    def kinematic(self) -> bool:
        """The run's world is the kinematic one (discs, no physics steps)."""
        return self.world == "kinematic"

    @property
    def first_feasible_s(self) -> float | None:
        """``summary.json`` ``communication.first_feasible_s``: first t with every c_i ≥ 0."""
        return self._summary_float("communication", "first_feasible_s")

    def contact_totals(self) -> dict[str, int] | None:
        """``summary.json`` ``safety.contacts`` per kind, None when absent."""
        c = self.summary.get("safety", {})
        c = c.get("contacts") if isinstance(c, dict) else None
        if not isinstance(c, dict):
            return None
        return {k: int(c.get(k, 0)) for k in CONTACT_KINDS}

    def stationary_fraction(self) -> np.ndarray | None:
        """(N,) fraction of the run each robot was stationary, or None.

        ``summary.json``'s ``stationary_fraction`` (counted on every control step) when it
        has N entries, else 1 − mean(moving) over the logged rows.
        """
        value = self.summary.get("stationary_fraction")
        if isinstance(value, list) and value and len(value) == (self.n_robots or len(value)):
            return np.asarray(value, dtype=float)
        if self.lacks("moving") is None:
            return 1.0 - np.asarray(self.series["moving"], dtype=float).mean(axis=0)
        return None

    # ------------------------------------------------------------------ availability
    def lacks(self, *keys: str, min_rows: int = 1) -> str | None:
        """Why the arrays ``keys`` (with at least ``min_rows`` rows) cannot be used, or None.

        The reason is one line naming the run directory, what is missing and the run's status.
        """
        where = f"{self.path}"
        if self.series_problem is not None:
            return f"run directory {where} {self.series_problem}{self._why()}"
        missing = [k for k in keys if k not in self.series]
        if missing:
            return f"{where}: timeseries.npz has no {', '.join(missing)}{self._why()}"
        per_row = [k for k in keys if k not in CONSTANT_KEYS]
        if per_row and self.rows < min_rows:
            rows = f"{self.rows} row" + ("" if self.rows == 1 else "s")
            need = "at least 2 rows to draw over time" if min_rows > 1 else "no rows to draw"
            return f"{where}: timeseries.npz has {rows} ({need}){self._why()}"
        s, n = self.rows, self.n_robots
        for k in per_row:
            a = self.series[k]
            row = ROW_SHAPES.get(k)
            want = (s, *(n if d == "N" else d for d in row)) if row is not None else None
            if a.ndim == 0 or a.shape[0] != s or (want is not None and a.shape != want):
                expected = str(want) if want is not None else f"({s}, ...)"
                return f"{where}: timeseries.npz {k} has shape {a.shape}, expected {expected}"
        return None


# ---------------------------------------------------------------------- loading
def _read_npz(path: Path) -> dict[str, np.ndarray]:
    if not zipfile.is_zipfile(path):
        size = path.stat().st_size
        what = "an empty file" if size == 0 else f"not a complete zip archive: {size} bytes"
        raise RunDataError(f"{path} is unreadable ({what})")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as e:
        text = " ".join(str(e).split()) or type(e).__name__
        raise RunDataError(f"{path} is unreadable ({type(e).__name__}: {text})") from None
    bad = [k for k, v in arrays.items() if not isinstance(v, np.ndarray)]
    if bad:  # numpy hands back the raw bytes of a member that is not an .npy array
        raise RunDataError(f"{path} is unreadable (members {bad} are not arrays)")
    return arrays


def _read_summary(path: Path) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RunDataError(f"{path} is unreadable ({type(e).__name__}: {e})") from None
    if not isinstance(value, dict):
        raise RunDataError(f"{path} holds a JSON {type(value).__name__}, not an object")
    for key, kinds in _SUMMARY_TYPES.items():
        *parents, name = key.split(".")
        section: Any = value
        for part in parents:
            section = section.get(part) if isinstance(section, dict) else None
        items = section if name == "*" and isinstance(section, dict) else None
        if name == "*":
            pairs = list((items or {}).items())
        else:
            pairs = [(name, section.get(name))] if isinstance(section, dict) else []
        for k, v in pairs:
            numbers = kinds == _NUMBER
            if v is None or (isinstance(v, kinds) and not (numbers and isinstance(v, bool))):
                continue
            where = ".".join([*parents, k])
            want = "a number" if numbers else _JSON_NAMES[kinds[0]]
            raise RunDataError(f"{path}: {where} = {json.dumps(v)[:40]} must be {want}")
    fraction = value.get("stationary_fraction") or []
    if any(isinstance(f, bool) or not isinstance(f, int | float) for f in fraction):
        raise RunDataError(f"{path}: stationary_fraction must be an array of numbers")
    return value


_JSON_NAMES = {dict: "an object", list: "an array", str: "a string"}
_NUMBER = (int, float)
#: The types of the ``summary.json`` keys the figures read (a key may be absent or null;
#: ``*``: every key of the table).
_SUMMARY_TYPES: dict[str, tuple[type, ...]] = {
    **{
        k: (dict,)
        for k in (
            "coverage",
            "communication",
            "safety",
            "speed",
            "tracking",
            "solver",
            "verdict",
            "timing_ms_per_step",
        )
    },
    **{k: (str,) for k in ("scenario", "world", "status", "error")},
    **{k: (list,) for k in ("stationary_fraction", "errors", "missing", "figures_omitted")},
    **{k: _NUMBER for k in ("steps", "sim_time_s", "wall_time_s")},
    "safety.contacts": (dict,),
    "safety.contacts.*": _NUMBER,
    "safety.contact_onsets": (dict,),
}


def _read_scenario(path: Path) -> tuple[dict[str, Any], Scenario | None, str | None]:
    try:
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise RunDataError(f"{path} is unreadable ({type(e).__name__}: {e})") from None
    try:
        return raw, from_dict(raw), None
    except (ScenarioError, ValueError, TypeError) as e:
        return raw, None, f"{path} does not load as a scenario ({' '.join(str(e).split())})"


def _status(summary: dict[str, Any]) -> str | None:
    status = summary.get("status")
    if status in _STATUSES:
        return str(status)
    incomplete = summary.get("incomplete")
    if isinstance(incomplete, bool):
        return "interrupted" if incomplete else "complete"
    return None


def load_run(run_dir: str | Path, *, summary: Mapping[str, Any] | None = None) -> RunData:
    """Load a run directory, complete or not.

    ``summary`` stands in for ``summary.json`` (which a run writes last, after its figures):
    the run driver passes the summary it is about to write.

    Raises
    ------
    RunDataError
        ``run_dir`` is not a directory, holds none of ``timeseries.npz``, ``summary.json``
        and ``scenario.toml``, or one of them exists but cannot be parsed (a truncated
        ``timeseries.npz``, invalid JSON or TOML). The message names the file.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise RunDataError(f"run directory {path} is not a directory")
    npz_path, json_path, toml_path = (
        path / "timeseries.npz",
        path / "summary.json",
        path / "scenario.toml",
    )
    if not (npz_path.is_file() or json_path.is_file() or toml_path.is_file() or summary):
        raise RunDataError(
            f"{path} is not a run directory (no timeseries.npz, summary.json or scenario.toml)"
        )
    if summary is not None:
        summary = dict(summary)
    else:
        summary = _read_summary(json_path) if json_path.is_file() else {}
    raw: dict[str, Any] = {}
    scenario: Scenario | None = None
    scenario_problem: str | None = f"{path} has no scenario.toml"
    if toml_path.is_file():
        raw, scenario, scenario_problem = _read_scenario(toml_path)
    series: dict[str, np.ndarray] = {}
    series_problem: str | None = None
    if npz_path.is_file():
        series = _read_npz(npz_path)
        if "t" not in series:
            series_problem = "has a timeseries.npz without t"
        elif series["t"].ndim != 1:
            series_problem = f"has a timeseries.npz whose t has shape {series['t'].shape}, not (S,)"
    elif (path / ".timeseries.partial").is_dir():
        series_problem = "has no timeseries.npz (only an unfinalised .timeseries.partial/)"
    else:
        series_problem = "has no timeseries.npz"
    if series_problem is not None:
        series = {}
    name = str(raw.get("name") or summary.get("scenario") or path.name)
    world = summary.get("world")
    error = summary.get("error")
    return RunData(
        path=path,
        name=name,
        world=str(world) if isinstance(world, str) else "",
        series=series,
        scenario=scenario,
        summary=summary,
        status=_status(summary),
        error=" ".join(str(error).split()) if error else None,
        series_problem=series_problem,
        scenario_problem=scenario_problem,
    )
