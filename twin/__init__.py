"""vtrack: digital twin of the TU Delft V-Track wheel-rail test rig.

``twin`` is the user's entry: rig configuration, the ``vtrack`` command line and the
orchestration of runs. The physics lives in ``solver_bridge``.
"""

__version__ = "0.1.0"
