"""sim run's flight loop with fake board, starter and session: a crashed vehicle ends the flight."""

import pytest

from swarmpilot.gcs import simrun as simrun_mod
from swarmpilot.gcs.simrun import SimRun


class Board:
    def __init__(self, lifecycles):
        self.lc = lifecycles

    def lifecycles(self):
        return dict(self.lc)


class Starter:
    def __init__(self, board):
        self.board = board
        self.waited = None

    def _republish(self):
        pass

    def wait_lifecycle(self, states, timeout_s, what):
        self.waited = set(states)
        for v in self.board.lc:
            if self.board.lc[v] not in states:
                self.board.lc[v] = "landed"


class Session:
    def __init__(self):
        self.sent = []

    def send_command(self, kind, target, timeout_s=None):
        self.sent.append((kind, target))


@pytest.fixture
def run(monkeypatch):
    monkeypatch.setattr(simrun_mod.time, "sleep", lambda s: None)
    said = []
    r = SimRun("config/missions/corridor.yaml", None, say=said.append)
    r.check_processes = lambda: None
    r._show = lambda board, phase: None
    return r, said


def test_a_vehicle_that_reports_fault_in_flight_ends_the_run_as_aborted_and_lands_the_others(run):
    r, said = run
    board = Board({1: "mission", 2: "fault", 3: "mission", 4: "fault"})
    starter, session = Starter(board), Session()
    r._fly(board, starter, session)
    assert r.end_status == "aborted"
    assert session.sent == [("land", "all")]
    assert starter.waited == {"landed", "fault"}
    assert any("[2, 4] in fault" in m for m in said)


def test_a_run_where_every_vehicle_landed_ends_without_a_verdict_of_its_own(run):
    r, said = run
    board = Board({1: "landed", 2: "landed", 3: "landed", 4: "landed"})
    session = Session()
    r._fly(board, Starter(board), session)
    assert r.end_status is None and session.sent == []
    assert "every vehicle has landed" in said


def test_the_generated_vehicle_configs_tolerate_a_simulator_that_pauses_its_heartbeats(tmp_path):
    from swarmpilot.daemon.config import load_daemon_config

    r = SimRun("config/missions/corridor.yaml", tmp_path, say=lambda m: None)
    paths = r.write_configs()
    cfg = load_daemon_config(paths["1"])
    assert cfg.mavlink.link_lost_s == simrun_mod.SIM_LINK_LOST_S > 5.0
    assert cfg.bridge_config().watchdog_s == simrun_mod.SIM_WATCHDOG_S > 0.5  # shared-core pauses
    assert cfg.follower.max_lead_m == 0.0  # leash off by default: its chord cut a corner (/tmp/srI8)


def test_the_camera_rate_goes_to_the_simulator_and_a_bad_one_is_a_one_line_error(tmp_path, capsys):
    from swarmpilot.gcs.cli import main
    from swarmpilot.gcs.simrun import SIM_CAMERA_RATE_HZ, SimRunOptions

    started = []

    class Recorder(SimRun):
        def _spawn(self, name, argv, nice=0):
            started.append((name, list(argv)))
            raise RuntimeError("stop here")

    for opt, want in ((SimRunOptions(), SIM_CAMERA_RATE_HZ), (SimRunOptions(camera_rate_hz=0.0), 0.0)):
        r = Recorder("config/missions/corridor.yaml", tmp_path / str(want), opt, say=lambda m: None)
        with pytest.raises(RuntimeError, match="stop here"):
            r.start_processes({})
        name, argv = started[-1]
        assert name == "sitl" and float(argv[argv.index("--cameras") + 1]) == want
    rc = main(["sim", "run", "config/missions/corridor.yaml", "--camera-rate", "-1",
               "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--camera-rate: must be in [0, 60] Hz" in err[0]
