"""The ``[api]`` table: the network interface's sockets, security, leases and limits."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from yor_host.config.schema import Bool, Num, Spec, Str

#: Addresses that may be bound without CURVE (the machine itself).
LOOPBACK: Final[frozenset[str]] = frozenset({"127.0.0.1", "localhost", "::1"})

_PORT = Num(0, 65535, integer=True)  # 0 = any free port (tests)

API_SPEC: Final[dict[str, Spec]] = {
    "bind": Str(),
    "request_port": _PORT,
    "state_port": _PORT,
    "estop_port": _PORT,
    "curve": Bool(),
    "state_rate_hz": Num(100.0, 1000.0),
    "lease_timeout_s": Num(0.05, 10.0),
    "lease_timeout_max_s": Num(0.05, 60.0),
    "command_age_max_s": Num(0.01, 10.0),
    "reply_timeout_s": Num(0.001, 1.0),
    "teleop_sources": Str(),
    "navigation_sources": Str(),
    "policy_sources": Str(),
    "operator_sources": Str(),
    "max_message_bytes": Num(1024, 1 << 24, integer=True),
    "max_array_elements": Num(6, 1 << 20, integer=True),
    "max_state_array_elements": Num(6, 1 << 24, integer=True),
    "sensor_sources": Str(),
    "sensor_age_max_s": Num(0.0, 10.0),
    "max_cloud_points": Num(1, 1 << 22, integer=True),
    "max_cloud_message_bytes": Num(1024, 1 << 28, integer=True),
}


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


@dataclass(frozen=True)
class ApiConfig:
    """The `[api]` table; source lists are comma-separated names (``names()`` splits them)."""

    bind: str
    request_port: int
    state_port: int
    estop_port: int
    curve: bool
    state_rate_hz: float
    lease_timeout_s: float
    lease_timeout_max_s: float
    command_age_max_s: float
    reply_timeout_s: float
    teleop_sources: str
    navigation_sources: str
    policy_sources: str
    operator_sources: str
    max_message_bytes: int
    max_array_elements: int
    max_state_array_elements: int
    sensor_sources: str
    sensor_age_max_s: float
    max_cloud_points: int
    max_cloud_message_bytes: int

    @property
    def sensors(self) -> tuple[str, ...]:
        """The sensor source names (SLAM poses and depth clouds; no lease)."""
        return _names(self.sensor_sources)

    @property
    def operators(self) -> tuple[str, ...]:
        return _names(self.operator_sources)

    def source_names(self) -> dict[str, str]:
        """Source name -> supervisor source ("teleop", "navigation", "policy")."""
        out: dict[str, str] = {}
        for kind, text in (("teleop", self.teleop_sources),
                           ("navigation", self.navigation_sources),
                           ("policy", self.policy_sources)):
            for name in _names(text):
                out.setdefault(name, kind)
        return out

    @property
    def loopback(self) -> bool:
        return self.bind in LOOPBACK


def cross_checks_api(a: ApiConfig) -> list[tuple[str, str]]:
    p: list[tuple[str, str]] = []
    kinds: dict[str, list[str]] = {}
    for kind, text in (("teleop", a.teleop_sources), ("navigation", a.navigation_sources),
                       ("policy", a.policy_sources)):
        for name in _names(text):
            kinds.setdefault(name, []).append(kind)
    for name, ks in kinds.items():
        if len(ks) > 1:
            p.append((f"api.{ks[1]}_sources", f"source {name!r} is listed as both {ks[0]} and "
                                              f"{ks[1]} (api.*_sources must not overlap)"))
    teleop = set(_names(a.teleop_sources))
    for name in a.operators:
        if name not in teleop:
            p.append(("api.operator_sources",
                      f"operator source {name!r} must be one of api.teleop_sources "
                      f"({a.teleop_sources}): an operator is never navigation or a policy"))
    if a.lease_timeout_s > a.lease_timeout_max_s:
        p.append(("api.lease_timeout_s", f"api.lease_timeout_s = {a.lease_timeout_s} must be <= "
                                         f"api.lease_timeout_max_s = {a.lease_timeout_max_s}"))
    ports = [x for x in (a.request_port, a.state_port, a.estop_port) if x]
    if len(set(ports)) != len(ports):
        p.append(("api.request_port", "api.request_port, api.state_port and api.estop_port "
                                      "must differ"))
    if a.max_cloud_message_bytes < 12 * a.max_cloud_points:
        p.append(("api.max_cloud_message_bytes",
                  f"api.max_cloud_message_bytes = {a.max_cloud_message_bytes} must hold "
                  f"api.max_cloud_points = {a.max_cloud_points} float32 points "
                  f"(>= {12 * a.max_cloud_points} bytes)"))
    if not a.loopback and not a.curve:
        p.append(("api.curve", f"api.bind = {a.bind!r} is not loopback: binding any other "
                               "address requires api.curve = true (authorized client keys)"))
    return p
