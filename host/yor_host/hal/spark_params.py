"""REV SPARK parameters: IDs, names, types, modes and defaults from REV's SparkParameters-v0.1.2.

The table is ``firmware/swerve_can/spark-parameters-v0.1.2.json``, generated once from REV's
markdown (``SparkParameters-v0.1.2.md``, kept beside it) by :func:`write_parameters_data`; a test
checks the two agree. Values travel as a u32 (``PARAMETER_WRITE.VALUE``): floats as IEEE-754
float32 bits, INT32 as two's complement, BOOL as 0/1.
"""

from __future__ import annotations

import enum
import json
import math
import re
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final

from yor_host.core.errors import ProtocolError
from yor_host.core.resources import package_path

FRAMES_SPEC_FILE: Final[str] = "spark-frames-2.0.0-dev.11.json"
PARAMETERS_FILE: Final[str] = "spark-parameters-v0.1.2.json"  # generated from the .md below
PARAMETERS_MARKDOWN_FILE: Final[str] = "SparkParameters-v0.1.2.md"


class ParameterValueError(ProtocolError):
    """An unknown parameter, or a value that cannot be packed into the parameter's type."""


def data_dir() -> Path:
    """``swerve_can/`` of the installed ``yor_firmware`` package (REV's specs, the parameter
    table, the base's SPARK settings); ResourceNotFoundError if it is not there."""
    return package_path("yor_firmware", "swerve_can")


class ParamType(enum.IntEnum):
    """Parameter types; the values are the PARAMETER_TYPE codes of PARAMETER_WRITE_RESPONSE."""

    INT32 = 1
    UINT32 = 2
    FLOAT32 = 3
    BOOL = 4


_MD_TYPES: Final[Mapping[str, ParamType]] = MappingProxyType(
    {"UINT32": ParamType.UINT32, "INT32": ParamType.INT32, "FLOAT": ParamType.FLOAT32,
     "FLOAT32": ParamType.FLOAT32, "BOOL": ParamType.BOOL}
)


@dataclass(frozen=True)
class ParameterDef:
    """One SPARK parameter. ``default`` is typed (enum defaults resolved to their ordinal)."""

    id: int
    name: str
    type: ParamType
    mode: str  # "RW" or "R"
    default: int | float | bool
    default_text: str
    enum: str | None  # the enumeration a UINT32 parameter's values come from, if the md says
    description: str

    @property
    def writable(self) -> bool:
        return self.mode == "RW"


def _md_default(text: str, ptype: ParamType, enums: Mapping[str, list[str]]) -> Any:
    if "." in text and text.split(".", 1)[0] in enums:
        enum_name, member = text.split(".", 1)
        return enums[enum_name].index(member)
    if text.lower() in ("true", "false"):
        value: Any = text.lower() == "true"
        return value if ptype is ParamType.BOOL else int(value)
    if ptype is ParamType.FLOAT32:
        return float(text)
    if ptype is ParamType.BOOL:
        return bool(int(text))
    return int(text)


def parse_parameters_markdown(text: str) -> dict[str, Any]:
    """REV's SparkParameters markdown as data: {"enums": {...}, "parameters": [...], "reserved"}.

    Enumeration values are the members' positions in the markdown's lists [unconfirmed: the md
    gives no numbers; MotorType, IdleMode, Sensor and DutyCycleMode agree with REVLib's order].
    """
    enums: dict[str, list[str]] = {}
    current: str | None = None
    params: list[dict[str, Any]] = []
    reserved: list[int] = []
    for line in text.splitlines():
        if m := re.fullmatch(r"(\w+):\s*", line):
            current = m.group(1)
            enums[current] = []
            continue
        if current is not None and (m := re.fullmatch(r"\s*\*\s+(\w+)\s*", line)):
            enums[current].append(m.group(1))
            continue
        current = None
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 6 or not cells[1].isdigit():
            continue
        name, pid, ptype_text, mode, default_text = cells[:5]
        description = "|".join(cells[5:])
        if ptype_text == "-":
            reserved.append(int(pid))
            continue
        ptype = _MD_TYPES[ptype_text]
        enum_name = default_text.split(".", 1)[0] if "." in default_text else None
        params.append(
            {
                "id": int(pid),
                "name": name,
                "type": ptype.name,
                "mode": mode,
                "default": _md_default(default_text, ptype, enums),
                "default_text": default_text,
                "enum": enum_name if enum_name in enums else None,
                "description": description,
            }
        )
    return {"enums": enums, "parameters": params, "reserved": reserved}


def _load_parameters() -> tuple[Mapping[int, ParameterDef], Mapping[str, tuple[str, ...]]]:
    with open(data_dir() / PARAMETERS_FILE, encoding="utf-8") as f:
        data = json.load(f)
    table = {
        int(p["id"]): ParameterDef(
            id=int(p["id"]),
            name=p["name"],
            type=ParamType[p["type"]],
            mode=p["mode"],
            default=p["default"],
            default_text=p["default_text"],
            enum=p["enum"],
            description=p["description"],
        )
        for p in data["parameters"]
    }
    enums = {k: tuple(v) for k, v in data["enums"].items()}
    return MappingProxyType(table), MappingProxyType(enums)


