"""The MAVLink endpoint: serves the GCS and API links in a process of its own (firmware_py.mavlink.server).

It never touches the FlightController (see bridge.py and relay.py): it answers parameters, missions, message
requests, PING and TIMESYNC itself, posts commands and setpoints to the control loop of the flight-controller
process, and streams telemetry from the newest VehicleState that loop sends. HEARTBEAT goes out at 1 Hz of wall
time whatever the sim speed; the other streams run on sim time (DEFAULT_RATES_HZ; SET_MESSAGE_INTERVAL changes
them per link), and the flight controller sends its state as often as the fastest of them needs.

Counters (`stats()`, printed in the flight-controller process's stats at exit): datagrams, valid, bad (garbage,
bad CRC, truncated), other_system (addressed to another sysid), ignored (message ids fcsim does not use),
bad_setpoint, and per link sent / send_errors.
"""

from __future__ import annotations

import math
import select
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_py.airframe import ROTOR_COUNT
from firmware_py.mavlink import telemetry
from firmware_py.mavlink.bridge import Request, VehicleState
from firmware_py.mavlink.commands import Command, CommandRouter
from firmware_py.mavlink.geo import Home
from firmware_py.mavlink.link import Address, Link, LinkConfig, mavlink
from firmware_py.mavlink.mission import MissionProtocol
from firmware_py.mavlink.mission_items import MissionItem
from firmware_py.mavlink.offboard import SetpointError, SetpointRate, decode_attitude_target, decode_setpoint
from firmware_py.mavlink.param_protocol import DurableEchoes, ParamLists, handle_param_message
from firmware_py.mavlink.params import ParamStore
from firmware_py.mavlink.relay import EndpointBridge
from firmware_py.mavlink.signing import KeyStore, Signing

