"""rig — hardware-in-the-loop test-rig runtime (config, clock, loop, safety, logging, CLI).

Importing rig pins the BLAS/OpenMP thread pools to one thread (unless the
environment already says otherwise) before NumPy loads: the loop and the
emulators do many tiny matrix operations, and waking a sleeping thread pool
for each cost up to 4 ms per ``expm`` on these machines — far more than a 1-kHz
period. Child processes (emulators, log writer) inherit the setting.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
