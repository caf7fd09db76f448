"""The outputs of a run, one :class:`~covcomm.loop.Sink` each.

- :class:`TimeseriesSink` — ``timeseries.npz`` (the row layout; settling times of H);
- :class:`TraceSink` — ``trace.rrd`` (rerun); :class:`LiveTraceSink` — the same to a viewer;
- :class:`StatsSink` — the summary's statistics (coverage, communication, safety, speed,
  tracking, solver);
- :class:`TimingSink` — wall time per phase;
- :class:`ProgressSink` — the progress bar;
- :class:`SceneSink` — the world's model file (``scene.xml`` in MuJoCo).
"""

from covcomm.sinks.progress import ProgressSink
from covcomm.sinks.scene import SceneSink
from covcomm.sinks.stats import StatsSink
from covcomm.sinks.timeseries import DENSE_ROUTING_MAX, TimeseriesSink, settling_times
from covcomm.sinks.timing import TimingSink
from covcomm.sinks.trace import LiveTraceSink, TraceSink, density_image

__all__ = [
    "DENSE_ROUTING_MAX",
    "ProgressSink",
    "SceneSink",
    "StatsSink",
    "TimeseriesSink",
    "TimingSink",
    "LiveTraceSink",
    "TraceSink",
    "density_image",
    "settling_times",
]
