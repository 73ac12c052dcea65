"""The daemon's onboard estimator with the real filter and fake bridge telemetry (injected clock)."""

import math

import numpy as np
import pytest

from firmware_bridge import MapLocalFrame
from firmware_bridge.telemetry import Attitude, Imu, OpticalFlow, Rangefinder, TelemetryStore
from swarmpilot.comms.messages import VehicleState
from swarmpilot.daemon.estimator import OnboardEstimator
from swarmpilot.errors import ConfigError

from .fakes import Clock, FakeBridge, FakeGate, FakeSession, mission_msg, vehicle_config

G = 9.80665
WALL0 = 1.8e9  # the daemon's clock = autopilot boot time + WALL0
SPAWN = (1.0, 2.0, 0.0)


class FakeVehicle:
    """Kinematic truth (level, facing map +x: yaw_ned = pi/2) and the bridge telemetry it would stream:
    HIGHRES_IMU 50 Hz with ATTITUDE, OPTICAL_FLOW_RAD 15 Hz, DISTANCE_SENSOR 10 Hz."""

    def __init__(self, tel: TelemetryStore, clk: Clock, seed: int = 0) -> None:
        self.tel, self.clk = tel, clk
        self.t = 0.0
        self.p = np.array(SPAWN, float)
        self.v = np.zeros(3)
        self.rng = np.random.default_rng(seed)
        self.flow_acc = np.zeros(2)
        self.flow_t = 0.0
        self.k = 0

    def step(self, acc_map, dt=0.02) -> None:
        a = np.asarray(acc_map, float)
        self.p += self.v * dt + 0.5 * a * dt * dt
        self.v += a * dt
        self.t += dt
        self.k += 1
        self.clk.t = WALL0 + self.t
        h = self.p[2] - SPAWN[2]
        self.tel.put(Attitude(self.clk(), self.t, 0.0, 0.0, math.pi / 2, (0.0, 0.0, 0.0)))
        f = a + np.array([0.0, 0.0, G]) + self.rng.normal(size=3) * 0.02  # specific force, FLU = map
        self.tel.put(Imu(self.clk(), self.t, (f[0], -f[1], -f[2]), (0.0, 0.0, 0.0), "HIGHRES_IMU"))
        if h > 0.05:  # flow integrates only with a valid ground distance
            self.flow_acc += np.array([self.v[1], -self.v[0]]) / h * dt  # FLU: x = v_y/d, y = -v_x/d
        self.flow_t += dt
        if self.k % 3 == 0:  # ~15 Hz (every 0.06 s)
            ok = h >= 0.1
            n = self.rng.normal(size=2) * 0.002
            self.tel.put(OpticalFlow(self.clk(), self.t, self.flow_t,
                                     (self.flow_acc[0] + n[0], -(self.flow_acc[1] + n[1])), (0.0, 0.0, 0.0),
                                     h if ok else math.nan, 200 if ok else 0))
            self.flow_acc[:] = 0.0
            self.flow_t = 0.0
        if self.k % 5 == 0:
            self.tel.put(Rangefinder(self.clk(), self.t, h + self.rng.normal() * 0.01, 0.1, 10.0, 25, 100))


def fly(est, veh, seconds, acc=(0.0, 0.0, 0.0), on_ground=False):
    for _ in range(int(round(seconds / 0.02))):
        veh.step(acc)
        if veh.k % 2 == 0:  # the daemon's 25 Hz loop
            est.process(on_ground)


def make():
    clk = Clock(WALL0)
    tel = TelemetryStore()
    est = OnboardEstimator(MapLocalFrame(SPAWN), clock=clk)
    est.attach(tel)
    return est, FakeVehicle(tel, clk), clk, tel


def takeoff_and_cruise(est, veh):
    fly(est, veh, 2.0, on_ground=True)
    fly(est, veh, 1.0, (0.0, 0.0, 0.5))  # climb 1 m: accelerate, coast, brake
    fly(est, veh, 1.0)
    fly(est, veh, 1.0, (0.0, 0.0, -0.5))
    fly(est, veh, 1.0, (0.3, 0.0, 0.0))  # then east at 0.3 m/s


