"""A small pymavlink vehicle for testing ``vsbot gcs`` before the firmware's MAVLink side exists.

It behaves as docs/mavlink.md describes the real one (GENERIC autopilot, GROUND_ROVER, sysid 1 / compid 1,
PX4-layout custom_mode from protocol.modes, REAL32 params from protocol.params, missions via
MISSION_REQUEST_INT, seq 0 = first item) but has no robot: MISSION_START "completes" the mission after
``mission_duration_s``. Arming is refused (DENIED + STATUSTEXT "PreArm: ...") while no mission is stored,
unless forced. It listens on TCP, one client at a time, in a background thread.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from protocol import modes, params

ORIGIN_LAT_E7 = round(params.float32(params.spec("ORIG_LAT").default) * 1e7)
ORIGIN_LON_E7 = round(params.float32(params.spec("ORIG_LON").default) * 1e7)
ORIGIN_ALT_MM = round(params.spec("ORIG_ALT").default * 1e3)
SUPPORTED_FRAMES = {0, 1, 2, 3, 5, 6, 7, 10, 11}
TELEMETRY_PERIOD_S = 0.2


class FakeVehicle:
    def __init__(
        self, mission_duration_s: float = 0.6, streams: bool = True, late_replies_s: dict[str, float] | None = None
    ) -> None:
        """``streams`` False: only HEARTBEATs come unasked, the rest only on MAV_CMD_REQUEST_MESSAGE.
        ``late_replies_s``: message name -> seconds by which its requested copy comes after the ACK (a
        vehicle that answers requests out of order)."""
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(4)
        self.port = self.server.getsockname()[1]
        self.url = f"tcp:127.0.0.1:{self.port}"
        self.mission_duration_s = mission_duration_s
        self.mode = modes.HOLD
        self.armed = False
        self.mission: list = []
        self.mission_state = 1  # NO_MISSION
        self.mission_seq = 0
        self.mission_end_s: float | None = None
        self.params = params.defaults("wmr")
        self.received: list = []  # every message from the GCS, for assertions
        self.streams = streams
        self.late_replies_s = late_replies_s or {}
        self._late: list[tuple[float, object]] = []  # (due, message) of requests answered late
        self._upload: dict | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def start(self) -> FakeVehicle:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.server.close()

    # -- plumbing ------------------------------------------------------------------------------------

    def _serve(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.server], [], [], 0.1)
            if not ready:
                continue
            conn, _ = self.server.accept()
            try:
                self._session(conn)
            except OSError:
                pass  # the GCS closed the link while we were answering: wait for the next one
            finally:
                conn.close()

    def _session(self, conn: socket.socket) -> None:
        self.conn = conn
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        next_telemetry = 0.0
        while not self._stop.is_set():
            ready, _, _ = select.select([conn], [], [], 0.05)
            if ready:
                try:
                    data = conn.recv(4096)
                except OSError:
                    return
                if not data:
                    return
                for msg in self.mav.parse_buffer(data) or []:
                    if msg.get_type() != "BAD_DATA":
                        self.received.append(msg)
                        self._handle(msg)
            now = time.monotonic()
            if self.mission_end_s is not None and now >= self.mission_end_s:
                self.mission_end_s = None
                self.mission_state, self.mission_seq, self.mode = 5, len(self.mission) - 1, modes.HOLD
                self._text("Mission complete")
            for due, reply in [item for item in self._late if now >= item[0]]:
                self._late.remove((due, reply))
                self._send(reply)
            if now >= next_telemetry:
                next_telemetry = now + TELEMETRY_PERIOD_S
                try:
                    self._telemetry()
                except OSError:
                    return

    def _send(self, msg) -> None:
        self.conn.sendall(msg.pack(self.mav))

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        self._send(mavlink.MAVLink_statustext_message(severity, text.encode()))

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self._send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_GENERIC, base, self.mode.custom_mode, state, 3
            )
        )

    def _messages(self) -> dict[str, object]:
        """What the fake reports, by message name (streamed, and sent when requested)."""
        return {
            "LOCAL_POSITION_NED": mavlink.MAVLink_local_position_ned_message(0, 0.25, 1.5, 0, 0.1, 0.0, 0),
            "ATTITUDE": mavlink.MAVLink_attitude_message(0, 0, 0, math.pi / 2, 0, 0, 0),  # yaw east: theta 0
            "GLOBAL_POSITION_INT": mavlink.MAVLink_global_position_int_message(
                0, ORIGIN_LAT_E7, ORIGIN_LON_E7, ORIGIN_ALT_MM, 0, 0, 0, 0, 9000
            ),
            "MISSION_CURRENT": mavlink.MAVLink_mission_current_message(
                self.mission_seq, len(self.mission), self.mission_state, 0
            ),
            "SYS_STATUS": mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0),
            "NAV_CONTROLLER_OUTPUT": mavlink.MAVLink_nav_controller_output_message(0, 0, 90, 88, 3, 0, 0, 0.012),
            "ACTUATOR_OUTPUT_STATUS": mavlink.MAVLink_actuator_output_status_message(0, 2, [0.5, -0.25] + [0.0] * 30),
            "SERVO_OUTPUT_RAW": mavlink.MAVLink_servo_output_raw_message(0, 0, 1550, 1475, 0, 0, 0, 0, 0, 0),
            "HOME_POSITION": mavlink.MAVLink_home_position_message(
                ORIGIN_LAT_E7, ORIGIN_LON_E7, ORIGIN_ALT_MM, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
            ),
        }

    def _telemetry(self) -> None:
        self._heartbeat()
        if self.streams:
            for msg in self._messages().values():
                self._send(msg)

    def _ack(self, msg, result: int) -> None:
        self._send(
            mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _mission_ack(self, msg, result: int) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, 0))

    # -- services --------------------------------------------------------------------------------------

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg)

    def _on_command_long(self, msg) -> None:
        if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1:
                if not self.mission and msg.param2 != 21196:
                    self._text("PreArm: no mission stored: upload one first")
                    self._ack(msg, mavlink.MAV_RESULT_DENIED)
                    return
                self.armed = True
            else:
                self.armed = False
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            self._heartbeat()
        elif msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            try:
                mode = modes.decode_set_mode(msg.param1, msg.param2, msg.param3)
            except modes.ModeError as error:
                self._text(str(error)[:50])
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
                return
            if mode.requires_mission and not self.mission:
                self._text("Mission mode needs a mission")
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
                return
            self.mode = mode
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            self._heartbeat()
        elif msg.command == mavlink.MAV_CMD_MISSION_START:
            if not self.armed:
                self._text("Mission start refused: arm first")
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
                return
            self.mode, self.mission_state, self.mission_seq = modes.MISSION, 3, int(msg.param1)
            self.mission_end_s = time.monotonic() + self.mission_duration_s
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        elif msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            self._on_request_message(msg)
        elif msg.command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            self.mission_seq = int(msg.param1)
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        else:
            self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)

    def _on_request_message(self, msg) -> None:
        name = mavlink.mavlink_map[int(msg.param1)].msgname if int(msg.param1) in mavlink.mavlink_map else None
        reply = self._messages().get(name)
        if reply is None:
            self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        if name in self.late_replies_s:
            self._late.append((time.monotonic() + self.late_replies_s[name], reply))
        else:
            self._send(reply)

    def _request(self, seq: int) -> None:
        up = self._upload
        self._send(mavlink.MAVLink_mission_request_int_message(up["sysid"], up["compid"], seq, 0))

    def _on_mission_count(self, msg) -> None:
        if msg.count == 0:
            self.mission, self.mission_state = [], 1
            self._mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED)
            return
        self._upload = {"count": msg.count, "items": [], "sysid": msg.get_srcSystem(), "compid": msg.get_srcComponent()}
        self._request(0)

    def _on_mission_item_int(self, msg) -> None:
        up = self._upload
        if up is None or msg.seq != len(up["items"]):
            return
        if msg.frame not in SUPPORTED_FRAMES:
            self._upload = None
            self._text(f"item {msg.seq}: frame {msg.frame} not supported")
            self._mission_ack(msg, mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
            return
        up["items"].append(msg)
        if len(up["items"]) < up["count"]:
            self._request(len(up["items"]))
            return
        self.mission, self._upload = up["items"], None
        self.mission_state, self.mission_seq = 2, 0
        self._mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED)

    def _on_mission_request_list(self, msg) -> None:
        self._send(
            mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), len(self.mission), 0)
        )

    def _on_mission_request_int(self, msg) -> None:
        item = self.mission[msg.seq]
        self._send(
            mavlink.MAVLink_mission_item_int_message(
                msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, item.frame, item.command,
                int(msg.seq == self.mission_seq), item.autocontinue, item.param1, item.param2, item.param3,
                item.param4, item.x, item.y, item.z, 0,
            )
        )  # fmt: skip

    def _on_mission_clear_all(self, msg) -> None:
        self.mission, self.mission_state, self.mission_seq = [], 1, 0
        self._mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED)

    def _param_value(self, name: str) -> None:
        names = list(self.params)
        self._send(
            mavlink.MAVLink_param_value_message(
                name.encode(), self.params[name], mavlink.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)
            )
        )

    def _on_param_request_list(self, msg) -> None:
        for name in self.params:
            self._param_value(name)

    def _on_param_request_read(self, msg) -> None:
        name = msg.param_id
        if msg.param_index >= 0:
            name = list(self.params)[msg.param_index]
        if name not in self.params:
            self._send(
                mavlink.MAVLink_param_error_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), name.encode(), -1,
                    mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST,
                )
            )  # fmt: skip
            return
        self._param_value(name)

    def _on_param_set(self, msg) -> None:
        name = msg.param_id
        if name not in self.params:
            self._send(
                mavlink.MAVLink_param_error_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), name.encode(), -1,
                    mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST,
                )
            )  # fmt: skip
            return
        try:
            self.params[name] = params.check_value(params.spec(name), msg.param_value)
        except params.ParamError as error:
            self._text(str(error)[:50])
        self._param_value(name)