S = mavlink
POLL_S = 0.002  # wall s: the longest wait between two rounds while a reply is going out (a parameter list, a
# PARAM_SET's echo, a command's deadline)
IDLE_POLL_S = 0.02  # wall s: ... otherwise (heartbeat, mission retries, the link-loss times: tens of ms); a datagram
# or a message of the flight controller (its state, 100 times a second of sim time) starts a round at once
MIN_ROUND_S = 0.0005  # wall s: the shortest time between two rounds (a flood is handled in batches)
MIN_INTERVAL_S = 0.002  # the fastest stream SET_MESSAGE_INTERVAL can ask for (the 500 Hz control loop)
STATE_PERIOD_MAX_S = 0.01  # sim s: a state at least this often keeps the slower streams' sample times regular
HEARTBEAT_PERIOD_S = 1.0
STATUSTEXT_CHUNK = 50
FTP_NAK, FTP_ERROR_FILE_NOT_FOUND = 129, 10  # MAVProxy falls back to PARAM_REQUEST_LIST at once
CAPABILITIES = (S.MAV_PROTOCOL_CAPABILITY_MISSION_INT | S.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | S.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | S.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | S.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | S.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | S.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | S.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0, release
ON_REQUEST = ("ACTUATOR_OUTPUT_STATUS", "HIGHRES_IMU", "HIL_STATE_QUATERNION")
MESSAGE_ID_MAX = 65535  # a message id fcsim can name in MESSAGE_INTERVAL (uint16)
INTERVAL_US_MAX = 2**31 - 1  # MESSAGE_INTERVAL.interval_us is an int32


def whole_number(value: float, low: int, high: int) -> int | None:
    """A command parameter as an integer within low..high, or None (NaN, infinite, fractional or outside): every
    number is checked before it is packed into a reply."""
    if not math.isfinite(value) or value != int(value) or not low <= value <= high:
        return None
    return int(value)


@dataclass(frozen=True)
class EndpointConfig:
    sysid: int
    links: tuple[LinkConfig, ...]
    home: Home
    signing_key: bytes | None = None  # --signing-key: preset, and signing on (MAV_SIGN_CFG = 1)


class MavlinkEndpoint:
    def __init__(self, config: EndpointConfig, bridge: EndpointBridge, params: ParamStore,
                 on_mission: Callable[[tuple[MissionItem, ...]], None],
                 log: Callable[[str], None] = lambda m: sys.stderr.write(m + "\n"),
                 keys: KeyStore | None = None) -> None:
        self.config = config
        self.bridge = bridge
        self.params = params
        self.watch = bridge.watch
        self.log = log
        self.keys = keys or KeyStore(None)
        self._warned: set[str] = set()
        self.signing = self._load_signing()
        self.links = [Link(c, config.sysid, self.signing, link_id=i) for i, c in enumerate(config.links)]
        self.counts: Counter[str] = Counter()
        self.rates = SetpointRate()
        self.param_lists = ParamLists(params)
        self.param_echoes = DurableEchoes(params)
        self.intervals = {link.config.name: {n: 1.0 / hz for n, hz in telemetry.DEFAULT_RATES_HZ.items()}
                          for link in self.links}
        self._due: dict[tuple[str, str], float] = {}
        self._heartbeat_due = 0.0
        self._statustext_id = 0
        self.ctx = telemetry.TelemetryContext(config.home, lambda: len(self.mission.snapshot.items))
        self.router = CommandRouter(bridge, lambda: config.home, self._ground_z, self._answer_local, self.rates.live)
        self.mission = MissionProtocol(lambda: config.home, self._send_to_peer, system_id=config.sysid,
                                       on_mission_changed=lambda snap: on_mission(snap.items),
                                       on_set_current=lambda seq: bridge.post(Request("mission_set_current", (seq,))))
        self._send_state_period()

    # --- lifecycle --------------------------------------------------------------------------------------
    def _load_signing(self) -> Signing:
        """The key and newest timestamp kept beside the parameters, or the preset key (which turns signing on)."""
        key, stamp, warnings = self.keys.load()
        for text in warnings:
            self.log(text)
        signing = Signing(key, timestamp=stamp)
        if self.config.signing_key is not None:
            signing.set_key(self.config.signing_key)
            self.params.set("MAV_SIGN_CFG", 1)
            self._save_keys(signing)
        return signing

    def _save_keys(self, signing: Signing | None = None, force: bool = True) -> None:
        try:
            self.keys.save(signing or self.signing, force=force)
        except OSError as exc:
            self._warn_once("signing file", f"Signing key not saved ({exc.strerror})")

    def close(self) -> None:
        self._save_keys()
        for link in self.links:
            link.close()

    def stats(self) -> dict[str, float]:
        out: dict[str, float] = dict(self.counts)
        out["param_list_restarts"] = self.param_lists.restarted
        if self.param_echoes.latencies_s:  # from PARAM_SET to its echo, the value on disk
            out["param_echo_ms_max"] = round(max(self.param_echoes.latencies_s) * 1e3, 2)
        for link in self.links:
            for k, v in link.counts.items():
                out[f"{link.config.name}_{k}"] = v
        return out

    def run(self, stopped: Callable[[], bool]) -> None:
        """Serve until stopped() or the flight controller closes the relay (relay.RelayClosed propagates).
        A round starts as soon as a datagram or a relay message is waiting (or after POLL_S), but at most every
        MIN_ROUND_S: a lone command is answered at once, a flood costs batches."""
        sources = [link.fileno() for link in self.links] + [self.bridge.channel.sock.fileno()]
        last = 0.0
        while not stopped() and not self.bridge.stopping:
            select.select(sources, [], [], POLL_S if self._replying() else IDLE_POLL_S)
            wait = last + MIN_ROUND_S - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            last = time.monotonic()
            try:
                self.poll()
            except (KeyboardInterrupt, ConnectionError):
                raise
            except Exception as exc:  # the endpoint must outlive any one bad message; the loop goes on
                self.counts["internal_errors"] += 1
                if self.counts["internal_errors"] <= 5:
                    self.log(f"internal error (ignored): {exc!r}")

    def _replying(self) -> bool:
        """Whether replies are going out that are paced or timed to a few ms (an idle endpoint wakes less often:
        it stood at 0.12 cores at speed 1 with a round every POLL_S)."""
        return self.param_lists.streaming or self.param_echoes.waiting or self.router.pending

    def poll(self) -> None:
        """One round: what the flight controller sent, every datagram waiting, answers, telemetry due."""
        self.bridge.pump()
        self.signing.enabled = int(self.params.get("MAV_SIGN_CFG")) == 1
        for link in self.links:
            for msg, addr in link.receive():
                self._handle(msg, link, addr)
        self.router.flush()
        self.param_lists.tick()
        self.param_echoes.tick()
        self.mission.tick()
        self._save_keys(force=False)  # the newest timestamp, every signing.PERSIST_EVERY_S
        self._send_statustexts()
        state = self.bridge.state
        now = time.monotonic()
        if now >= self._heartbeat_due:
            self._heartbeat_due = now + HEARTBEAT_PERIOD_S
            for link in self.links:
                link.send(telemetry.heartbeat(state, self.ctx))
        if state is not None:
            self._stream(state)
        self.bridge.flush()

    # --- incoming -------------------------------------------------------------------------------------------
    def _handle(self, msg: mavlink.MAVLink_message, link: Link, addr: Address) -> None:
        """Dispatch one message in isolation: an exception in its handler costs that message alone (counted in
        internal_errors, the first few logged) and a command is answered FAILED, never left unanswered."""
        try:
            self._dispatch(msg, link, addr)
        except (KeyboardInterrupt, ConnectionError):
            raise
        except Exception as exc:
            self.counts["internal_errors"] += 1
            if self.counts["internal_errors"] <= 5:
                self.log(f"internal error handling {msg.get_type()} (answered FAILED where it asks for an "
                         f"answer): {exc!r}")
            if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                link.send(S.MAVLink_command_ack_message(msg.command, S.MAV_RESULT_FAILED, 0, 0,
                                                        msg.get_srcSystem(), msg.get_srcComponent()), addr)

    def _dispatch(self, msg: mavlink.MAVLink_message, link: Link, addr: Address) -> None:
        kind = msg.get_type()
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.config.sysid):
            self.counts["other_system"] += 1
            return
        if kind == "HEARTBEAT":
            if msg.type == S.MAV_TYPE_GCS:
                self.watch.last_gcs_heartbeat_wall_s = time.monotonic()
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_component in (0, 1):
                self.router.handle(msg, link, addr)
        elif kind.startswith("PARAM_"):
            if not handle_param_message(msg, self.params, lambda m: link.send(m, addr), self._warn, self.param_lists,
                                        (link.config.name, addr), self.param_echoes):
                self.counts["ignored"] += 1
        elif kind.startswith("MISSION_"):
            if not self.mission.handle(msg, (link, addr)):
                self.counts["ignored"] += 1
        elif kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET"):
            self._setpoint(msg)
        elif kind == "PING":
            if msg.target_system == 0:
                link.send(S.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                 msg.get_srcComponent()), addr)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                link.send(S.MAVLink_timesync_message(time.monotonic_ns(), msg.ts1), addr)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            self._ftp_nak(msg, link, addr)
        elif kind == "SETUP_SIGNING":
            self._setup_signing(msg)
        else:
            self.counts["ignored"] += 1

    def _setpoint(self, msg: mavlink.MAVLink_message) -> None:
        """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (position, velocity) and SET_ATTITUDE_TARGET (attitude,
        thrust): refused ones are counted in bad_setpoint; valid ones keep the offboard stream live (entering
        OFFBOARD, COM_OF_LOSS_T)."""
        state = self.bridge.state
        if state is None:
            return
        attitude = msg.get_type() == "SET_ATTITUDE_TARGET"
        try:
            if attitude:
                target = decode_attitude_target(msg, ROTOR_COUNT * state.thrust_max_n)
                request = Request("attitude_setpoint", (target,))
            else:
                request = Request("setpoint", decode_setpoint(msg, self.config.home, state.ground_z_m))
        except SetpointError as exc:
            what = "attitude" if attitude else "setpoint"
            self.counts["bad_setpoint"] += 1
            self._warn_once(f"{what} {exc}", f"Offboard {what} refused: {exc}")
            return
        self.rates.mark()
        self.watch.last_setpoint_wall_s = time.monotonic()
        self.bridge.post(request)

    def _setup_signing(self, msg: mavlink.MAVLink_message) -> None:
        """A new key (all zeros: no key). Unsigned only while no key is set (trust on first use), afterwards only
        signed with the current key (a signed frame got here only if its signature was checked)."""
        if msg.target_system != self.config.sysid:
            self.counts["other_system"] += 1
            return
        if self.signing.key is not None and not msg._signed:
            self.counts["setup_signing_refused"] += 1
            self._warn("Signing setup refused: not signed with the current key")
            return
        key = bytes(msg.secret_key)
        self.signing.set_key(key if any(key) else None, msg.initial_timestamp)
        self.counts["setup_signing"] += 1
        self._save_keys()
        self.bridge.events.put((S.MAV_SEVERITY_NOTICE, "Signing key set" if any(key) else "Signing key removed"))

    def _ftp_nak(self, msg: mavlink.MAVLink_message, link: Link, addr: Address) -> None:
        """No MAVLink FTP here: NAK every request, so clients fall back to the parameter protocol."""
        payload = bytes(msg.payload)
        seq, session, opcode = struct.unpack_from("<HBB", payload) if len(payload) >= 4 else (0, 0, 0)
        reply = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, FTP_NAK, 1, opcode, 0, 0, 0)
        reply += bytes([FTP_ERROR_FILE_NOT_FOUND])
        reply = reply.ljust(251, b"\x00")
        link.send(S.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                           list(reply)), addr)

    def _answer_local(self, cmd: Command, link: Link, addr: Address) -> tuple[int, str] | None:
        c, p = cmd.command, cmd.params
        state = self.bridge.state
        if c == S.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = telemetry.NAMES_BY_ID.get(int(p[0])) if np.isfinite(p[0]) else None
            if name is None:
                return S.MAV_RESULT_UNSUPPORTED, ""
            table = self.intervals[link.config.name]
            if p[1] == -1:
                table.pop(name, None)
            elif p[1] == 0 or not np.isfinite(p[1]):
                rate = telemetry.DEFAULT_RATES_HZ.get(name)
                if rate is None:
                    table.pop(name, None)
                else:
                    table[name] = 1.0 / rate
            elif p[1] > 0:
                table[name] = max(p[1] * 1e-6, MIN_INTERVAL_S)
            else:
                return S.MAV_RESULT_DENIED, ""
            self._due.pop((link.config.name, name), None)
            self._send_state_period()
            return S.MAV_RESULT_ACCEPTED, ""
        if c == S.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = whole_number(p[0], 0, MESSAGE_ID_MAX)  # MESSAGE_INTERVAL.message_id is a uint16
            if msg_id is None:
                return S.MAV_RESULT_DENIED, ""
            name = telemetry.NAMES_BY_ID.get(msg_id)
            interval = self.intervals[link.config.name].get(name) if name else None
            us = -1 if interval is None else min(int(interval * 1e6), INTERVAL_US_MAX)
            if msg_id == S.MAVLINK_MSG_ID_HEARTBEAT:
                us = int(HEARTBEAT_PERIOD_S * 1e6)
            link.send(S.MAVLink_message_interval_message(msg_id, us), addr)
            return S.MAV_RESULT_ACCEPTED, ""
        if c in (S.MAV_CMD_REQUEST_MESSAGE, S.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, S.MAV_CMD_GET_HOME_POSITION):
            msg_id = {S.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: S.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                      S.MAV_CMD_GET_HOME_POSITION: S.MAVLINK_MSG_ID_HOME_POSITION}.get(c)
            if msg_id is None:
                msg_id = int(p[0]) if np.isfinite(p[0]) else -1
            known = msg_id in telemetry.NAMES_BY_ID or msg_id in (S.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                                 S.MAVLINK_MSG_ID_HEARTBEAT)
            reply = self._requested(msg_id, state)
            if reply is None:  # a message fcsim does not have, or not yet (no state, no ground truth)
                return (S.MAV_RESULT_TEMPORARILY_REJECTED if known else S.MAV_RESULT_UNSUPPORTED), ""
            link.send(reply, addr)
            return S.MAV_RESULT_ACCEPTED, ""
        return None

    def _requested(self, msg_id: int, state: VehicleState | None) -> mavlink.MAVLink_message | None:
        if msg_id == S.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            uid = 0x0FC5_0000_0000_0000 | self.config.sysid
            return S.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                       [0] * 8, 0, 0, uid, [0] * 18)
        if msg_id == S.MAVLINK_MSG_ID_HEARTBEAT:
            return telemetry.heartbeat(state, self.ctx)
        name = telemetry.NAMES_BY_ID.get(msg_id)
        if name is None or state is None:
            return None
        return telemetry.BUILDERS[name](state, self.ctx)

    # --- outgoing -------------------------------------------------------------------------------------------
    def _send_state_period(self) -> None:
        """The flight controller sends its state as often as the fastest stream of any link needs it."""
        fastest = min((i for table in self.intervals.values() for i in table.values()), default=STATE_PERIOD_MAX_S)
        self.bridge.set_state_period(max(MIN_INTERVAL_S, min(fastest, STATE_PERIOD_MAX_S)))

    def _send_to_peer(self, msg: mavlink.MAVLink_message, peer: tuple[Link, Address]) -> None:
        link, addr = peer
        link.send(msg, addr)

    def _ground_z(self) -> float:
        state = self.bridge.state
        return state.ground_z_m if state is not None else 0.0

    def _stream(self, state: VehicleState) -> None:
        t = state.time_s
        built: dict[str, S.MAVLink_message | None] = {}  # each message built once per state for every link due
        for link in self.links:
            name_of_link = link.config.name
            for name, interval in self.intervals[name_of_link].items():
                key = (name_of_link, name)
                due = self._due.get(key)
                if due is not None and t < due:
                    continue
                self._due[key] = t + interval if due is None or t - due > interval else due + interval
                if name not in built:
                    built[name] = telemetry.BUILDERS[name](state, self.ctx)
                msg = built[name]
                if msg is not None:
                    link.send(msg)  # packed per link: its own sequence number and signature
        for seq in self.bridge.take_reached():
            for link in self.links:
                link.send(S.MAVLink_mission_item_reached_message(seq))

    def _send_statustexts(self) -> None:
        for severity, text in self.bridge.take_events():
            data = text.encode()[:STATUSTEXT_CHUNK * 4]
            chunks = [data[i:i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)] or [b""]
            if len(chunks) > 1:
                self._statustext_id = self._statustext_id % 65535 + 1
            ident = self._statustext_id if len(chunks) > 1 else 0
            for i, chunk in enumerate(chunks):
                for link in self.links:
                    link.send(S.MAVLink_statustext_message(severity, chunk, ident, i))
            if len(chunks) > 1 and len(chunks[-1]) == STATUSTEXT_CHUNK:  # a full last chunk needs an end marker
                for link in self.links:
                    link.send(S.MAVLink_statustext_message(severity, b"", ident, len(chunks)))

    def _warn(self, text: str) -> None:
        self.bridge.events.put((S.MAV_SEVERITY_WARNING, text))

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned and len(self._warned) < 64:
            self._warned.add(key)
            self._warn(text)