def test_on_the_ground_the_filter_is_held_at_the_spawn_point_whatever_the_imu_says():
    est, veh, _, _ = make()
    fly(est, veh, 3.0, acc=(0.5, 0.0, 0.0), on_ground=True)  # a biased IMU while standing
    e = est.estimate()
    assert e.pos_map_m == pytest.approx(SPAWN, abs=1e-9)
    assert e.pos_cov_m2[0][0] == pytest.approx(0.05**2)
    assert est.boot_offset_s == pytest.approx(WALL0, abs=1e-6)


def test_a_climb_and_a_flight_east_from_imu_flow_and_range_are_tracked_to_a_few_centimetres():
    est, veh, _, _ = make()
    takeoff_and_cruise(est, veh)
    errs = []
    for _ in range(10):
        fly(est, veh, 1.0)
        errs.append(np.linalg.norm(np.subtract(est.estimate().pos_map_m, veh.p)))
    e = est.estimate()
    assert veh.p[0] - SPAWN[0] > 3.0  # it really flew
    assert max(errs) < 0.15
    assert e.pos_map_m[2] == pytest.approx(veh.p[2], abs=0.05)
    assert e.vel_map_m_s == pytest.approx(veh.v, abs=0.05)
    c = est.all_counters()
    assert c["kf_accepted_flow"] > 100 and c["kf_accepted_range"] > 50 and c["kf_accepted_imu"] > 500
    assert e.t_s == pytest.approx(WALL0 + e.t_boot_s, abs=1e-6)


def test_nan_zero_distance_quality_zero_and_out_of_order_samples_are_rejected_and_counted():
    est, veh, clk, tel = make()
    takeoff_and_cruise(est, veh)
    good = est.estimate().pos_map_m
    before = est.all_counters()  # (flow below its minimum height during the climb had quality 0)
    t = veh.t
    tel.put(Imu(clk(), t + 0.001, (math.nan, 0.0, -G), (0.0, 0.0, 0.0), "HIGHRES_IMU"))
    tel.put(OpticalFlow(clk(), t + 0.05, 0.066, (0.01, 0.0), (0.0, 0.0, 0.0), 0.0, 200))
    tel.put(OpticalFlow(clk(), t + 0.06, 0.066, (0.01, 0.0), (0.0, 0.0, 0.0), 1.0, 0))
    tel.put(OpticalFlow(clk(), t - 0.2, 0.066, (0.01, 0.0), (0.0, 0.0, 0.0), 1.0, 200))  # older: out of order
    tel.put(Rangefinder(clk(), math.nan, 1.0, 0.1, 10.0, 25, 100))
    tel.put(Rangefinder(clk(), t + 0.004, 1.0, 0.1, 10.0, 0, 100))  # forward-looking: not a height
    est.process(False)
    after = est.all_counters()
    c = {k: after[k] - before.get(k, 0) for k in after}
    assert c["kf_rejected_imu_nan"] == 1
    assert c["kf_rejected_flow_zero_distance"] == 1 and c["kf_rejected_flow_quality_zero"] == 1
    assert c["kf_rejected_flow_out_of_order"] == 1
    assert c["kf_rejected_range_nan"] == 1 and c["kf_range_not_downward"] == 1
    assert est.estimate().pos_map_m == pytest.approx(good, abs=0.01)  # nothing propagated
    fly(est, veh, 1.0)
    assert np.linalg.norm(np.subtract(est.estimate().pos_map_m, veh.p)) < 0.15


