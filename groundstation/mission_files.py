"""Mission files: QGroundControl ``.plan`` JSON and QGC WPL 110 ``.waypoints`` text.

The in-memory form is :class:`Mission`: the items the vehicle stores (its seq 0 is the first real item,
the GENERIC personality, see docs/mavlink.md) plus an optional planned home, which is *not* a mission
item and is never uploaded.

Home and seq 0, per format:

- ``.plan``: ``mission.plannedHomePosition`` is ``[lat_deg, lon_deg, alt_m]``; ``mission.items[i]`` is the
  vehicle's seq ``i``. QGroundControl's generic plugin does the same (it does not upload home).
- ``.waypoints``: by the WPL convention line 0 (seq 0) is home. The reader keeps line 0 as the home and
  makes line ``k`` (k >= 1) the vehicle's seq ``k - 1``; the writer writes home as line 0 (frame 0,
  command 16, current 1, as QGroundControl exports it). MAVProxy's ``wp load`` uploads line 0 as a normal
  item, so a vsbot file loaded there adds a first waypoint at home.

Values are kept as the wire carries them, so that file -> upload -> download -> file is the identity:
latitude/longitude of global frames are whole multiples of 1e-7 degrees (MISSION_ITEM_INT x/y are
``int(deg * 1e7)``), x/y of local frames whole multiples of 1e-4 m (``int(m * 1e4)``, devguide
services/mission.md), x/y of MAV_FRAME_MISSION whole numbers (sent unscaled), and param1..4 and z are
float32. The writers print the shortest text that reads back to the same value.

Every problem in a file is a :class:`MissionFileError` whose message names the file, the line or item
and what is wrong, on one line.
"""

from __future__ import annotations

import json
import math
import os
import stat
import struct
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

MAV_CMD_NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
MAV_FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL

# Frames whose x/y are latitude/longitude (degrees, 1e7 on the wire) -- the *_INT variants included,
# since QGroundControl and MAVProxy send the non-INT numbers inside MISSION_ITEM_INT.
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
# Frames whose x/y are metres (1e4 on the wire): LOCAL_NED (from the origin), LOCAL_OFFSET_NED (from home);
# the vsbot vehicle supports these two (LOCAL_FRD/FLU would need the vehicle's attitude at upload).
LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED})
# MAV_FRAME_MISSION: x/y are plain params 5/6 carried as int32 without scaling (DO_/CONDITION_ items).
MISSION_FRAME = mavlink.MAV_FRAME_MISSION
SUPPORTED_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES | {MISSION_FRAME}

GLOBAL_SCALE = 1e7
LOCAL_SCALE = 1e4
_INT32_MAX = 2**31 - 1

# Written into .plan files for QGroundControl.
PLAN_FIRMWARE_TYPE = mavlink.MAV_AUTOPILOT_GENERIC
PLAN_VEHICLE_TYPE = mavlink.MAV_TYPE_GROUND_ROVER

WPL_HEADER = "QGC WPL 110"

# Limits of what is read, so that no file makes the reader fail other than with one line: MISSION_COUNT is
# a uint16; a .plan item as QGroundControl (and plan_text) writes it is about 420 bytes, a .waypoints line
# 45, so 32 MiB holds the most items a vehicle can be sent; a .plan nests 5 levels deep (complex items a few
# more).
MAX_ITEMS = 65535
MAX_FILE_BYTES = 32 * 1024 * 1024
MAX_JSON_DEPTH = 32


class MissionFileError(ValueError):
    """A mission file that cannot be read or written; the message is one line naming file, place, problem."""


def float32(value: float) -> float:
    """The value as a REAL32 field carries it (NaN stays NaN, the canonical NaN object)."""
    if math.isnan(value):
        return math.nan
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _canonical_nan(value: float) -> float:
    # One NaN object everywhere, so that dataclass equality (tuple compare, identity first) holds for NaNs.
    return math.nan if math.isnan(value) else value


