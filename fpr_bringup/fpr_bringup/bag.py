"""rosbag2 bags with MCAP storage, written and read through the `rosbags` library (no rclpy).

Writing: :class:`BagWriter` stores already-serialized CDR bytes (what a raw rclpy subscription
delivers, or `rclpy.serialization.serialize_message`) under a topic and a timestamp [ns]. Every
topic's full message definition (ros2msg text, with its dependencies) and its RIHS01 type hash are
embedded in the bag, so `ros2 bag info/play`, Foxglove and `mcap-ros2-support` decode fpr_msgs from
the bag alone. Definitions come from a ROS 2 Jazzy typestore plus the `.msg` files of any other
package found in the ament index (share/<pkg>/msg/<Type>.msg) or, for fpr_msgs, in the source tree.

Reading: :class:`BagReader` yields :class:`BagMessage` (topic, msgtype, timestamp_ns, data) in
time order, and decodes data into plain Python objects (rosbags dataclasses) using the
definitions embedded in the bag itself, so a bag recorded elsewhere (`ros2 bag record -s mcap`)
is read the same way.
"""

from __future__ import annotations

import os
import re
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as _QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.writer import CompressionFormat, CompressionMode
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from fpr_common.topics import (  # noqa: F401  (re-exported: the bag's recording policy)
    INTERFACE_PATTERNS,
    INTERFACE_TOPICS,
    RELIABLE_1,
    RELIABLE_10,
    SENSOR,
    TopicQos,
    contract_for,
)

# rosbag2 format version written (Jazzy's rosbag2 reads 9; it adds type hashes to metadata).
BAG_VERSION = 9
TYPESTORE = Stores.ROS2_JAZZY

_MSGTYPE_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$")
_REPO_ROOT = Path(__file__).resolve().parents[2]


class BagError(RuntimeError):
    """A bag cannot be written or read as asked (the message says why)."""


class UnknownMessageTypeError(BagError):
    """No message definition was found for a type (not in the Jazzy store, no .msg file)."""


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: raw CDR bytes of type `msgtype` ("pkg/msg/Type") on `topic`,
    recorded at `timestamp_ns` (receive time for our recorder and `ros2 bag record`)."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


def rosbags_qos(q: TopicQos) -> Qos:
    """The QoS a topic was offered with, as rosbags writes it into the bag's metadata so that
    `ros2 bag play` re-offers it."""
    if q.reliability not in ("reliable", "best_effort"):
        raise ValueError(f"reliability must be reliable|best_effort, not {q.reliability!r}")
    if q.durability not in ("volatile", "transient_local"):
        raise ValueError(f"durability must be volatile|transient_local: {q.durability!r}")
    zero = _QosTime(sec=0, nsec=0)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=int(q.depth),
        reliability=QosReliability[q.reliability.upper()],
        durability=QosDurability[q.durability.upper()],
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )


def _ament_prefixes() -> list[Path]:
    try:
        from ament_index_python.packages import get_packages_with_prefixes

        return [Path(p) for p in dict.fromkeys(get_packages_with_prefixes().values())]
    except Exception:  # ament_index_python missing: fall back to the environment
        return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def find_msg_file(msgtype: str) -> Path | None:
    """The .msg file of "pkg/msg/Type": share/pkg/msg/Type.msg under an ament prefix, else (for
    packages of this repository, e.g. fpr_msgs) <repo>/pkg/msg/Type.msg. None when not found."""
    if not _MSGTYPE_RE.match(msgtype):
        raise UnknownMessageTypeError(f"not a message type name 'pkg/msg/Type': {msgtype!r}")
    pkg, _, name = msgtype.split("/")
    for prefix in _ament_prefixes():
        cand = prefix / "share" / pkg / "msg" / f"{name}.msg"
        if cand.is_file():
            return cand
    cand = _REPO_ROOT / pkg / "msg" / f"{name}.msg"
    return cand if cand.is_file() else None