def test_an_imu_sample_without_a_fresh_attitude_is_skipped_and_the_queue_is_bounded():
    clk = Clock(WALL0)
    tel = TelemetryStore()
    est = OnboardEstimator(MapLocalFrame(SPAWN), clock=clk, max_queue=3, max_per_call=2)
    est.attach(tel)
    tel.put(Attitude(clk(), 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0)))
    for k in range(5):
        tel.put(Imu(clk(), 0.5 + 0.02 * k, (0.0, 0.0, -G), (0.0, 0.0, 0.0), "HIGHRES_IMU"))
    assert est.process(False) is None  # never initialized: no time line yet
    assert est.all_counters()["kf_deferred"] == 1  # bounded work per call, the rest stays queued
    est.process(False)
    c = est.all_counters()
    assert c["kf_queue_overflow"] == 2 and c["kf_imu_without_attitude"] == 3


def test_a_global_fix_and_a_neighbour_detection_pull_a_displaced_estimate_back():
    est, veh, clk, _ = make()
    takeoff_and_cruise(est, veh)
    # displace the filter by 0.4 m north (as drift would), then give it absolute information
    est.filter.x[1] += 0.4
    est.filter.P[1, 1] += 0.4**2
    fly(est, veh, 0.2)
    assert est.estimate().pos_map_m[1] - veh.p[1] > 0.3
    for _ in range(5):
        fly(est, veh, 0.2)
        assert est.add_global_fix(clk(), tuple(veh.p), 0.05)
    assert abs(est.estimate().pos_map_m[1] - veh.p[1]) < 0.1
    est.filter.x[1] -= 0.4
    est.filter.P[1, 1] += 0.4**2
    nb_pos = veh.p + np.array([0.0, 1.5, 0.0])
    for _ in range(10):
        fly(est, veh, 0.1)
        nb_pos = veh.p + np.array([0.0, 1.5, 0.0])
        nb = VehicleState(id=2, t_s=clk(), pos_map_m=tuple(nb_pos), vel_map_m_s=tuple(veh.v), yaw_rad=0.0,
                          pos_cov_m2=((0.0025, 0.0, 0.0), (0.0, 0.0025, 0.0), (0.0, 0.0, 0.0025)),
                          lifecycle="mission", mode="OFFBOARD", armed=True, battery_v=None,
                          battery_frac=None, health=(), leader_id="", leader_epoch=0, formation_error_m=None)
        assert est.add_neighbour_observation(clk(), nb, (0.0, 1.5, 0.0), np.eye(3) * 0.02**2)
    assert abs(est.estimate().pos_map_m[1] - veh.p[1]) < 0.1
    assert est.all_counters()["kf_accepted_neighbour"] == 10


def test_the_scalar_attitude_conversion_equals_the_geometry_helpers_for_any_attitude_and_local_yaw():
    from swarmpilot.daemon.estimator import q_map_flu_from_ned_euler
    from swarmpilot.geometry import frames as geo

    rng = np.random.default_rng(3)
    for _ in range(50):
        r, p = rng.uniform(-0.8, 0.8, size=2)
        y, ly = rng.uniform(-3.1, 3.1), rng.uniform(-3, 3)
        ref = geo.quat_multiply([math.cos(ly / 2), 0.0, 0.0, math.sin(ly / 2)],
                                geo.quat_enu_flu_from_ned_frd(geo.quat_wxyz_from_euler(r, p, y)))
        q = np.array(q_map_flu_from_ned_euler(r, p, y, ly))
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-9  # q and -q are one rotation


def test_the_estimation_section_is_validated_with_one_line_errors():
    base = {"version": 1, "id": 1, "mavlink": {"url": "udpin:127.0.0.1:15560"},
            "frame": {"origin_map_m": [0, 0, 0]}}
    with pytest.raises(ConfigError, match=r"^test.yaml: estimation.source") as ei:
        from swarmpilot.daemon.config import daemon_config_from_mapping

        daemon_config_from_mapping({**base, "estimation": {"source": "ekf3"}}, "test.yaml")
    assert "\n" not in str(ei.value)
    with pytest.raises(ConfigError, match="estimation.max_correction_m"):
        daemon_config_from_mapping({**base, "estimation": {"max_correction_m": math.nan}}, "test.yaml")
    with pytest.raises(ConfigError, match="estimation: only meaningful with a mavlink section"):
        daemon_config_from_mapping({"version": 1, "id": "gcs", "planner": {"candidate": True},
                                    "estimation": {"source": "onboard_kf"}}, "test.yaml")
    cfg = daemon_config_from_mapping(base, "test.yaml")
    assert cfg.estimation.source == "autopilot" and not cfg.estimation.log_kf