@dataclass(frozen=True)
class MissionItem:
    """One stored mission item, as in MISSION_ITEM_INT.

    ``x``/``y``: latitude/longitude in degrees for global frames (0, 3, 5, 6, 10, 11); x/y in metres for
    local frames (1, 7; x north, y east); plain numbers (param5/param6) for
    MAV_FRAME_MISSION (2). ``z``: altitude in metres (global), metres down (LOCAL_NED) or param7.
    ``param1..param4`` may be NaN ("unset", as the spec allows); x, y and z may not.
    """

    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True

    def wire_xy(self) -> tuple[int, int]:
        """x and y as MISSION_ITEM_INT's int32 fields."""
        scale = _scale(self.frame)
        return round(self.x * scale), round(self.y * scale)

    @classmethod
    def from_wire(
        cls,
        command: int,
        frame: int,
        params: tuple[float, float, float, float],
        x_int: int,
        y_int: int,
        z: float,
        autocontinue: bool,
    ) -> MissionItem:
        """The item a MISSION_ITEM_INT carries (x/y scaled back to degrees or metres)."""
        scale = _scale(frame) if frame in SUPPORTED_FRAMES else 1.0
        p1, p2, p3, p4 = (_canonical_nan(float32(p)) for p in params)
        return cls(
            int(command), int(frame), p1, p2, p3, p4, _unscale(x_int, scale), _unscale(y_int, scale),
            float32(z), bool(autocontinue),
        )  # fmt: skip

    @property
    def params7(self) -> tuple[float, ...]:
        return (self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z)


@dataclass(frozen=True)
class Home:
    """A planned home: WGS84 degrees and metres AMSL (as HOME_POSITION: 1e-7 degrees, millimetres)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    @classmethod
    def quantized(cls, lat_deg: float, lon_deg: float, alt_m: float) -> Home:
        return cls(round(lat_deg * 1e7) / 1e7, round(lon_deg * 1e7) / 1e7, round(alt_m * 1e3) / 1e3)


@dataclass(frozen=True)
class Mission:
    """A mission as the vehicle stores it (``items[0]`` is seq 0) and the planned home (not uploaded)."""

    items: tuple[MissionItem, ...] = field(default_factory=tuple)
    home: Home | None = None


def _scale(frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return GLOBAL_SCALE
    if frame in LOCAL_FRAMES:
        return LOCAL_SCALE
    return 1.0


def _unscale(value_int: int, scale: float) -> float:
    return value_int / scale if scale != 1.0 else float(value_int)


# ------------------------------------------------------------------------------------------ checking


def checked_item(
    where: str,
    command: object,
    frame: object,
    params: list,
    autocontinue: object,
) -> MissionItem:
    """A :class:`MissionItem` from loosely typed file values, quantized as the wire will carry it.

    ``where`` starts every error message (``"plan.plan: item 3"``); ``params`` are the 7 values with
    ``None`` or NaN for "unset".
    """
    command_i = _whole(where, "command", command, 0, 65535)
    frame_i = _whole(where, "frame", frame, 0, 255)
    if frame_i not in SUPPORTED_FRAMES:
        raise MissionFileError(
            f"{where}: frame {frame_i} is not supported; use a global frame (0, 3, 5, 6, 10, 11), "
            "a local one (1, 7) or MAV_FRAME_MISSION (2)"
        )
    if not isinstance(autocontinue, bool) and autocontinue not in (0, 1):
        raise MissionFileError(f"{where}: autoContinue must be true/false or 1/0, not {autocontinue!r}")
    values: list[float] = []
    for i, value in enumerate(params):
        if value is None:
            values.append(math.nan)
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise MissionFileError(f"{where}: param{i + 1} must be a number or null, not {value!r}")
        if math.isinf(value):
            raise MissionFileError(f"{where}: param{i + 1} is infinite")
        values.append(float(value))
    p1, p2, p3, p4, x, y, z = values
    names = _xyz_names(frame_i)
    for value, name in ((x, names[0]), (y, names[1]), (z, names[2])):
        if math.isnan(value):
            raise MissionFileError(f"{where}: {name} is NaN/null; frame {frame_i} needs a finite number there")
    if frame_i in GLOBAL_FRAMES:
        if not -90.0 <= x <= 90.0:
            raise MissionFileError(f"{where}: latitude {x:g} is outside [-90, 90] degrees")
        if not -180.0 <= y <= 180.0:
            raise MissionFileError(f"{where}: longitude {y:g} is outside [-180, 180] degrees")
    scale = _scale(frame_i)
    if frame_i == MISSION_FRAME:
        for value, name in ((x, names[0]), (y, names[1])):
            if value != round(value):
                raise MissionFileError(f"{where}: {name} must be a whole number in frame 2 (sent as int32)")
    for value, name in ((x, names[0]), (y, names[1])):
        if abs(round(value * scale)) > _INT32_MAX:
            raise MissionFileError(f"{where}: {name} {value:g} does not fit MISSION_ITEM_INT's int32")
    for value, name in ((p1, "param1"), (p2, "param2"), (p3, "param3"), (p4, "param4"), (z, names[2])):
        if math.isfinite(value) and math.isinf(float32(value)):
            raise MissionFileError(f"{where}: {name} {value:g} is too large for a float32")
    return MissionItem.from_wire(
        command_i, frame_i, (p1, p2, p3, p4), round(x * scale), round(y * scale), z, bool(autocontinue)
    )


def _xyz_names(frame: int) -> tuple[str, str, str]:
    if frame in GLOBAL_FRAMES:
        return "latitude (param5)", "longitude (param6)", "altitude (param7)"
    if frame in LOCAL_FRAMES:
        return "x (param5)", "y (param6)", "z (param7)"
    return "param5", "param6", "param7"


def _whole(where: str, name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value != int(value):
        raise MissionFileError(f"{where}: {name} must be a whole number, not {value!r}")
    if not lo <= int(value) <= hi:
        raise MissionFileError(f"{where}: {name} {int(value)} is outside [{lo}, {hi}]")
    return int(value)


def _checked_home(where: str, lat: object, lon: object, alt: object) -> Home:
    values = []
    for value, name in ((lat, "latitude"), (lon, "longitude"), (alt, "altitude")):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise MissionFileError(f"{where}: home {name} must be a finite number, not {value!r}")
        values.append(float(value))
    if not -90.0 <= values[0] <= 90.0 or not -180.0 <= values[1] <= 180.0:
        raise MissionFileError(f"{where}: home ({values[0]:g}, {values[1]:g}) is not a latitude/longitude")
    return Home.quantized(*values)


# ------------------------------------------------------------------------------------------ number text


def _number_text(value: float, digits: int = 9) -> str:
    """The shortest text that reads back to ``value`` as a float32 (``digits`` 9 always suffices)."""
    if math.isnan(value):
        return "nan"
    if value == round(value) and abs(value) < 1e15:
        return str(int(value))
    target = float32(value)
    for precision in range(1, digits + 1):
        text = f"{value:.{precision}g}"
        if float32(float(text)) == target:
            return text
    return repr(value)


def _json_number(value: float) -> float | int | None:
    """A float32 value for JSON: null for NaN, an int when whole, else the shortest float32 decimal."""
    if math.isnan(value):
        return None
    if value == round(value) and abs(value) < 1e15:
        return int(value)
    return float(_number_text(value))


def _json_coordinate(value: float) -> float | int:
    """A scaled coordinate (a multiple of 1e-7 or 1e-4): Python's shortest repr reads back exactly."""
    return int(value) if value == round(value) else value


