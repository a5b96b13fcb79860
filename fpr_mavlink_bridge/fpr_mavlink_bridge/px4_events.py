"""PX4's events (MAVLink EVENT, id 410) decoded without a dialect that knows them.

PX4 reports its reasons (a refused arm, a failsafe, a failed arming check) as EVENT messages; it
sends STATUSTEXT only on a link that has seen a GCS HEARTBEAT (MAV_TYPE_GCS), which the relay is
not. The pinned pymavlink has no EVENT, so its parser hands these frames over as MAVLink_unknown
with the raw frame; this module reads the frame header and payload itself and turns the event id
into text with the metadata PX4 ships (`etc/extras/all_events.json.xz`, libevents format 2).

EVENT payload on the wire (fields sorted by size, trailing zeros cut by MAVLink 2): id u32,
event_time_boot_ms u32, sequence u16, destination_component u8, destination_system u8,
log_levels u8 (low nibble: external level, 0 emergency .. 7 debug, as MAV_SEVERITY),
arguments u8[40]. The event id is (component << 24) | sub id; component 1 is PX4.
"""

from __future__ import annotations

import json
import lzma
import re
import struct
from dataclasses import dataclass
from pathlib import Path

MSG_ID_EVENT = 410
MSG_ID_CURRENT_EVENT_SEQUENCE = 411

_ARG_SIZES = {
    "uint8_t": ("<B", 1),
    "int8_t": ("<b", 1),
    "uint16_t": ("<H", 2),
    "int16_t": ("<h", 2),
    "uint32_t": ("<I", 4),
    "int32_t": ("<i", 4),
    "uint64_t": ("<Q", 8),
    "int64_t": ("<q", 8),
    "float": ("<f", 4),
}