def _daemon(source="onboard_kf"):
    from swarmpilot.daemon.vehicle import VehicleDaemon, Worker

    clk = Clock(WALL0)
    bridge, session = FakeBridge(clk), FakeSession()
    cfg = vehicle_config()
    cfg.estimation = cfg.estimation.model_copy(update={"source": source})
    d = VehicleDaemon(cfg, bridge=bridge, session=session, clock=clk, worker=Worker(synchronous=True))
    d.start(gate=FakeGate())
    return d, clk, bridge, session


def test_with_onboard_kf_the_daemon_publishes_the_filter_estimate_and_covariance_and_corrects_setpoints():
    d, clk, bridge, session = _daemon()
    veh = FakeVehicle(bridge.telemetry, clk)
    veh.p = np.array(bridge.config.frame.origin_map_m, float)
    for _ in range(10):
        veh.step((0.0, 0.0, 0.0))
        d.tick()
    assert d.estimate().source == "onboard_kf"
    d.session.cb["mission"](mission_msg())
    bridge.follow = False  # the fake autopilot's estimate stays where the test puts it
    d._on_command(__import__("swarmpilot.comms.messages", fromlist=["Command"]).Command(
        kind="takeoff", target="1", request_id="r1", issuer="gcs", t_s=clk()))
    for _ in range(2):
        veh.step((0.0, 0.0, 0.0))
        d.tick()
    assert bridge.armed and d.lifecycle.state.value == "formation"
    # the autopilot now believes it is 0.3 m east of where the filter puts it (its own drift)
    kf = d._kf_est
    bridge.move_to_map((kf.pos_map_m[0] + 0.3, kf.pos_map_m[1], kf.pos_map_m[2]))
    veh.step((0.0, 0.0, 0.0))
    d.tick()
    slot = d._slot.pos_map_m
    sent = bridge.setpoints[-1].pos_map_m
    corr = np.subtract(d._ap_est.pos_map_m, d._kf_est.pos_map_m)
    assert corr[0] == pytest.approx(0.3, abs=0.02)
    assert np.subtract(sent, slot) == pytest.approx(corr, abs=1e-9)  # the autopilot is sent slot + drift
    st = session.states[-1]
    assert st.pos_cov_m2 != ((0.01, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.01))
    assert st.pos_cov_m2[0][0] == pytest.approx(d._kf_est.pos_cov_m2[0][0])
    # a drift beyond max_correction_m is clamped (counted), and a filter failure falls back to the
    # autopilot's estimate without stopping the stream
    bridge.move_to_map((kf.pos_map_m[0] + 5.0, kf.pos_map_m[1], kf.pos_map_m[2]))
    veh.step((0.0, 0.0, 0.0))
    d.tick()
    assert np.linalg.norm(np.subtract(bridge.setpoints[-1].pos_map_m, slot)) == pytest.approx(1.0, abs=1e-6)
    assert d.counters["kf_correction_clamped"] >= 1
    d.kf.process = None  # not callable: the next tick's filter run raises
    n = len(bridge.setpoints)
    veh.step((0.0, 0.0, 0.0))
    d.tick()
    assert d.counters["kf_error"] == 1 and len(bridge.setpoints) == n + 1
    assert d.estimate().source == "autopilot"


def test_with_the_default_source_the_autopilot_estimate_is_used_and_no_filter_runs():
    d, clk, bridge, session = _daemon("autopilot")
    assert d.kf is None
    d.tick()
    assert d.estimate().source == "autopilot"
    assert session.states[-1].pos_cov_m2[0][0] == pytest.approx(0.01)


