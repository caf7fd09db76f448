"""covcomm: a physics-backed testbed for distributed communication-aware coverage control.

The algorithm modules (``arena``, ``density``, ``channel``, ``geometry``, ``coverage``,
``routing``, ``motion``, ``agent``) are pure numpy/scipy and import neither MuJoCo nor rerun.
"""

__version__ = "0.1.0"