def frame_header(frame: bytes | bytearray) -> tuple[int, int, int, int] | None:
    """(seq, sysid, compid, msgid) from a raw MAVLink 1 or 2 frame; None if it is not one."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[4], frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[2], frame[3], frame[4], frame[5]
    return None


def signature_ok(frame: bytes | bytearray, secret_key: bytes) -> bool:
    """Whether a raw MAVLink 2 frame carries a valid signature for `secret_key` (pymavlink
    checks none on a message id outside its dialect, such as PX4's EVENT)."""
    import hashlib

    if len(frame) < 12 + 13 or frame[0] != 0xFD or not frame[2] & 0x01:
        return False
    body, link, stamp, sig = frame[:-13], frame[-13:-12], frame[-12:-6], frame[-6:]
    digest = hashlib.sha256(bytes(secret_key) + bytes(body) + bytes(link) + bytes(stamp))
    return digest.digest()[:6] == bytes(sig)


def frame_payload(frame: bytes | bytearray) -> bytes:
    """The payload of a MAVLink 2 frame, zero-padded back to its full length by the caller."""
    if len(frame) < 10 or frame[0] != 0xFD:
        return b""
    return bytes(frame[10 : 10 + frame[1]])


@dataclass(frozen=True)
class Event:
    """One decoded EVENT: id, PX4 boot time [ms], sequence, MAV_SEVERITY-like level, arguments."""

    event_id: int
    time_boot_ms: int
    sequence: int
    level: int  # external log level: 0 emergency, 3 error, 4 warning, 6 info, 7 debug
    arguments: bytes


def decode_event(frame: bytes | bytearray) -> Event | None:
    """Decode a raw EVENT frame (MAVLink 2); None if the frame is not an EVENT."""
    head = frame_header(frame)
    if head is None or head[3] != MSG_ID_EVENT:
        return None
    payload = frame_payload(frame).ljust(53, b"\0")
    eid, t_ms, seq, _dc, _ds, levels = struct.unpack_from("<IIHBBB", payload)
    return Event(eid, t_ms, seq, levels & 0x0F, payload[13:53])


#: PX4 events known without the metadata file (the ones the emulated autopilots send), as
#: PX4's all_events.json names them: id -> (group, name, message)
BUILTIN_EVENTS = {
    0x0102089D: (
        "default",
        "commander_arm_denied_resolve_failures",
        "Arming denied: Resolve system health failures first",
    ),
    0x018AB9B5: ("default", "commander_disarm_denied_not_landed", "Disarming denied: not landed"),
    0x012F1DC7: ("arming_check", "check_modes_offboard_signal", "No offboard signal"),
    0x01797473: (
        "arming_check",
        "check_armable_configuration",
        "Vehicle is in safety configuration",
    ),
}


class EventCatalog:
    """Event id -> (group, name, message, argument types), from PX4's all_events.json(.xz);
    without one, BUILTIN_EVENTS."""

    def __init__(self, doc: dict | None = None) -> None:
        self._events: dict[int, tuple[str, str, str, list[str]]] = {
            k: (*v, []) for k, v in BUILTIN_EVENTS.items()
        }
        self._enum_base: dict[str, str] = {}
        self._enum_names: dict[str, dict[str, str]] = {}
        if doc is None:
            return
        for comp_id, comp in doc.get("components", {}).items():
            ns = comp.get("namespace", "")
            for name, enum in comp.get("enums", {}).items():
                self._enum_base[name] = enum.get("type", "uint8_t")
                self._enum_base[f"{ns}::{name}"] = enum.get("type", "uint8_t")
                names = {
                    k: v.get("description") or v.get("name", k)
                    for k, v in enum.get("entries", {}).items()
                }
                self._enum_names[name] = self._enum_names[f"{ns}::{name}"] = names
            for group, g in comp.get("event_groups", {}).items():
                for sub_id, e in g.get("events", {}).items():
                    eid = (int(comp_id) << 24) | int(sub_id)
                    types = [a["type"] for a in e.get("arguments", [])]
                    self._events[eid] = (group, e.get("name", ""), e.get("message", ""), types)

    @classmethod
    def load(cls, path: str | Path) -> EventCatalog:
        """Read all_events.json or all_events.json.xz; ValueError naming the file if unreadable."""
        p = Path(path)
        try:
            raw = p.read_bytes()
            if p.suffix == ".xz":
                raw = lzma.decompress(raw)
            return cls(json.loads(raw))
        except (OSError, lzma.LZMAError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{p}: not PX4 event metadata: {exc}") from None

    def __len__(self) -> int:
        return len(self._events)

    def group(self, event_id: int) -> str:
        """The event's group ("arming_check", "health", "default", ...), "" when unknown."""
        return self._events.get(event_id, ("",))[0]

    def name(self, event_id: int) -> str:
        return self._events.get(event_id, ("", ""))[1]

    def text(self, ev: Event) -> str:
        """The event's message with its arguments filled in, or its id when unknown."""
        entry = self._events.get(ev.event_id)
        if entry is None:
            return f"event 0x{ev.event_id:08x} (no metadata)"
        _group, _name, message, types = entry
        values: list[str] = []
        offset = 0
        for t in types:
            fmt, size = _ARG_SIZES.get(self._enum_base.get(t, t), ("<B", 1))
            if offset + size > len(ev.arguments):
                break
            v = struct.unpack_from(fmt, ev.arguments, offset)[0]
            if isinstance(v, float):
                values.append(f"{v:.2f}")
            else:  # an enum's entry by its text (bit sets stay numbers)
                values.append(self._enum_names.get(t, {}).get(str(v), str(v)))
            offset += size

        def arg(m: re.Match) -> str:
            i = int(m.group(1)) - 1
            return values[i] if 0 <= i < len(values) else m.group(0)

        text = re.sub(r"\{(\d+)[^}]*\}", arg, message)
        return re.sub(r"</?[a-z]+[^>]*>", "", text)  # PX4's <param>, <a> markup

    def is_reason(self, ev: Event) -> bool:
        """An error or worse that says why PX4 refuses something (summaries excluded)."""
        return ev.level <= 3 and not self.name(ev.event_id).endswith("summary")


_EVENT_CRC_EXTRA = 160  # MAVLink common.xml EVENT (410)


def _x25(data: bytes) -> int:
    """MAVLink's frame checksum (CRC-16/MCRF4XX)."""
    crc = 0xFFFF
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def encode_event(
    seq: int,
    sysid: int,
    compid: int,
    event_id: int,
    time_boot_ms: int,
    sequence: int,
    level: int,
    arguments: bytes = b"",
    signing=None,
) -> bytes:
    """One MAVLink 2 EVENT frame, as PX4 sends it (for the emulated autopilots). `signing`: a
    pymavlink MAVLinkSigning with a secret_key: the frame is signed as pymavlink signs (the
    MAVLink 2 signature: link id, 48-bit timestamp, first 6 bytes of SHA-256(key, frame, link
    id, timestamp)) and its timestamp advanced."""
    payload = struct.pack(
        "<IIHBBB", event_id, time_boot_ms & 0xFFFFFFFF, sequence & 0xFFFF, 0, 0, level | level << 4
    ) + arguments[:40].ljust(40, b"\0")
    payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 cuts trailing zeros
    signed = signing is not None and signing.secret_key is not None
    head = bytes(
        [0xFD, len(payload), 1 if signed else 0, 0, seq & 0xFF, sysid, compid]
    ) + MSG_ID_EVENT.to_bytes(3, "little")
    crc = _x25(head[1:] + payload + bytes([_EVENT_CRC_EXTRA]))
    frame = head + payload + crc.to_bytes(2, "little")
    if not signed:
        return frame
    import hashlib

    stamp = struct.pack("<Q", signing.timestamp)[:6]
    signing.timestamp += 1
    link = bytes([signing.link_id & 0xFF])
    digest = hashlib.sha256(bytes(signing.secret_key) + frame + link + stamp).digest()
    return frame + link + stamp + digest[:6]
