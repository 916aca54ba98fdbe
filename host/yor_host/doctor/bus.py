"""Opening a CAN bus for a doctor check: the ``bus_opens`` check and its fix, shared by the base
and the arms. A socketcand server that is not listening fails at once
(:func:`yor_host.runtime.devices.open_bus_quick`), never after python-can's 10 s of retries."""

from __future__ import annotations

from collections.abc import Callable

import can

from yor_host.core.errors import YorError
from yor_host.doctor.report import Record
from yor_host.hal.canbus import FORMS, BusUrlError, parse_bus_url
from yor_host.runtime.devices import open_bus_quick

BusOpener = Callable[[str], can.BusABC]

CAN_UP_CHECK = "scripts/can-up.sh --check"


def open_can(url: str, rec: Record, key: str, opener: BusOpener = open_bus_quick
             ) -> can.BusABC | None:
    """Open ``url`` (the configuration value ``key``) recording ``bus_opens``; None if it failed
    (the problem is recorded with its fix)."""
    try:
        spec = parse_bus_url(url)
    except BusUrlError as e:
        rec.problem("bus_opens", str(e), f"set {key} in robot.toml to one of {FORMS}")
        return None
    try:
        bus = opener(url)
    except (YorError, can.CanError, OSError) as e:
        if spec.interface == "socketcan":
            name = spec.channel
            fix = (f"is its USB-CAN adapter plugged in and named {name} (udev/99-yor-can.rules; "
                   f"ip -br link)? bring it up at 1 Mbit/s: sudo scripts/can-up.sh {name}; "
                   "for the simulator: yor doctor --sim")
        elif spec.interface == "socketcand":
            fix = "is yor sim running? start it, then yor doctor --sim"
        else:
            fix = f"check {key} in robot.toml"
        text = str(e)
        rec.problem("bus_opens", text if url in text else f"{url} does not open: {text}", fix)
        return None
    rec.ok("bus_opens", f"{url} opened")
    return bus
