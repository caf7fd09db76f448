"""MJCF models of the testbed, installed as ``covcomm.models`` (see ``README.md`` here)."""

from pathlib import Path

__all__ = ["MODEL_DIR"]

#: Folder holding ``arena.xml``, ``diffdrive.xml``, ``access_point.xml`` and ``scene.xml``.
MODEL_DIR = Path(__file__).resolve().parent
