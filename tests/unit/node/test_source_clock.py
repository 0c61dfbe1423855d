"""Each source's clock judged against the node's (asv_autonomy/node/source_clock.py)."""

import pytest
from hypothesis import given, settings, strategies as st

from asv_autonomy.node.source_clock import SourceClock, SourceClocks


def feed(clk, offset_s, n, t0=1_000_000.0, period_s=1.0, latency_s=0.05):
    """n messages from a sender whose clock is ``offset_s`` ahead of ours: their verdicts."""
    out = []
    for i in range(n):
        receipt = t0 + i * period_s
        out.append((receipt, clk.judge(receipt - latency_s + offset_s, receipt)))
    return out


def test_a_source_whose_clock_is_ahead_is_learned_and_corrected_not_rejected():
    clk = SourceClock("radar", jitter_s=2.0)
    got = feed(clk, 6.5, 60)
    rejected = [v for _, v in got if not v.accepted]
    # only while settling (the node's clock the reference) can a stamp 6.5 s ahead be refused
    assert len(rejected) < clk.settle_n
    assert all(v.accepted for _, v in got[clk.settle_n:])
    assert clk.offset_s == pytest.approx(6.45, abs=1e-6)
    # corrected onto our clock: no fresher than received, and not older than the latency
    for receipt, v in got[clk.settle_n:]:
        assert receipt - 0.06 <= v.stamp_utc_s <= receipt + 1e-9


def test_a_source_behind_is_not_made_fresher_than_its_stamps():
    clocks = SourceClocks(jitter_s=2.0)
    for i in range(20):
        v = clocks.judge("ais", 1000.0 + i - 3.0, 1000.0 + i)
        assert v.accepted and v.stamp_utc_s == 1000.0 + i - 3.0       # latency or clock: not corrected
    note = clocks.notable("ais")
    assert note is not None and "stamp_on_receipt" in note and "3.0 s behind" in note
    assert clocks.notable("ais") is None                                # said once


def test_a_forged_stamp_ahead_among_genuine_ones_is_rejected_and_the_genuine_kept():
    clk = SourceClock("ownship", jitter_s=2.0)
    t = 5000.0
    verdicts = []
    for i in range(80):
        t += 0.2
        verdicts.append(("genuine", clk.judge(t, t + 0.01)))
        if i % 22 == 10:          # re-sent every 4.4 s, stamped 4.8 s ahead
            verdicts.append(("forged", clk.judge(t + 4.8, t + 0.01)))
    forged = [v for k, v in verdicts if k == "forged"]
    genuine = [v for k, v in verdicts if k == "genuine"]
    assert forged and all(not v.accepted and v.reason == "stamp_future" for v in forged)
    assert all(v.accepted for v in genuine)
    assert clk.steps == 0


def test_a_glitched_first_stamp_does_not_become_the_sources_clock():
    clk = SourceClock("radar")
    first = clk.judge(1000.0 + 3600.0, 1000.0)
    assert not first.accepted and first.reason == "stamp_future"
    rest = [clk.judge(1000.0 + i, 1000.0 + i + 0.02) for i in range(1, 30)]
    assert all(v.accepted for v in rest)
    assert abs(clk.offset_s) < 0.1


def test_a_clock_step_is_learned_after_consecutive_agreeing_stamps():
    clk = SourceClock("radar", step_after=10)
    feed(clk, 0.0, 20)
    after = feed(clk, 100.0, 15, t0=1_000_020.0)
    refused = [v for _, v in after if not v.accepted]
    assert len(refused) == clk.step_after - 1 and all(v.reason == "stamp_future" for v in refused)
    assert after[clk.step_after - 1][1].stepped and clk.steps == 1
    assert all(v.accepted for _, v in after[clk.step_after:])


def test_old_stamps_beyond_max_age_are_rejected_as_past():
    clk = SourceClock("ais", max_age_s=120.0)
    feed(clk, 0.0, 10)
    v = clk.judge(1_000_010.0 - 200.0, 1_000_010.0)
    assert not v.accepted and v.reason == "stamp_past"


def test_a_source_stamped_on_receipt_gets_the_receipt_time():
    clocks = SourceClocks(on_receipt=("radar",))
    v = clocks.judge("radar", 123.0, 5000.0)
    assert v.accepted and v.stamp_utc_s == 5000.0
    assert clocks.status()["radar"] == {"stamped_on_receipt": True}


def test_without_a_node_clock_yet_stamps_pass_as_they_are():
    v = SourceClock("ais").judge(42.0, None)
    assert v.accepted and v.stamp_utc_s == 42.0


@settings(max_examples=60)
@given(offset=st.floats(-100.0, 100.0), latencies=st.lists(st.floats(0.0, 0.5), min_size=30, max_size=60))
def test_after_settling_every_message_of_a_steady_source_is_accepted_and_never_made_fresher(offset, latencies):
    clk = SourceClock("x", jitter_s=2.0)
    t = 10_000.0
    verdicts = []
    for lat in latencies:
        t += 0.5
        verdicts.append((t, lat, clk.judge(t - lat + offset, t)))
    assert clk.settled
    for receipt, lat, v in verdicts[clk.settle_n:]:
        assert v.accepted
        # a correction takes off at most the clock error: never fresher than receipt by more
        # than the latencies' spread
        assert v.stamp_utc_s <= receipt + 0.5 + 1e-9
        if offset <= 0.0:
            assert v.stamp_utc_s == pytest.approx(receipt - lat + offset)


def test_after_a_latency_spike_fresh_stamps_are_taken_again_within_a_few_messages():
    clk = SourceClock("radar", jitter_s=2.0)
    feed(clk, 0.0, 40)                                         # steady, 50 ms latency
    feed(clk, -6.0, 40, t0=1_000_040.0)                        # 6 s behind for 40 s: a congested link
    after = feed(clk, 0.0, 30, t0=1_000_080.0)                 # the link clears
    refused = [v for _, v in after if not v.accepted]
    assert len(refused) <= 8 and all(v.accepted for _, v in after[8:])