def _autopilot_fix_in_formation():
    """An autopilot_fix daemon taken off to its slot; the fake bridge no longer follows setpoints."""
    from .test_vehicle_daemon import command, run

    d, clk, bridge, _session = _daemon("autopilot_fix")
    d.session.cb["mission"](mission_msg())
    run(d, clk, 0.1)
    assert command(d, "takeoff").accepted
    run(d, clk, 0.2)
    assert d.lifecycle.state.value == "formation"
    bridge.follow = False
    return d, clk, bridge, np.asarray(d._slot.pos_map_m, dtype=float)


def test_with_autopilot_fix_the_daemon_flies_the_autopilot_estimate_minus_its_drift_seen_by_global_fixes():
    from swarmpilot.daemon.perception import GlobalFixReading

    d, clk, bridge, slot = _autopilot_fix_in_formation()
    # the autopilot believes it is at the slot; the fixes (truth) put it 0.2 m west and 0.1 m south
    bridge.move_to_map(slot)
    truth = (slot[0] - 0.2, slot[1] - 0.1, slot[2])
    assert d.estimate().source == "autopilot"  # no fix yet: the autopilot's own
    rng = np.random.default_rng(3)
    for _ in range(40):  # 4 s of 10 Hz fixes with 2 cm noise
        clk.t += 0.1
        d.add_global_fix(GlobalFixReading(tuple(np.add(truth, rng.normal(size=3) * 0.02)), 0.02, clk()))
        d.tick()
    est = d.estimate()
    assert est.source == "autopilot_fix"
    assert np.subtract(est.pos_map_m, truth) == pytest.approx((0.0, 0.0, 0.0), abs=0.03)
    # the autopilot is sent slot + drift, so that it flies the truth onto the slot
    assert np.subtract(bridge.setpoints[-1].pos_map_m, slot) == pytest.approx((0.2, 0.1, 0.0), abs=0.03)
    # one wild fix is gated out and counted; three agreeing ones restart the observer there
    clk.t += 0.1
    d.add_global_fix(GlobalFixReading((truth[0] + 3.0, truth[1], truth[2]), 0.02, clk()))
    d.tick()
    assert d.counters["fix_rejected_gate"] == 1
    assert np.subtract(d.estimate().pos_map_m, truth) == pytest.approx((0.0, 0.0, 0.0), abs=0.03)
    for _ in range(3):
        clk.t += 0.1
        d.add_global_fix(GlobalFixReading((truth[0] + 1.0, truth[1], truth[2]), 0.02, clk()))
        d.tick()
    assert d.counters["fix_observer_restarts"] == 1
    assert d.estimate().pos_map_m[0] == pytest.approx(truth[0] + 1.0, abs=0.05)


def test_with_autopilot_fix_a_drifting_autopilot_velocity_is_corrected_and_fed_into_the_setpoint_velocity():
    from swarmpilot.daemon.perception import GlobalFixReading

    d, clk, bridge, slot = _autopilot_fix_in_formation()
    # the vehicle stands on its slot; its flow says it moves east at 0.1 m/s, so the autopilot's
    # position runs away east at 0.1 m/s (its velocity error)
    rng = np.random.default_rng(5)
    for k in range(100):  # 10 s of 10 Hz fixes with 2 cm noise
        clk.t += 0.1
        bridge.move_to_map(slot + (0.1 * 0.1 * (k + 1), 0.0, 0.0), (0.1, 0.0, 0.0))
        d.add_global_fix(GlobalFixReading(tuple(slot + rng.normal(size=3) * 0.02), 0.02, clk()))
        d.tick()
    assert d.drift.rate_m_s == pytest.approx((0.1, 0.0, 0.0), abs=0.03)
    est = d.estimate()
    assert np.asarray(est.vel_map_m_s) == pytest.approx((0.0, 0.0, 0.0), abs=0.03)  # the truth stands
    assert np.subtract(est.pos_map_m, slot) == pytest.approx((0.0, 0.0, 0.0), abs=0.05)
    # the slot is still: the autopilot is sent the drifting slot and its 0.1 m/s
    sp = bridge.setpoints[-1]
    assert sp.vel_map_m_s is not None and sp.vel_map_m_s == pytest.approx((0.1, 0.0, 0.0), abs=0.03)


