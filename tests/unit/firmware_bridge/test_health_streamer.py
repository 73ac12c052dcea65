"""Link health accounting and the setpoint streamer's watchdog, on an injected clock."""

import threading
import time

import pytest

from firmware_bridge.errors import BridgeInputError
from firmware_bridge.frames import MapLocalFrame, MapSetpoint
from firmware_bridge.health import LinkHealth
from firmware_bridge.streamer import SetpointStreamer


def test_sequence_gaps_count_as_dropped_packets_per_source(fake_clock):
    h = LinkHealth(fake_clock)
    for seq in (10, 11, 14, 15):  # 12 and 13 lost
        h.on_message("ATTITUDE", (1, 1), seq)
    for seq in (254, 255, 0, 1):  # wrap-around is not loss
        h.on_message("HEARTBEAT", (1, 2), seq)
    h.on_bad(signature=True)
    s = h.snapshot()
    assert (s.received, s.dropped, s.bad, s.signature_rejected) == (8, 2, 1, 1)
    assert s.loss_frac == pytest.approx(2 / 10)


def test_rates_and_heartbeat_age_follow_the_clock(fake_clock):
    h = LinkHealth(fake_clock, window_s=2.0)
    for _ in range(40):
        h.on_message("HIGHRES_IMU", (1, 1), 0)
        fake_clock.advance(0.02)
    h.on_heartbeat()
    fake_clock.advance(0.5)
    s = h.snapshot()
    assert s.rates_hz["HIGHRES_IMU"] == pytest.approx(50.0)
    assert s.heartbeat_age_s == pytest.approx(0.5)
    fake_clock.advance(5.0)
    assert "HIGHRES_IMU" not in h.snapshot().rates_hz  # a stopped stream has no rate


def _streamer(clock, sent, stalls, watchdog_s=0.5):
    return SetpointStreamer(
        sent.append,
        MapLocalFrame((1.0, 0.0, 0.0)),
        rate_hz=30,
        watchdog_s=watchdog_s,
        on_stall=stalls.append,
        clock=clock,
    )


def test_streamer_sends_nothing_before_the_first_setpoint(fake_clock):
    sent, stalls = [], []
    s = _streamer(fake_clock, sent, stalls)
    assert s.tick() is None and sent == []


def test_streamer_resends_the_latest_setpoint_converted_to_ned(fake_clock):
    sent, stalls = [], []
    s = _streamer(fake_clock, sent, stalls)
    s.set_setpoint(MapSetpoint((2.0, 0.0, 1.0), 0.0, (0.5, 0.0, 0.0)))
    for _ in range(5):
        s.tick()
        fake_clock.advance(1 / 30)
    assert len(sent) == 5
    assert sent[-1].pos_ned_m == pytest.approx((0.0, 1.0, -1.0))
    assert sent[-1].vel_ned_m_s == pytest.approx((0.0, 0.5, 0.0))
    assert stalls == []


def test_stalled_control_loop_turns_into_hold_at_last_position_once(fake_clock):
    sent, stalls = [], []
    s = _streamer(fake_clock, sent, stalls, watchdog_s=0.5)
    s.set_setpoint(MapSetpoint((2.0, 3.0, 1.0), 0.0, (0.5, 0.2, 0.0), (0.1, 0.0, 0.0)))
    for _ in range(30):  # 1 s without a new setpoint
        fake_clock.advance(1 / 30)
        s.tick()
    assert len(stalls) == 1 and s.stalled
    last = sent[-1]
    assert last.pos_ned_m == pytest.approx((3.0, 1.0, -1.0))
    assert last.vel_ned_m_s == (0, 0, 0) and last.acc_ned_m_s2 == (0, 0, 0)
    # the ticks before the watchdog fired still carried the feed-forward
    assert sent[0].vel_ned_m_s != (0, 0, 0)
    # a new setpoint clears the stall
    s.set_setpoint(MapSetpoint((2.0, 3.0, 1.5)))
    s.tick()
    assert not s.stalled and s.stats().stalls == 1


def test_bridge_held_and_frozen_setpoints_are_exempt_from_the_watchdog_until_the_next_update(fake_clock):
    sent, stalls = [], []
    s = _streamer(fake_clock, sent, stalls, watchdog_s=0.5)
    s.set_setpoint(MapSetpoint((2.0, 3.0, 1.0)), watch=False)  # e.g. the top of a takeoff
    for _ in range(60):
        fake_clock.advance(1 / 30)
        s.tick()
    assert stalls == [] and len(sent) == 60
    s.set_setpoint(MapSetpoint((2.0, 3.0, 1.2)))  # the control loop takes over: watched again
    for _ in range(30):
        fake_clock.advance(1 / 30)
        s.tick()
    assert len(stalls) == 1
    s.set_setpoint(MapSetpoint((2.0, 3.0, 1.2)))
    s.freeze()  # the caller asked for a mode (landing): no watchdog hold may follow
    for _ in range(60):
        fake_clock.advance(1 / 30)
        s.tick()
    assert len(stalls) == 1 and not s.stalled


def test_a_failing_transport_is_counted_not_raised(fake_clock):
    def boom(_sp):
        raise OSError("network down")

    s = SetpointStreamer(boom, clock=fake_clock)
    s.set_setpoint(MapSetpoint((0, 0, 1)))
    assert s.tick() is None
    assert s.stats().send_errors == 1


@pytest.mark.parametrize("rate", [5.0, 19.9, 500.0])
def test_rates_below_twenty_hertz_are_refused(rate):
    with pytest.raises(BridgeInputError):
        SetpointStreamer(lambda sp: None, rate_hz=rate)


def test_streamer_thread_keeps_the_rate_while_the_control_loop_is_silent():
    stamps = []
    lock = threading.Lock()

    def send(_sp):
        with lock:
            stamps.append(time.monotonic())

    s = SetpointStreamer(send, rate_hz=30.0, watchdog_s=5.0, send_on_update=False)
    s.set_setpoint(MapSetpoint((0, 0, 1)))
    with s:
        time.sleep(0.5)
    with lock:
        n = len(stamps)
    # 0.5 s at 30 Hz is 15 sends; a loaded 2-core box may lose a couple, never half
    assert 10 <= n <= 17
