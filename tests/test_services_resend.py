"""The world's resends to a live vessel that has not answered back off (a real router and
world service on 127.0.0.1; the test holds the vessels' liveliness tokens and never
answers): the phase's message goes again after RESEND_S, then after twice as long each
time. Puts no longer drop in a burst (services/zenoh_config.py), so a busy vessel needs
no copy a second."""

import queue
import time

import numpy as np

from schemas import keys
from schemas.messages import StimuliMsg, from_wire
from services.world_service import RESEND_MAX_S, RESEND_S
from zenoh_harness import Cluster, scenario_file

RUN = "rsd1"


def test_the_world_backs_off_its_resends_to_a_silent_live_vessel(tmp_path):
    assert RESEND_MAX_S >= 4 * RESEND_S  # the schedule below reaches its third doubling
    _, f = scenario_file(tmp_path, 2, 4)
    c = Cluster(tmp_path, run=RUN)
    try:
        c.router()
        s = c.session()
        arrivals: queue.Queue = queue.Queue()
        s.declare_subscriber(keys.stimuli(RUN, "v0"), lambda smp: arrivals.put(
            (time.monotonic(), from_wire(StimuliMsg, smp.payload.to_bytes()))))
        tokens = [s.liveliness().declare_token(keys.alive(RUN, v)) for v in ("v0", "v1")]  # noqa: F841 (kept alive)
        c.world(f, tmp_path / "run", "--deadline", "120")
        t0, first = arrivals.get(timeout=60)
        assert first.iteration == 0
        times = [t0]
        end = t0 + 1.5 * RESEND_S + 2 * RESEND_S + 4 * RESEND_S + 1.0  # past the third repeat, before a fourth
        while (left := end - time.monotonic()) > 0:
            try:
                t, msg = arrivals.get(timeout=left)
            except queue.Empty:
                break
            assert msg.iteration == 0 and msg.challenge == first.challenge  # the same message again
            times.append(t)
        gaps = np.diff(times)
        # 1, 2, 4 x RESEND_S apart (the world polls every 0.1 s; these shared cores add delay)
        assert len(gaps) == 3, f"copies {len(times)}, gaps {gaps.round(2).tolist()}"
        for gap, want in zip(gaps, (RESEND_S, 2 * RESEND_S, 4 * RESEND_S)):
            assert want - 0.2 <= gap <= want + 0.8, f"gaps {gaps.round(2).tolist()}"
    finally:
        c.close()