def _exact_text(value: float) -> str:
    """A double's shortest exact text (for values already quantized to a few decimals)."""
    return str(int(value)) if value == round(value) and abs(value) < 1e15 else repr(value)


def _xy_text(value: float, frame: int) -> str:
    if frame in GLOBAL_FRAMES:
        return f"{value:.7f}"
    if frame in LOCAL_FRAMES:
        return f"{value:.4f}"
    return str(int(value))


def _read_text(path: Path) -> str:
    """The file's text, or MissionFileError naming the file and why it cannot be read (not a regular file,
    larger than MAX_FILE_BYTES, not UTF-8)."""
    name = str(path)
    try:
        with path.open("rb") as file:
            info = os.fstat(file.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise MissionFileError(f"{name}: not a regular file")
            data = file.read(MAX_FILE_BYTES + 1) if info.st_size <= MAX_FILE_BYTES else b""
    except OSError as error:
        raise MissionFileError(f"{name}: cannot read: {error.strerror or error}") from None
    if info.st_size > MAX_FILE_BYTES or len(data) > MAX_FILE_BYTES:
        raise MissionFileError(f"{name}: larger than {MAX_FILE_BYTES >> 20} MiB: not a mission file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise MissionFileError(f"{name}: not a UTF-8 text file") from None


# ------------------------------------------------------------------------------------------ .plan


def read_plan(path: Path) -> Mission:
    """Read a QGroundControl ``.plan`` file (fileType Plan, SimpleItem items only)."""
    return parse_plan(_read_text(path), str(path))


def _reject_constant(token: str) -> float:
    raise MissionFileError(f"{token} is not JSON; write null for an unset parameter")


def _json_depth_exceeds(doc: object, limit: int) -> bool:
    """Whether ``doc`` nests lists and objects more than ``limit`` levels deep (walked without recursion)."""
    level = [doc]
    for _ in range(limit):
        level = [c for v in level if isinstance(v, list | dict) for c in (v.values() if isinstance(v, dict) else v)]
        if not level:
            return False
    return any(isinstance(v, list | dict) for v in level)


def parse_plan(text: str, name: str = "<plan>") -> Mission:
    too_deep = MissionFileError(f"{name}: JSON nested more than {MAX_JSON_DEPTH} levels deep: not a .plan file")
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except MissionFileError as error:
        raise MissionFileError(f"{name}: {error}") from None
    except json.JSONDecodeError as error:
        raise MissionFileError(f"{name}: line {error.lineno}: not valid JSON ({error.msg})") from None
    except RecursionError:  # deeper than the interpreter's recursion limit, far beyond MAX_JSON_DEPTH
        raise too_deep from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        found = doc.get("fileType") if isinstance(doc, dict) else type(doc).__name__
        raise MissionFileError(f"{name}: fileType is {found!r}, not 'Plan': is this a QGroundControl .plan file?")
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise MissionFileError(f"{name}: no 'mission' object")
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise MissionFileError(f"{name}: mission.items must be a list")
    if len(raw_items) > MAX_ITEMS:
        raise MissionFileError(f"{name}: {len(raw_items)} items, more than a mission can have ({MAX_ITEMS})")
    if _json_depth_exceeds(doc, MAX_JSON_DEPTH):  # after the count: the walk visits every value
        raise too_deep
    items = []
    for index, raw in enumerate(raw_items):
        where = f"{name}: item {index}"
        if not isinstance(raw, dict):
            raise MissionFileError(f"{where}: not an object")
        if raw.get("type") != "SimpleItem":
            raise MissionFileError(
                f"{where}: type {raw.get('type')!r} is not supported, only SimpleItem "
                "(convert complex items such as surveys to waypoints in QGroundControl first)"
            )
        for key in ("command", "frame", "params"):
            if key not in raw:
                raise MissionFileError(f"{where}: missing {key!r}")
        params = raw["params"]
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}: params must be a list of 7 numbers or nulls")
        items.append(checked_item(where, raw["command"], raw["frame"], params, raw.get("autoContinue", True)))
    home = None
    planned = mission.get("plannedHomePosition")
    if planned is not None:
        if not isinstance(planned, list) or len(planned) != 3:
            raise MissionFileError(f"{name}: mission.plannedHomePosition must be [lat, lon, alt]")
        home = _checked_home(f"{name}: plannedHomePosition", *planned)
    return Mission(tuple(items), home)


def plan_text(mission: Mission) -> str:
    """The ``.plan`` JSON of ``mission`` (keys sorted and 4-space indented, as QGroundControl writes)."""
    home = mission.home or _fallback_home(mission)
    items = [
        {
            "autoContinue": item.autocontinue,
            "command": item.command,
            "doJumpId": seq + 1,  # QGroundControl numbers items from 1 in its files
            "frame": item.frame,
            "params": [_json_number(p) for p in item.params7[:4]]
            + [_json_coordinate(item.x), _json_coordinate(item.y), _json_number(item.z)],
            "type": "SimpleItem",
        }
        for seq, item in enumerate(mission.items)
    ]
    doc = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "vsbot",
        "mission": {
            "cruiseSpeed": 0.4,
            "firmwareType": PLAN_FIRMWARE_TYPE,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 0.4,
            "items": items,
            "plannedHomePosition": [
                _json_coordinate(home.lat_deg),
                _json_coordinate(home.lon_deg),
                _json_coordinate(home.alt_m),
            ],
            "vehicleType": PLAN_VEHICLE_TYPE,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n"


def _fallback_home(mission: Mission) -> Home:
    """Home for a file when none is known: the first global item's position (QGC needs one), else 0/0/0."""
    for item in mission.items:
        if item.frame in GLOBAL_FRAMES:
            return Home(item.x, item.y, 0.0)
    return Home(0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------------ .waypoints


def read_waypoints(path: Path) -> Mission:
    """Read a QGC WPL 110 file; line 0 is home, line k >= 1 is the vehicle's seq k - 1."""
    return parse_waypoints(_read_text(path), str(path))


def _wpl_number(where: str, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MissionFileError(f"{where}: {column} {text!r} is not a number") from None
    return value


def parse_waypoints(text: str, name: str = "<waypoints>") -> Mission:
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise MissionFileError(f"{name}: line 1: expected the header {WPL_HEADER!r}, found {first!r}")
    if len(lines) > MAX_ITEMS + 2:  # the header and home
        raise MissionFileError(f"{name}: {len(lines)} lines, more than a mission can have ({MAX_ITEMS} items)")
    home: Home | None = None
    items: list[MissionItem] = []
    expected_seq = 0
    for line_no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        where = f"{name}: line {line_no}"
        fields = line.split("\t") if "\t" in line else line.split()
        if len(fields) != 12:
            raise MissionFileError(
                f"{where}: {len(fields)} columns, expected 12 "
                "(seq current frame command p1 p2 p3 p4 x y z autocontinue)"
            )
        seq = _wpl_number(where, "seq", fields[0])
        if seq != expected_seq:
            raise MissionFileError(
                f"{where}: seq {fields[0]}, expected {expected_seq} (lines must be numbered 0, 1, ...)"
            )
        current = _wpl_number(where, "current", fields[1])
        if current not in (0, 1):
            raise MissionFileError(f"{where}: current must be 0 or 1, not {fields[1]!r}")
        frame = _wpl_number(where, "frame", fields[2])
        command = _wpl_number(where, "command", fields[3])
        params = [_wpl_number(where, f"param{i + 1}", fields[4 + i]) for i in range(7)]
        autocontinue = _wpl_number(where, "autocontinue", fields[11])
        if expected_seq == 0:
            # Line 0 is home by the WPL convention: only its position matters.
            home = _checked_home(where, params[4], params[5], params[6])
        else:
            items.append(checked_item(where, command, frame, params, autocontinue))
        expected_seq += 1
    if home is None:
        raise MissionFileError(f"{name}: no home line (line 2, seq 0); the WPL convention puts home there")
    return Mission(tuple(items), home)


def waypoints_text(mission: Mission) -> str:
    """QGC WPL 110 text: home as line 0, then the vehicle's seq 0.. as lines 1.., tab separated."""
    home = mission.home or _fallback_home(mission)
    rows = [WPL_HEADER]
    rows.append(
        "\t".join(
            [
                *("0", "1", str(MAV_FRAME_GLOBAL), str(MAV_CMD_NAV_WAYPOINT), "0", "0", "0", "0"),
                *(f"{home.lat_deg:.7f}", f"{home.lon_deg:.7f}", _exact_text(home.alt_m), "1"),
            ]
        )
    )
    for seq, item in enumerate(mission.items, start=1):
        rows.append(
            "\t".join(
                [str(seq), "0", str(item.frame), str(item.command)]
                + [_number_text(p) for p in item.params7[:4]]
                + [_xy_text(item.x, item.frame), _xy_text(item.y, item.frame), _number_text(item.z)]
                + ["1" if item.autocontinue else "0"]
            )
        )
    return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------------------------ by extension

FORMATS = {".plan": (read_plan, plan_text), ".waypoints": (read_waypoints, waypoints_text)}


def _format(path: Path):
    found = FORMATS.get(path.suffix.lower())
    if found is None:
        raise MissionFileError(f"{path}: unknown mission file type {path.suffix!r}: use .plan or .waypoints")
    return found


def read_mission(path: Path) -> Mission:
    """Read a ``.plan`` or ``.waypoints`` file, chosen by extension."""
    reader, _ = _format(path)
    return reader(path)


def mission_text(mission: Mission, path: Path) -> str:
    _, writer = _format(path)
    return writer(mission)


def write_mission(mission: Mission, path: Path) -> None:
    """Write ``mission`` to ``path`` in the format its extension names (atomically: temp file + rename)."""
    text = mission_text(mission, path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        raise MissionFileError(f"{path}: cannot write: {error.strerror or error}") from None