def test_with_autopilot_fix_camera_detections_of_a_neighbour_pull_the_drift_towards_the_truth():
    """The simulator's own camera datagram (sitl.cameras, parsed as the perception listener does) of a
    neighbour whose broadcast state is good corrects a drift that one coarse fix could not."""
    import json

    from sitl.camera_hook import WorldSnapshot
    from sitl.cameras import MeasurementFleet
    from swarmpilot.comms.messages import VehicleState
    from swarmpilot.daemon.perception import DetectionsReading, GlobalFixReading, parse_datagram

    d, clk, bridge, slot = _autopilot_fix_in_formation()
    bridge.move_to_map(slot)  # the autopilot believes it is on its slot; it is 0.15 m west of it
    truth = slot - (0.15, 0.0, 0.0)
    d.add_global_fix(GlobalFixReading(tuple(slot), 0.3, clk()))  # coarse: the filter starts at drift 0
    clk.t += 0.05
    d.tick()
    nb_truth = truth + (0.5, -0.6, 0.2)
    fleet = MeasurementFleet(rate_hz=15.0, seed=3)
    src = fleet.source(0)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])  # yaw 0 in the map: the fake bridge's attitude
    for k in range(30):
        clk.t += 1.0 / 15.0
        d.session.cb["states"](VehicleState(
            id=2, t_s=clk(), pos_map_m=tuple(nb_truth), vel_map_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0,
            pos_cov_m2=((0.0004, 0.0, 0.0), (0.0, 0.0004, 0.0), (0.0, 0.0, 0.0004)), lifecycle="mission",
            mode="OFFBOARD", armed=True))
        snap = WorldSnapshot(k / 15.0, np.array([truth, nb_truth]), np.array([q0, q0]), np.zeros(2),
                             np.full(2, 0.15), np.zeros(2, bool), None)
        src.update(0, snap)
        frame = parse_datagram(json.dumps(src.message(0)).encode(), "1", clk())
        assert isinstance(frame, DetectionsReading) and frame.measurements
        d.add_detections(frame)
        d.tick()
    assert d.counters["neighbour_fused"] >= 20
    assert np.subtract(d.estimate().pos_map_m, truth)[:2] == pytest.approx((0.0, 0.0), abs=0.05)


def test_bad_pattern_detection_datagrams_are_dropped_with_one_line_errors():
    import json

    from swarmpilot.daemon.perception import UdpPerception

    frames = []
    p = UdpPerception(17596, "1", lambda ob: None, lambda: 5.0, on_detections=frames.append)
    det = {"u_px": 10.0, "v_px": 20.0, "position_cam_m": [0.1, 0.0, 1.0],
           "cov_cam_m2": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]]}
    for bad in ({"cameras": "front"}, {"cameras": [{"camera": 3, "detections": [det]}]},
                {"cameras": [{"camera": "front", "detections": [{**det, "position_cam_m": [0, 0]}]}]},
                {"cameras": [{"camera": "front", "detections": [{**det, "u_px": float("nan")}]}]},
                {"cameras": [{"camera": "front", "detections": [{**det, "position_cam_m": [0, 0, 0]}]}]},
                {"cameras": [{"camera": "front", "detections": [det] * 65}]}):
        assert p.handle(json.dumps({"schema": 1, "type": "pattern_detections", **bad}).encode()) is None
    assert p.bad == 6 and frames == []
    ok = p.handle(json.dumps({"schema": 1, "type": "pattern_detections",
                              "cameras": [{"camera": "front", "detections": [det]}]}).encode())
    assert frames == [ok] and ok.t_s == 5.0 and ok.measurements[0].pos_cam_m == (0.1, 0.0, 1.0)
