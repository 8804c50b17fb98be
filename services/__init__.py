"""Services: the Zenoh processes that put messaging between the ``world`` and ``org_agent``
libraries, and the rooms around them.

At this level, the processes and what they share: ``router``, ``world_service``,
``agent_service``, ``worker`` (speculation alternates), ``launcher`` (``orgsearch run``
over Zenoh), ``zenoh_config`` (the one config helper), ``wire`` (messages back into
library objects), ``inbound`` (the cross-checks every inbound message passes). Rooms:
``cli/`` (argument parsing and subcommands), ``runs/`` (the local loop, the run folder,
plots, explain, report, progress), ``bench/`` (micro, system, planners, fuzz, soak),
``auth/`` (credentials, certificates, the access-control list).
"""

import os as _os

# One BLAS thread in every process of ours (the CLI, the world, the agents, the workers
# they fork, and what they spawn, which inherit the environment). Our processes already
# share the cores between them, and the fuzzy core keeps each matrix product small enough
# for one thread (org_agent.fuzzy.block_size); OpenBLAS's own pool woke only for the
# world's POS dot product over a large grid, and its idle thread then spun: 0.25 of a core
# in the world process of a 64-vessel run (docs/notes-host.md, stop 25). One thread also
# makes those sums independent of the host's core count. Set before numpy is imported
# (OpenBLAS reads it when it loads); a value the user set is kept.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