def _referenced_types(typestore: Any, msgtype: str) -> set[str]:
    """Message types named by the fields of `msgtype` (one level)."""
    out: set[str] = set()

    def walk(desc: Any) -> None:
        _kind, rest = desc
        # rosbags field descriptors: (NAME, "pkg/msg/T"), (BASE, ("float64", 0)) or
        # (ARRAY | SEQUENCE, (element descriptor, length))
        if isinstance(rest, str):
            if "/" in rest:
                out.add(rest)
        elif isinstance(rest, tuple) and rest and isinstance(rest[0], tuple):
            walk(rest[0])

    for _fname, desc in typestore.fielddefs[msgtype][1]:
        walk(desc)
    return out


def ensure_type(typestore: Any, msgtype: str) -> None:
    """Register `msgtype` and every type it uses in `typestore`, from .msg files, unless known.

    Raises UnknownMessageTypeError naming the missing type."""
    pending = [msgtype]
    while pending:
        t = pending.pop()
        if t not in typestore.fielddefs:
            path = find_msg_file(t)
            if path is None:
                raise UnknownMessageTypeError(
                    f"no definition for message type {t!r}: not in the {TYPESTORE.value} "
                    "typestore and no share/<pkg>/msg/<Type>.msg in the ament index"
                )
            typestore.register(get_types_from_msg(path.read_text(), t))
        pending.extend(r for r in _referenced_types(typestore, t) if r not in typestore.fielddefs)


def make_typestore(msgtypes: Iterable[str] = ()) -> Any:
    """A ROS 2 Jazzy typestore with every fpr_msgs message and `msgtypes` registered."""
    ts = get_typestore(TYPESTORE)
    fpr_dir = None
    probe = find_msg_file("fpr_msgs/msg/State")
    if probe is not None:
        fpr_dir = probe.parent
    if fpr_dir is None:
        raise UnknownMessageTypeError("cannot find fpr_msgs/msg/*.msg (ament index or source)")
    for f in sorted(fpr_dir.glob("*.msg")):
        ensure_type(ts, f"fpr_msgs/msg/{f.stem}")
    for t in msgtypes:
        ensure_type(ts, t)
    return ts


