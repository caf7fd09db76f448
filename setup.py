"""Package discovery for setuptools (the rest of the metadata is in pyproject.toml).

Every package under ``covcomm/`` and ``controllers/`` is found, so a new subpackage cannot be
left out of the wheel; the MJCF models live at the top level (``models/``) and install as
``covcomm.models``, which pyproject.toml's ``packages`` table cannot express beside a finder.
"""

from setuptools import find_packages, setup

setup(
    packages=[
        *find_packages(include=["covcomm", "covcomm.*", "controllers", "controllers.*"]),
        "covcomm.models",
    ],
    package_dir={"covcomm.models": "models"},
)
