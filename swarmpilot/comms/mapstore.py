"""The shared obstacle map as a replica: puts and deletes merged last-writer-wins by t_s (pure)."""

from __future__ import annotations

import threading

from swarmpilot.comms.messages import Obstacle, ObstacleRemoval


class MapStore:
    """Thread-safe map replica. Removals are kept as tombstones so a stale snapshot cannot
    resurrect a deleted obstacle; an update older than what is held is ignored."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._obstacles: dict[str, Obstacle] = {}
        self._tombstones: dict[str, ObstacleRemoval] = {}
        self.revision = 0  # counts changes: a reader rebuilds what it derived from the map only then

    def put(self, ob: Obstacle) -> bool:
        """Apply a put; True if it changed the map."""
        with self._lock:
            cur = self._obstacles.get(ob.id)
            dead = self._tombstones.get(ob.id)
            if (cur is not None and cur.t_s > ob.t_s) or (dead is not None and dead.t_s >= ob.t_s):
                return False
            if cur == ob:
                return False
            self._obstacles[ob.id] = ob
            self._tombstones.pop(ob.id, None)
            self.revision += 1
            return True

    def remove(self, rem: ObstacleRemoval) -> bool:
        """Apply a removal; True if it removed an obstacle."""
        with self._lock:
            cur = self._obstacles.get(rem.id)
            if cur is not None and cur.t_s > rem.t_s:
                return False
            old = self._tombstones.get(rem.id)
            if old is None or old.t_s < rem.t_s:
                self._tombstones[rem.id] = rem
            removed = self._obstacles.pop(rem.id, None) is not None
            self.revision += int(removed)
            return removed

    def merge(self, other: MapStore) -> None:
        obstacles, tombstones = other.snapshot()
        for ob in obstacles:
            self.put(ob)
        for rem in tombstones:
            self.remove(rem)

    def snapshot(self) -> tuple[list[Obstacle], list[ObstacleRemoval]]:
        with self._lock:
            return list(self._obstacles.values()), list(self._tombstones.values())

    def obstacles(self) -> list[Obstacle]:
        with self._lock:
            return sorted(self._obstacles.values(), key=lambda o: o.id)

    def get(self, oid: str) -> Obstacle | None:
        with self._lock:
            return self._obstacles.get(oid)

    def __len__(self) -> int:
        with self._lock:
            return len(self._obstacles)
