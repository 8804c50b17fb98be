"""Our processes run OpenBLAS with one thread (services/__init__.py): its idle pool
thread spun in the world process of a 64-vessel run (docs/notes-host.md, stop 25)."""

import os
import subprocess
import sys

import pytest

_PROBE = ("import services, numpy, os; "
          "numpy.ones(200000) @ numpy.ones(200000); "  # a dot product large enough for threads
          "print(os.environ['OPENBLAS_NUM_THREADS'], len(os.listdir('/proc/self/task')))")


def _probe(env):
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=60,
                         check=True).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: OpenBLAS starts no pool thread either way")
def test_a_process_of_ours_runs_blas_on_one_thread_and_a_user_setting_is_kept():
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    assert _probe(env) == ("1", 1)  # no thread beside the main one
    value, threads = _probe({**env, "OPENBLAS_NUM_THREADS": "2"})
    assert value == "2" and threads == 2  # the pool's second thread
