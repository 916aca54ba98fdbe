"""The e-stop latch kept across restarts of ``yor supervise``: a run that ended latched (an e-stop
not yet reset when the process was killed, crashed or the robot lost power) starts latched, with
the reason it had, until an operator resets it.

One small JSON file (``{"latched": bool, "reason": str, "wall_time": float}``), written atomically
(a temporary file in the same directory, fsync, rename) every time the latch changes, read once at
start-up. A file that cannot be read or parsed counts as latched (the robot fails closed) and says
so in the reason; a missing file is a first start (not latched).
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Final

from yor_host.core.resources import state_dir

log = logging.getLogger(__name__)

ESTOP_FILE_NAME: Final[str] = "estop_latch.json"


def default_estop_file() -> Path:
    return state_dir() / ESTOP_FILE_NAME


class EStopStore:
    """``load()`` the latch the last run left; ``save(latched, reason)`` on every change."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.write_errors = 0
        self.last_error = ""

    def load(self) -> str | None:
        """The reason the last run ended latched, or None (not latched, or no file yet)."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except OSError as e:
            return f"the e-stop latch file {self.path} could not be read ({e}): reset to clear"
        try:
            body = json.loads(text)
            latched = body["latched"]
            reason = str(body.get("reason", ""))
            if not isinstance(latched, bool):
                raise TypeError("latched is not a bool")
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            return f"the e-stop latch file {self.path} is damaged ({e}): reset to clear"
        return (reason or "e-stop latched") if latched else None

    def save(self, latched: bool, reason: str) -> None:
        body = json.dumps({"latched": bool(latched), "reason": reason,
                           "wall_time": time.time()})
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=".estop-", suffix=".tmp")
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    f.write(body)
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, self.path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
        except OSError as e:  # the latch in memory holds; a restart may then come up unlatched
            self.write_errors += 1
            self.last_error = f"cannot write the e-stop latch file {self.path}: {e}"
            log.error("%s", self.last_error)