PARAMETERS, PARAMETER_ENUMS = _load_parameters()
_PARAMETER_BY_NAME: Final[Mapping[str, ParameterDef]] = MappingProxyType(
    {p.name: p for p in PARAMETERS.values()}
)


def parameter(key: int | str) -> ParameterDef:
    """A parameter by ID or by its exact name in REV's table (e.g. ``"Idle Mode"``)."""
    found = PARAMETERS.get(key) if isinstance(key, int) else _PARAMETER_BY_NAME.get(key)
    if found is None:
        raise ParameterValueError(f"unknown SPARK parameter {key!r}")
    return found


def enum_value(enum_name: str, member: str) -> int:
    """The ordinal of an enumeration member of REV's parameter list (``"IdleMode", "BRAKE"``)."""
    try:
        return PARAMETER_ENUMS[enum_name].index(member)
    except (KeyError, ValueError):
        raise ParameterValueError(
            f"{enum_name}.{member} is not in REV's enumerations {dict(PARAMETER_ENUMS)}"
        ) from None


def wire_scalar(value: object, boolean: bool, where: str,
                error: type[ValueError]) -> int | float:
    """A value as a wire field takes it (an enum member stands for its value): for a
    ``boolean`` field 0 or 1 (not a float), else an int or float (not a bool); ``error`` naming
    ``where`` otherwise. Shared by SPARK signals and parameters."""
    if isinstance(value, enum.Enum):
        value = value.value
    if boolean:
        if value not in (0, 1) or isinstance(value, float):
            raise error(f"{where}: {value!r} is not a boolean")
        return int(bool(value))
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"{where}: {value!r} is not a number")
    return value


def pack_parameter_value(param_id: int, value: object) -> int:
    """The u32 on the wire for a typed value (floats as IEEE-754 bits, INT32 two's complement)."""
    p = parameter(param_id)
    where = f"parameter {p.id} ({p.name}, {p.type.name})"
    value = wire_scalar(value, p.type is ParamType.BOOL, where, ParameterValueError)
    if p.type is ParamType.BOOL:
        return int(value)
    if p.type is ParamType.FLOAT32:
        if not math.isfinite(value):
            raise ParameterValueError(f"{where}: {value!r} refused (NaN/inf)")
        try:
            return int.from_bytes(struct.pack("<f", float(value)), "little")
        except OverflowError:
            raise ParameterValueError(f"{where}: {value!r} outside the float32 range") from None
    if isinstance(value, float):
        if not value.is_integer():
            raise ParameterValueError(f"{where}: {value!r} is not an integer")
        value = int(value)
    lo, hi = (0, 0xFFFFFFFF) if p.type is ParamType.UINT32 else (-(1 << 31), (1 << 31) - 1)
    if not lo <= value <= hi:
        raise ParameterValueError(f"{where}: {value!r} outside {lo}..{hi}")
    return value & 0xFFFFFFFF


def unpack_parameter_value(param_id: int, raw: int) -> int | float | bool:
    """The typed value of a parameter's u32 raw bits."""
    p = parameter(param_id)
    if not 0 <= raw <= 0xFFFFFFFF:
        raise ParameterValueError(f"parameter {p.id} ({p.name}): raw {raw!r} is not a u32")
    if p.type is ParamType.BOOL:
        return bool(raw)
    if p.type is ParamType.FLOAT32:
        value: float = struct.unpack("<f", raw.to_bytes(4, "little"))[0]
        return value
    if p.type is ParamType.INT32 and raw >> 31:
        return raw - (1 << 32)
    return raw


def write_parameters_data(markdown: Path | None = None, out: Path | None = None) -> Path:
    """Regenerate the parameters JSON from REV's markdown (run once per REV release)."""
    src = markdown or data_dir() / PARAMETERS_MARKDOWN_FILE
    dst = out or data_dir() / PARAMETERS_FILE
    data = parse_parameters_markdown(src.read_text(encoding="utf-8"))

    def dump(obj: object) -> str:
        return json.dumps(obj, ensure_ascii=False)

    lines = ["{", f' "source": {dump(src.name)},', ' "enums": {']
    lines += [f"  {dump(k)}: {dump(v)}," for k, v in data["enums"].items()]
    lines[-1] = lines[-1].rstrip(",")
    lines += [" },", ' "parameters": [']
    lines += [f"  {dump(p)}," for p in data["parameters"]]
    lines[-1] = lines[-1].rstrip(",")
    lines += [" ],", f' "reserved": {dump(data["reserved"])}', "}"]
    dst.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return dst
