"""What the ground station knows about the vehicle, from the last message of each type: a plain snapshot.

Frames: MAVLink's LOCAL_POSITION_NED (x north, y east) is turned into the world frame ENU of
``protocol.geo`` (x east, y north, theta CCW from east), so the numbers match the firmware's and the
plant's logs. Wheel outputs as ``protocol.wheel_outputs`` defines them: ACTUATOR_OUTPUT_STATUS gives each
wheel's torque as a fraction of the torque limit (left, right); SERVO_OUTPUT_RAW servo1/servo2 the same as
pseudo-PWM microseconds.
"""

from __future__ import annotations

import math
from typing import Any

from groundstation.connection import VehicleLink, mavlink, short_enum_name
from protocol import wheel_outputs
from protocol.geo import theta_of_yaw
from protocol.modes import mode_by_custom_mode

MISSION_STATE_COMPLETE = mavlink.MISSION_STATE_COMPLETE


def mode_name(custom_mode: int) -> str:
    """The vsbot name of a HEARTBEAT custom_mode (protocol.modes), or its hex value."""
    mode = mode_by_custom_mode(custom_mode)
    return mode.name if mode is not None else f"custom_mode 0x{custom_mode:08x}"


def is_armed(heartbeat) -> bool:
    return bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def _wrap_rad(angle: float) -> float:
    # + 0.0 turns -0.0 into 0.0, so a robot heading east does not show "-0.0 deg".
    return math.atan2(math.sin(angle), math.cos(angle)) + 0.0


def snapshot(link: VehicleLink, recent_texts: int = 5) -> dict[str, Any]:
    """A JSON-ready dict of the vehicle's state; absent telemetry is None."""
    latest = link.latest
    hb = link.heartbeat
    out: dict[str, Any] = {
        "connection": link.url,
        "sysid": link.target_system,
        "compid": link.vehicle_compid,
        "autopilot": short_enum_name("MAV_AUTOPILOT", hb.autopilot) if hb else None,
        "type": short_enum_name("MAV_TYPE", hb.type) if hb else None,
        "mode": mode_name(hb.custom_mode) if hb else None,
        "custom_mode": hb.custom_mode if hb else None,
        "armed": is_armed(hb) if hb else None,
        "system_status": short_enum_name("MAV_STATE", hb.system_status) if hb else None,
    }
    local = latest.get("LOCAL_POSITION_NED")
    attitude = latest.get("ATTITUDE")
    out["pose"] = None
    if local is not None:
        out["pose"] = {
            "x_east_m": local.y,
            "y_north_m": local.x,
            "theta_rad": _wrap_rad(theta_of_yaw(attitude.yaw)) if attitude is not None else None,
            "v_east_mps": local.vy,
            "v_north_mps": local.vx,
        }
    gpos = latest.get("GLOBAL_POSITION_INT")
    out["position"] = (
        {"lat_deg": gpos.lat / 1e7, "lon_deg": gpos.lon / 1e7, "alt_m": gpos.alt / 1e3} if gpos is not None else None
    )
    home = latest.get("HOME_POSITION")
    out["home"] = (
        {
            "lat_deg": home.latitude / 1e7,
            "lon_deg": home.longitude / 1e7,
            "alt_m": home.altitude / 1e3,
            "x_east_m": home.y,
            "y_north_m": home.x,
        }
        if home is not None
        else None
    )
    current = latest.get("MISSION_CURRENT")
    out["mission"] = (
        {
            "current": current.seq,
            "total": current.total,
            "state": short_enum_name("MISSION_STATE", current.mission_state),
        }
        if current is not None
        else None
    )
    nav = latest.get("NAV_CONTROLLER_OUTPUT")
    out["nav"] = (
        {
            "wp_dist_m": nav.wp_dist,
            "xtrack_error_m": nav.xtrack_error,
            "nav_bearing_deg": nav.nav_bearing,
            "target_bearing_deg": nav.target_bearing,
        }
        if nav is not None
        else None
    )
    actuators = latest.get("ACTUATOR_OUTPUT_STATUS")
    servo = latest.get("SERVO_OUTPUT_RAW")
    out["outputs"] = {
        "torque_left": actuators.actuator[wheel_outputs.ACTUATOR_LEFT] if actuators is not None else None,
        "torque_right": actuators.actuator[wheel_outputs.ACTUATOR_RIGHT] if actuators is not None else None,
        "servo1_us": servo.servo1_raw if servo is not None else None,
        "servo2_us": servo.servo2_raw if servo is not None else None,
    }
    sys_status = latest.get("SYS_STATUS")
    out["battery_v"] = (
        sys_status.voltage_battery / 1e3 if sys_status is not None and sys_status.voltage_battery != 65535 else None
    )
    out["texts"] = [{"severity": short_enum_name("MAV_SEVERITY", s), "text": t} for s, t in link.texts[-recent_texts:]]
    return out
