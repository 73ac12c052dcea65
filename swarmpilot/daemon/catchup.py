"""Late-joiner catch-up shared by the vehicle daemon and the planner service: map snapshot, mission."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)


def catch_up(session: Any, map_store: Any | None, on_mission: Callable[[Any], None]) -> None:
    """Join the shared map (subscribe, merge a snapshot, serve it) unless map_store is None, then ask
    for the current mission. Failures are logged: the subscriptions keep both in sync from now on."""
    if map_store is not None:
        try:
            session.join_map(map_store, serve=True)
        except Exception as exc:
            log.warning("map snapshot failed: %s", exc)
    try:
        m = session.fetch_mission()
        if m is not None:
            on_mission(m)
    except Exception as exc:
        log.warning("mission query failed: %s", exc)
