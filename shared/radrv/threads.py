"""One BLAS thread per radrv process, unless the environment says otherwise.

radrv runs one service per process, each on its own core (and the verifier's statistics in a
child on another). The vectorised closed forms (``radrv.param.vectorised``) do small matrix
products; a BLAS thread pool would put its spinning threads on the cores the other processes use
(measured: ``radrv replay --check`` of a 74 s session twice as slow with them, on two cores).
"""

from __future__ import annotations

import os

VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Ask BLAS for one thread; effective only before numpy is first imported."""
    for name in VARIABLES:
        os.environ.setdefault(name, "1")
