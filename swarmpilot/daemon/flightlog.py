"""Flight log: JSON lines of what a daemon received, estimated and commanded (schema in docs/daemon.md)."""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

SCHEMA_VERSION = 1
log = logging.getLogger(__name__)


def _clean(x: Any) -> Any:
    """JSON-safe: NaN/inf become null, tuples and numpy values plain lists and floats."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "tolist"):
        return _clean(x.tolist())
    return x


class FlightLog:
    """Appends records to <dir>/flight-<node id>.jsonl. Constructing does no I/O; open() creates the file.
    With dir None every write is a no-op. Thread-safe; a failing disk never stops the daemon."""

    def __init__(self, directory: str | os.PathLike[str] | None, node_id: str,
                 clock: Callable[[], float] = time.time) -> None:
        self.path = Path(directory) / f"flight-{node_id}.jsonl" if directory is not None else None
        self._clock = clock
        self._f: Any = None
        self._lock = threading.Lock()
        self.records = 0
        self.errors = 0

    def open(self) -> FlightLog:
        if self.path is not None and self._f is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "a", encoding="utf-8", buffering=1)  # noqa: SIM115 - kept open
        return self

    def close(self) -> None:
        with self._lock:
            if self._f is not None:
                self._f.close()
                self._f = None

    def write(self, record_type: str, /, t_s: float | None = None, **fields: Any) -> None:
        """One record; t_s defaults to now (pass the time the logged values refer to, if earlier)."""
        if self._f is None:
            return
        rec = {"v": SCHEMA_VERSION, "t_s": self._clock() if t_s is None else t_s, "type": record_type,
               **fields}
        try:
            line = json.dumps(_clean(rec), separators=(",", ":"))
            with self._lock:
                if self._f is not None:
                    self._f.write(line + "\n")
                    self.records += 1
        except (OSError, TypeError, ValueError) as exc:
            self.errors += 1
            if self.errors == 1:
                log.warning("flight log write failed: %s", exc)


def read_flight_log(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """All records of a flight log; lines that are not JSON objects are skipped (a torn last line)."""
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict):
                out.append(rec)
    return out
