"""Leader-planner election and the followers' trajectory gate: pure logic with an injected clock.

Rules (no consensus service; Zenoh liveliness is the membership oracle):
- Candidates are ranked by key (priority, id); the smaller key is better (priority 0 first, ties
  broken by the id's string order). The leader is the best *eligible* alive candidate.
- Eligibility (hysteresis against flapping and against claiming before the current epoch is known):
  a candidate is eligible once it has been continuously alive for `settle_s` in this node's view,
  or at once when it is the current leader or has been seen claiming a term (a trajectory).
  This node itself becomes eligible `settle_s` after start, time in which it hears the current
  epoch from trajectories or from the vehicles' states (VehicleState.leader_epoch).
- Epochs: a node taking the lead first asks every reachable node for the newest epoch it knows
  (election/epoch/* queries, ElectionNode), then starts the term max(seen epochs) + 1 and stamps
  it on every trajectory. Only a claim at or above the newest known epoch makes its planner
  eligible at once. A leader that sees a claim with an epoch >= its own from another planner steps down
  if that planner is better, else re-asserts with max(seen) + 1 (at most once per
  `reassert_interval_s`, so two nodes with inconsistent views cannot race epochs up quickly).
- Followers (TrajectoryGate) accept a trajectory with a higher epoch than the current term, or the
  same epoch from the same planner with a newer seq; a same-epoch claim by another planner wins
  only with a better key. Older epochs are rejected. When the term's planner disappears the gate
  reports leader_lost (the daemon holds) until a newer trajectory is accepted (a new term, or the
  same planner whose token only flapped).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from swarmpilot.comms.keys import check_chunk, check_priority
from swarmpilot.errors import InputError


@dataclass(frozen=True, order=True)
class Candidate:
    """A planner candidate; ordering is rank order (smaller = better)."""

    priority: int
    id: str

    def __post_init__(self) -> None:
        check_priority(self.priority)
        check_chunk(self.id, "planner id")

    @property
    def key(self) -> tuple[int, str]:
        return (self.priority, self.id)


@dataclass(frozen=True)
class ElectionParams:
    """settle_s: s a (re)appearing candidate must stay alive before it may lead (and this node's
    own wait after start to learn the epoch); reassert_interval_s: minimum s between re-assertions."""

    settle_s: float = 0.5
    reassert_interval_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.settle_s <= 60.0:
            raise InputError(f"settle_s: must be in [0, 60], got {self.settle_s!r}")
        if not 0.0 <= self.reassert_interval_s <= 60.0:
            raise InputError(f"reassert_interval_s: must be in [0, 60], got {self.reassert_interval_s!r}")


@dataclass(frozen=True)
class ElectionView:
    """The outcome of one update: who leads, with which epoch (0 = not known yet), and whether I do."""

    leader: Candidate | None
    epoch: int
    is_self: bool


class Election:
    """One node's view of the election. Call the event methods, then update() (also periodically)."""

    def __init__(self, me: Candidate | None, params: ElectionParams | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.me = me
        self.params = params or ElectionParams()
        self._clock = clock
        self._started = clock()
        self._alive: dict[str, tuple[Candidate, float]] = {}  # id -> (candidate, alive since)
        self._claims: dict[str, int] = {}  # id -> newest epoch it claimed while alive (eligible at once)
        self._max_epoch = 0
        self._leader: Candidate | None = None
        self._epoch = 0  # epoch of the current leader's term, 0 if not known yet
        self._last_reassert = -float("inf")
        self.terms_started = 0  # how many terms this node started (for tests and logs)

    # events -------------------------------------------------------------------------------------
    def candidate_up(self, cand: Candidate) -> None:
        if self.me is not None and cand.id == self.me.id:
            return
        prev = self._alive.get(cand.id)
        if prev is None or prev[0] != cand:
            self._alive[cand.id] = (cand, self._clock())

    def candidate_down(self, cand_id: str) -> None:
        if self.me is not None and cand_id == self.me.id:
            return
        self._alive.pop(cand_id, None)
        self._claims.pop(cand_id, None)

    def observe_epoch(self, epoch: int) -> None:
        """An epoch seen anywhere (e.g. the one a vehicle reports following)."""
        if epoch > self._max_epoch:
            self._max_epoch = epoch

    def observe_claim(self, epoch: int, planner_id: str, priority: int) -> None:
        """A trajectory from `planner_id` stamped with `epoch`."""
        current = epoch >= self._max_epoch  # a stale claim (e.g. a resumed old leader) proves nothing
        self.observe_epoch(epoch)
        if self.me is not None and planner_id == self.me.id:
            return
        entry = self._alive.get(planner_id)
        if entry is None:
            # A claim before its token is seen (races at start): it is alive, it claims.
            self._alive[planner_id] = (Candidate(priority, planner_id), self._clock())
        if current:
            self._claims[planner_id] = max(epoch, self._claims.get(planner_id, 0))
        if self._leader is not None and planner_id == self._leader.id and epoch > self._epoch:
            self._epoch = epoch
        if self.is_leader and epoch >= self._epoch:
            other = Candidate(priority, planner_id)
            if self.me is not None and self.me.key < other.key:
                now = self._clock()
                if now - self._last_reassert >= self.params.reassert_interval_s:
                    self._last_reassert = now
                    self._epoch = self._max_epoch + 1
                    self._max_epoch = self._epoch

    # decision -----------------------------------------------------------------------------------
    def _eligible(self, now: float) -> list[Candidate]:
        out = []
        for cid, (cand, since) in self._alive.items():
            if (now - since >= self.params.settle_s or cid in self._claims
                    or (self._leader is not None and cid == self._leader.id)):
                out.append(cand)
        if self.me is not None:
            if now - self._started >= self.params.settle_s or self.is_leader:
                out.append(self.me)
        return out

    def update(self) -> ElectionView:
        now = self._clock()
        eligible = self._eligible(now)
        best = min(eligible) if eligible else None
        if best != self._leader:
            self._leader = best
            if best is not None and best == self.me:
                self._epoch = self._max_epoch + 1
                self._max_epoch = self._epoch
                self.terms_started += 1
            else:  # the epoch it claimed, else learnt from its first trajectory
                self._epoch = self._claims.get(best.id, 0) if best is not None else 0
        elif self.is_leader and self._max_epoch > self._epoch:
            # Someone reports a newer epoch than mine (e.g. I started late and claimed too low).
            if now - self._last_reassert >= self.params.reassert_interval_s:
                self._last_reassert = now
                self._epoch = self._max_epoch + 1
                self._max_epoch = self._epoch
        return self.view()

    def start_term_above(self, epoch: int, new_term: bool = True) -> bool:
        """As leader, make my term's epoch exceed `epoch` (the max another node reported); True if
        the epoch changed. new_term: called right after taking the lead, before the first
        publication (my epoch is unused, so a report equal to it was someone else's term); else
        a re-check during my term, where others reporting my own epoch is normal."""
        self.observe_epoch(epoch)
        if not self.is_leader or epoch < self._epoch or (epoch == self._epoch and not new_term):
            return False
        self._epoch = self._max_epoch + 1
        self._max_epoch = self._epoch
        return True

    def view(self) -> ElectionView:
        return ElectionView(self._leader, self._epoch, self.is_leader)

    @property
    def is_leader(self) -> bool:
        return self.me is not None and self._leader == self.me

    @property
    def epoch(self) -> int:
        return self._epoch

    @property
    def max_seen_epoch(self) -> int:
        return self._max_epoch

    def alive(self) -> list[Candidate]:
        """Alive candidates in rank order (including this node)."""
        out = [c for c, _ in self._alive.values()]
        if self.me is not None:
            out.append(self.me)
        return sorted(out)


# -------------------------------------------------------------------------------------------------
ACCEPTED = "accepted"
STALE_EPOCH = "stale_epoch"
NOT_LEADER = "not_leader"  # same epoch, another planner that ranks worse than the term's planner
OLD_SEQ = "old_seq"


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    reason: str


class TrajectoryGate:
    """A follower's filter: which planner's trajectories to follow (the current epoch's leader)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self.epoch = 0
        self.leader: Candidate | None = None
        self.seq = -1
        self.leader_lost = False  # the term's planner disappeared: hold until a newer term
        self.accepted_at: float | None = None  # clock() of the last accepted trajectory
        self.rejected: dict[str, int] = {}

    def offer(self, epoch: int, seq: int, planner_id: str, priority: int) -> Verdict:
        cand = Candidate(priority, planner_id)
        if epoch < self.epoch:
            return self._reject(STALE_EPOCH)
        if epoch == self.epoch and self.leader is not None:
            if cand.id == self.leader.id:
                if seq <= self.seq:
                    return self._reject(OLD_SEQ)
            elif cand.key > self.leader.key:
                return self._reject(NOT_LEADER)
        self.epoch, self.leader, self.seq = epoch, cand, seq
        self.leader_lost = False
        self.accepted_at = self._clock()
        return Verdict(True, ACCEPTED)

    def planner_lost(self, planner_id: str) -> None:
        if self.leader is not None and planner_id == self.leader.id:
            self.leader_lost = True

    def _reject(self, reason: str) -> Verdict:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        return Verdict(False, reason)
