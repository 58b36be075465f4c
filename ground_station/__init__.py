"""ground_station: the MAVLink ground station of muav.

Closed loop over MAVLink (``loop.py``: ingest -> estimate -> plan -> command,
sans-I/O; ``runner.py``: the socket adapter), the per-sysid aircraft registry
(``team.py``), the tick clocks (``clock.py``), tlog replay (``replay.py``), the
mirror and the ``muav gcs | replay`` commands (``cli.py``).
"""

import os

# One BLAS thread unless the user says otherwise. The matrices here are small
# (4 x 4, or 2N x 2N for the EKF update) and on a 2-core machine shared with the
# fleet, OpenBLAS's thread pool makes a 128 x 128 inverse ~10x slower. Effective
# only if numpy is not loaded yet, as under ``muav gcs``, ``demo`` and ``replay``;
# the demo's fleet process inherits it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
