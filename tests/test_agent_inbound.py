"""The agent's handlers in-process (services.agent_service.AgentService.handle over a
session that records puts): the messages that killed agents before are rejected with a
reason, the ORG untouched, and a good message is still answered."""

import numpy as np
import pytest

from schemas import keys
from schemas.codec import decode, encode
from schemas.messages import RulesMsg, ScenarioReply, SharedRule, SnapshotReply, StimuliMsg, to_wire


class _Session:
    def __init__(self, replies=()):
        self.puts, self.replies, self.options = [], list(replies), {}

    def put(self, key, data, **options):
        self.puts.append((key, data))
        self.options[key] = options

    def get(self, *a, **kw):
        return self.replies


class _Reply:
    def __init__(self, data):
        class _P:
            def __init__(s, d):
                s.payload = type("B", (), {"to_bytes": lambda self_: d})()
        self.ok = _P(data)


def _agent(scenario, session, **kw):
    from services.agent_service import AgentService
    from world.fleet import with_vessels

    sc = with_vessels(scenario, 2)
    svc = AgentService(session, "r1", "v0", workers="inproc", snapshot_timeout_s=0.5, **kw)
    svc._build(ScenarioReply(run="r1", sender="world", iteration=0, scenario=sc.model_dump(mode="json"),
                             sharing="map", seed=0, iterations=10, vessels=["v0", "v1"], checkpoint_every=10))
    return svc


@pytest.fixture
def stim_msg(scenario):
    from world.fleet import with_vessels
    from world.sonar import build_sonar
    from world.world import World

    sc = with_vessels(scenario, 2)
    w = World(sc, build_sonar(sc))
    w.reset(0)
    return StimuliMsg.of("r1", w.sense("v0"), challenge="ab" * 8), w


def test_poisoned_messages_are_rejected_and_the_org_untouched(scenario, stim_msg):
    msg, _ = stim_msg
    s = _Session()
    svc = _agent(scenario, s)
    before = encode(svc.agent.org.to_state())
    poisoned = [
        ("stimuli", to_wire(msg.model_copy(update={"org_state": {}}))),
        ("stimuli", to_wire(msg.model_copy(update={"org_state": {"vessel_id": "v0", "seed": 0}}))),
        ("stimuli", to_wire(msg.model_copy(update={"idx": msg.idx[::-1].copy()}))),
        ("stimuli", encode({**decode(to_wire(msg)), "pos": np.zeros((2 ** 20, 0))})),
        ("rules", to_wire(RulesMsg(run="r1", sender="world", iteration=1, rules=[SharedRule(source="v1", rule={})]))),
        ("filtered", b"\xc1"),
        ("stimuli", to_wire(msg.model_copy(update={"sender": "v1"}))),
    ]
    for leaf, data in poisoned:
        svc.handle(leaf, data)
    assert svc.rejected == len(poisoned)
    assert [k for k, _ in s.puts] == [keys.rejected("r1", "v0")] * len(poisoned)
    assert encode(svc.agent.org.to_state()) == before
    svc.handle("stimuli", to_wire(msg))  # the real one is answered, challenge echoed
    (key, data), = [p for p in s.puts if p[0] == keys.move("r1", "v0")]
    assert decode(data)["challenge"] == "ab" * 8


@pytest.mark.parametrize("block", [False, True])
def test_answers_block_on_a_full_queue_only_with_block_puts(scenario, stim_msg, block):
    """With ``block_puts`` (one host) an answer, and its repeat, waits for room in a full
    send queue instead of being dropped (services/zenoh_config.py); without, zenoh's
    default (drop)."""
    import zenoh

    msg, _ = stim_msg
    s = _Session()
    svc = _agent(scenario, s, block_puts=block)
    want = {"congestion_control": zenoh.CongestionControl.BLOCK} if block else {}
    svc.handle("stimuli", to_wire(msg))
    key = keys.move("r1", "v0")
    assert s.options[key] == want
    s.options.clear()
    svc.handle("stimuli", to_wire(msg))  # repeated by the world: the same answer, the same way
    assert len([p for p in s.puts if p[0] == key]) == 2 and s.options[key] == want


def test_a_garbage_snapshot_answer_is_rejected_not_fatal(scenario, stim_msg):
    _, w = stim_msg
    bad = to_wire(SnapshotReply(run="r1", sender="world", iteration=0, snapshot={"p_global": np.zeros(3)}))
    svc = _agent(scenario, _Session([_Reply(b"\x80\x81"), _Reply(bad)]))
    with pytest.raises(TimeoutError):
        svc._snapshot(0)
    assert svc.rejected >= 2
    good = to_wire(SnapshotReply(run="r1", sender="world", iteration=0, snapshot=w.snapshot().to_dict()))
    svc.z.replies = [_Reply(good)]
    assert svc._snapshot(0).iteration == 0


def test_a_snapshot_is_checked_for_what_the_process_alternates_need(stim_msg):
    """Under sharing none an alternate senses its vessel's own map: a snapshot without it
    is refused naming the vessel; last pings beyond the snapshot's iteration are refused."""
    from services import inbound
    from world.world import World

    _, w = stim_msg
    none = World(w.scenario, w.table, sharing="none")
    other = none.speculation_snapshot([none.vessel_ids[-1]])
    vid = none.vessel_ids[0]
    assert vid != none.vessel_ids[-1]
    with pytest.raises(inbound.Invalid, match=f"vessel {vid}'s own map"):
        inbound.snapshot(other.to_dict(), none, 0, need=[vid])
    assert inbound.snapshot(none.speculation_snapshot([vid]).to_dict(), none, 0, need=[vid]).p_view.keys() == {vid}
    late = w.speculation_snapshot()
    late.last_ping_global[3] = 1  # a ping at iteration 1 in a snapshot of iteration 0
    with pytest.raises(inbound.Invalid, match="last_ping_global outside iterations 0..0"):
        inbound.snapshot(late.to_dict(), w, 0)


def test_a_resent_stimuli_with_a_state_does_not_roll_the_org_back(scenario, stim_msg):
    """The world resends a phase message every second while it waits; when that message
    carries the ORG state to load (after the world resumed from a checkpoint) and the
    agent, slow under load, gets the resend only after it answered and learned, the
    resend is answered again, not loaded again (which would throw away what the ORG
    learned since and make the run differ from an uninterrupted one)."""
    from schemas.messages import FilteredMsg, VesselStateModel

    msg, w = stim_msg
    s = _Session()
    svc = _agent(scenario, s)
    with_state = to_wire(msg.model_copy(update={"org_state": svc.agent.org.to_state()}))
    svc.handle("stimuli", with_state)
    moves = [d for k, d in s.puts if k == keys.move("r1", "v0")]
    assert len(moves) == 1
    w.step({})
    svc.handle("filtered", to_wire(FilteredMsg(run="r1", sender="world", iteration=1,
                                               vessel=VesselStateModel.of(w.vessels["v0"]), challenge="cd" * 8)))
    learned = encode(svc.agent.org.to_state())
    svc.handle("stimuli", with_state)  # the resend, late
    assert [d for k, d in s.puts if k == keys.move("r1", "v0")] == moves * 2  # the same answer again
    assert encode(svc.agent.org.to_state()) == learned  # and nothing rolled back
    fresh = to_wire(msg.model_copy(update={"org_state": svc.agent.org.to_state(), "challenge": "ef" * 8}))
    svc.handle("stimuli", fresh)  # a world that rolled back (a new message) is obeyed
    assert len([d for k, d in s.puts if k == keys.move("r1", "v0")]) == 3