class BagWriter:
    """Writes a rosbag2 (format 9) bag with MCAP storage at `path` (a directory that must not
    exist yet). Thread-safe; use as a context manager or call :meth:`close` — a bag that was
    not closed has no metadata.yaml and `ros2 bag` cannot open it."""

    def __init__(self, path: str | Path, typestore: Any | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"bag output {self.path} already exists; choose a new directory")
        if not self.path.parent.is_dir():
            raise BagError(f"parent directory of the bag output {self.path} does not exist")
        self._ts = typestore if typestore is not None else make_typestore()
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        # zstd chunks, as Jazzy's rosbag2_storage_mcap writes them (metadata.yaml's compression
        # fields stay empty: the compression is the storage's, inside the MCAP file)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        _hash_every_channel(self._writer.storage)
        self._connections: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = False

    @property
    def topics(self) -> dict[str, str]:
        """topic -> msgtype of every topic added so far."""
        return {t: c.msgtype for t, c in self._connections.items()}

    @property
    def message_counts(self) -> dict[str, int]:
        return dict(self._counts)

    @property
    def closed(self) -> bool:
        return self._closed

    def add_topic(self, topic: str, msgtype: str, qos: TopicQos | None = None) -> None:
        """Declare `topic` of type `msgtype` ("pkg/msg/Type"); its definition is embedded.
        Adding the same topic again with the same type is a no-op."""
        with self._lock:
            if self._closed:
                raise BagError(f"bag {self.path} is closed")
            old = self._connections.get(topic)
            if old is not None:
                if old.msgtype != msgtype:
                    raise BagError(
                        f"topic {topic} already recorded as {old.msgtype}, not {msgtype}"
                    )
                return
            ensure_type(self._ts, msgtype)
            profiles = [rosbags_qos(qos)] if qos is not None else []
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self._ts, offered_qos_profiles=profiles
            )
            self._counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Store serialized CDR `data` of a declared topic at `timestamp_ns` [ns]."""
        if timestamp_ns < 0:
            raise BagError(f"negative timestamp {timestamp_ns} ns on {topic}")
        with self._lock:
            if self._closed:
                raise BagError(f"bag {self.path} is closed")
            conn = self._connections.get(topic)
            if conn is None:
                raise BagError(f"topic {topic} was not added to the bag (add_topic first)")
            self._writer.write(conn, int(timestamp_ns), bytes(data))
            self._counts[topic] += 1

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        """CDR bytes of a rosbags message object (see :meth:`BagReader.decode`)."""
        return bytes(self._ts.serialize_cdr(msg, msgtype))

    @property
    def typestore(self) -> Any:
        return self._ts

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml. Idempotent."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Recovery:
    """What recover_bag() read from a bag its recorder never closed."""

    path: Path  #: the recovered (closed) bag
    message_counts: dict[str, int]
    start_ns: int  #: first message's log time [ns]
    end_ns: int  #: last message's log time [ns]: where the data ends
    file_bytes: int  #: size of the source MCAP file(s)
    read_bytes: int  #: bytes up to the end of the last whole record read
    problem: str  #: why reading stopped ("" when the file ended cleanly with its footer)

    def summary(self) -> str:
        n = sum(self.message_counts.values())
        span = (self.end_ns - self.start_ns) / 1e9 if n else 0.0
        lost = self.file_bytes - self.read_bytes
        return (
            f"the bag was not closed (its recorder stopped without writing metadata.yaml and "
            f"the MCAP footer): {n} messages on {len(self.message_counts)} topics recovered, "
            f"{span:.2f} s of data; the data ends at {self.end_ns / 1e9:.3f} s (log time); "
            f"{lost} of {self.file_bytes} bytes unreadable at the end ({self.problem or 'none'})"
        )


def recover_bag(src: str | Path, dst: str | Path) -> Recovery:
    """Every whole record of a crashed bag's MCAP file(s) (a SIGKILLed recorder: no
    metadata.yaml, no footer), read front to back without seeking (mcap's StreamReader), into a
    new closed bag at `dst`; the half-written tail (an unfinished chunk) is dropped. The
    types come from the schemas embedded in the file."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    src = Path(src)
    files = sorted(src.glob("*.mcap")) if src.is_dir() else [src]
    if not files:
        raise BagError(f"{src}: no .mcap file to recover")
    ts = make_typestore()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[str, int] = {}
    first, last, size, read, problem = None, None, 0, 0, ""
    with BagWriter(dst, typestore=ts) as w:
        for f in files:
            size += f.stat().st_size
            with f.open("rb") as fh:
                reader = StreamReader(fh, skip_magic=False, emit_chunks=False)
                try:
                    for rec in reader.records:
                        if isinstance(rec, Schema):
                            schemas[rec.id] = rec
                        elif isinstance(rec, Channel):
                            channels[rec.id] = rec
                        elif isinstance(rec, Message):
                            ch = channels.get(rec.channel_id)
                            if ch is None:
                                continue
                            if ch.topic not in counts:
                                sc = schemas[ch.schema_id]
                                if sc.name not in ts.types:
                                    types = get_types_from_msg(sc.data.decode(), sc.name)
                                    ts.register(
                                        {k: v for k, v in types.items() if k not in ts.fielddefs}
                                    )
                                w.add_topic(ch.topic, sc.name)
                                counts[ch.topic] = 0
                            w.write(ch.topic, rec.log_time, rec.data)
                            counts[ch.topic] += 1
                            first = rec.log_time if first is None else min(first, rec.log_time)
                            last = rec.log_time if last is None else max(last, rec.log_time)
                        read = fh.tell()
                except Exception as exc:  # noqa: BLE001 - the truncated tail, whatever it is
                    problem = f"{f.name}: {type(exc).__name__}: {exc}".strip()
    return Recovery(Path(dst), counts, first or 0, last or 0, size, read, problem)


def _hash_every_channel(storage: Any) -> None:
    """Make the MCAP storage write each channel's `topic_type_hash` (RIHS01, the type's
    description hash) beside `offered_qos_profiles` in its metadata, as Jazzy's
    rosbag2_storage_mcap does; rosbags writes the QoS only."""
    from io import BytesIO

    from rosbags.rosbag2 import storage_mcap as sm

    def add_connection(connection: Any, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        for text in ("offered_qos_profiles", offered_qos_profiles, "topic_type_hash"):
            sm.write_string(metadata, text)
        sm.write_string(metadata, connection.digest)
        ext = connection.ext
        storage.channels.append(
            sm.Channel(
                connection.id,
                connection.msgtype,
                connection.topic,
                ext.serialization_format,
                metadata.getvalue(),
            )
        )
        storage.channel_stats[connection.id] = 0
        sm.write_channel(storage.chunk.bio, storage.channels[-1], storage.schemas)

    storage.add_connection = add_connection


class BagReader:
    """Reads a rosbag2 bag (MCAP or SQLite3 storage) at `path`: topics, time range, messages in
    time order, and decoding with the definitions embedded in the bag."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not (self.path / "metadata.yaml").is_file():
            raise BagError(
                f"{self.path} is not a rosbag2 bag directory (no metadata.yaml; was the recorder "
                "stopped cleanly?)"
            )
        self._reader = Reader(self.path)
        self._reader.open()
        self._ts = get_typestore(Stores.EMPTY)
        self._fallback: Any | None = None
        for conn in self._reader.connections:
            if conn.msgdef is not None and conn.msgdef.data and conn.msgtype not in self._ts.types:
                try:
                    types = get_types_from_msg(conn.msgdef.data, conn.msgtype)
                except Exception:  # e.g. an IDL definition: fall back on our own typestore
                    continue
                self._ts.register({k: v for k, v in types.items() if k not in self._ts.fielddefs})

    @property
    def topics(self) -> dict[str, str]:
        """topic -> msgtype."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    @property
    def message_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for c in self._reader.connections:
            out[c.topic] = out.get(c.topic, 0) + c.msgcount
        return out

    def offered_qos(self, topic: str) -> list[Qos]:
        """The QoS profiles recorded for `topic` (may be empty)."""
        out: list[Qos] = []
        for c in self._reader.connections:
            if c.topic == topic:
                out.extend(getattr(c.ext, "offered_qos_profiles", []) or [])
        return out

    @property
    def start_time_ns(self) -> int:
        return int(self._reader.start_time)

    @property
    def end_time_ns(self) -> int:
        return int(self._reader.end_time)

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None
    ) -> Iterator[BagMessage]:
        """Messages of `topics` (all when None) with timestamp >= start_ns, in time order (the
        storage's merge order for equal timestamps, the same on every read)."""
        conns = self._reader.connections
        if topics is not None:
            wanted = set(topics)
            unknown = wanted - set(self.topics)
            if unknown:
                raise BagError(f"topics not in bag {self.path}: {sorted(unknown)}")
            conns = [c for c in conns if c.topic in wanted]
            if not conns:
                return
        for conn, ts, raw in self._reader.messages(connections=conns, start=start_ns):
            yield BagMessage(conn.topic, conn.msgtype, int(ts), bytes(raw))

    def decode(self, msg: BagMessage) -> Any:
        """Plain Python object (a rosbags dataclass with the message's fields) of `msg`."""
        ts = self._ts
        if msg.msgtype not in ts.fielddefs:
            if self._fallback is None:
                self._fallback = make_typestore()
            ensure_type(self._fallback, msg.msgtype)
            ts = self._fallback
        return deserialize_cdr(ts, msg.data, msg.msgtype)

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def deserialize_cdr(typestore: Any, data: bytes, msgtype: str) -> Any:
    """rosbags deserialization that accepts trailing bytes after the message.

    rclpy's serialize_message (rmw_fastrtps) sizes its buffer with Fast-CDR's serialized-size
    estimate, which counts alignment padding for empty sequences (e.g. an empty float64[]), so
    a message with empty sequences carries up to a few uninitialised bytes after its end; rosbags'
    size check (it allows 3) rejects those while ros2 bag, Foxglove and mcap-ros2-support ignore
    them. On that one error we parse with the type's own deserializer (what
    Typestore.deserialize_cdr calls) and check that the message ended inside the data."""
    try:
        return typestore.deserialize_cdr(data, msgtype)
    except SerdeError as exc:
        if "size mismatch" not in str(exc):
            raise
    msgdef = typestore.get_msgdef(msgtype)
    little_endian = bool(data[1])
    func = msgdef.deserialize_cdr_le if little_endian else msgdef.deserialize_cdr_be
    message, pos = func(memoryview(data)[4:], 0, msgdef.cls, typestore)
    if pos + 4 > len(data):
        raise SerdeError(f"CDR message of {msgtype!r} is truncated")
    return message


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time (rosbags or rclpy object) -> [ns]."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# --------------------------------------------------------------------------------------------
# Recording policy (docs/interfaces.md): which topics, with which types and QoS.

# The topics and QoS of docs/interfaces.md: fpr_common.topics (INTERFACE_TOPICS, ...).
DEFAULT_RECORD_TOPICS: list[str] = [*INTERFACE_TOPICS, *INTERFACE_PATTERNS]
# Never recorded unless named exactly: the ROS graph's own chatter.
DEFAULT_EXCLUDE: list[str] = ["/rosout", "/parameter_events"]


def is_pattern(topic: str) -> bool:
    return any(c in topic for c in "*?[")


def select_topics(
    discovered: dict[str, list[str]],
    wanted: Iterable[str],
    record_all: bool,
    exclude: Iterable[str] = DEFAULT_EXCLUDE,
) -> dict[str, str]:
    """Topics to record among the graph's `discovered` {topic: [msgtypes]}: those named in
    `wanted` (exact names or glob patterns), or every topic when `record_all`, minus `exclude`
    (patterns; an exact name in `wanted` wins over them). Topics with several types are skipped
    (a bag connection has one type). Returns {topic: msgtype}."""
    from fnmatch import fnmatchcase

    wanted = list(wanted)
    exact = {w for w in wanted if not is_pattern(w)}
    pats = [w for w in wanted if is_pattern(w)]
    excl = list(exclude)
    out: dict[str, str] = {}
    for topic, types in sorted(discovered.items()):
        if len(types) != 1:
            continue
        if topic in exact:
            out[topic] = types[0]
        elif record_all or any(fnmatchcase(topic, p) for p in pats):
            if not any(fnmatchcase(topic, e) for e in excl):
                out[topic] = types[0]
    return out


def recording_qos(contract: TopicQos | None, offered: list[TopicQos], depth: int) -> TopicQos:
    """Subscription QoS that matches every publisher of a topic (DDS request/offer rules):
    reliable only when every known publisher offers reliable (a reliable reader does not match a
    best-effort writer), transient-local only when every publisher offers it (so latched samples
    are recorded); with no publisher seen yet, the interface contract, else best effort (it
    receives from any publisher). `depth` is the reader's queue, deep enough for bursts."""
    if offered:
        rel = "reliable" if all(q.reliability == "reliable" for q in offered) else "best_effort"
        dur = (
            "transient_local"
            if all(q.durability == "transient_local" for q in offered)
            else "volatile"
        )
        return TopicQos(rel, dur, depth)
    if contract is not None:
        return TopicQos(contract.reliability, contract.durability, depth)
    return TopicQos("best_effort", "volatile", depth)


# --------------------------------------------------------------------------------------------
# Playback schedule (pure part of fpr_replay)


def playback_schedule(
    messages: Iterable[BagMessage], rate: float, first_ns: int | None = None
) -> Iterator[tuple[float, BagMessage]]:
    """(due time [s] after the start of playback, message) for time-ordered `messages`, played at
    `rate` times the recorded speed: due = (timestamp - first_ns) / rate, first_ns defaulting to
    the first message's timestamp."""
    if not (rate > 0.0) or rate == float("inf"):
        raise ValueError(f"playback rate must be a finite number > 0, not {rate}")
    for m in messages:
        if first_ns is None:
            first_ns = m.timestamp_ns
        yield (m.timestamp_ns - first_ns) / 1e9 / rate, m
