"""ROS 1 bags, ROS 2 bags (SQLite 3 or MCAP storage) and MCAP files carrying ``sensor_msgs/msg/Imu``.

Read with the ``rosbags`` package (no ROS installation needed): the messages'
angular velocity [rad/s] becomes gyro rates [deg/s], their linear acceleration
stays [m/s^2], and time comes from ``header.stamp`` or the bag's receive time.
This module opens a bag and finds its Imu topic (:func:`open_imu_topic`), decodes
its messages (:func:`imu_messages`) and hashes it through the reader's descriptor
(:func:`hash_through`); :mod:`gyrolab.io.chunks` gathers the messages into blocks,
whose concatenation is the log read whole. :func:`write_imu_bag` writes such bags,
for simulated logs and the tests.
``rosbags`` is a deferred import (:mod:`gyrolab._lazy`): it costs start-up
time that only a ROS log needs.
"""

from __future__ import annotations

import functools
import hashlib
import heapq
import os
from io import BytesIO
from pathlib import Path

import numpy as np

from .._lazy import MissingExtra, lazy_import
from .._validate import choice
from ..errors import GyrolabError, InputError, OptionError, ParameterText
from ..outputs import atomic_file
from .imulog import file_sha256
from .options import choice_option

highlevel = lazy_import("rosbags.highlevel")
rosbag1 = lazy_import("rosbags.rosbag1")  # the writer only
rosbag2 = lazy_import("rosbags.rosbag2")  # the writer only
typesys = lazy_import("rosbags.typesys")

__all__ = ["IMU_MSGTYPE", "ROS_SUFFIXES", "bag_files", "hash_through", "imu_inferred", "imu_messages", "open_imu_topic",
           "restate_stamp_error", "write_imu_bag"]

#: The message type read and written.
IMU_MSGTYPE = "sensor_msgs/msg/Imu"
#: Suffixes of single-file ROS logs, by format (a ROS 2 bag may also be a folder).
ROS_SUFFIXES = {".bag": "ros1-bag", ".db3": "ros2-bag", ".mcap": "mcap"}


def _repair_hint(fmt):
    """What to do with a bag that cannot be opened, in its own ROS version's words."""
    if fmt == "ros1-bag":
        return ("check that the recording was closed properly; a ROS 1 bag cut short can be repaired with "
                "`rosbag reindex` (ROS 1), or give the file the suffix of its real format")
    return ("check that the recording was closed properly (a ROS 2 bag: `ros2 bag reindex`), or give it the "
            "suffix of its real format")


def restate_stamp_error(exc, path):
    """A refusal of time stamps that do not increase (`exc`, from :func:`gyrolab.timing.judge_timing`) in a bag's
    words: header.stamp of message i, and the receive time as the way out; any other refusal as it is."""
    if "must increase" not in str(exc):
        return exc
    return InputError(exc.what_template.replace("timestamp of sample", "header.stamp of message"),
                      "pass {@time_column=receive} to use the bag's receive times instead", file=path)


def imu_inferred(fmt, topic, n, count, time_source, notes):
    """What a bag's reader records in :attr:`gyrolab.io.ImuLog.inferred` (JSON-ready).

    `n` messages read, `count` in the bag's index, `time_source` one of
    ``"header"``, ``"receive"``, ``"none"``.
    """
    return {
        "format": fmt,
        "notes": notes,
        "topic": topic,
        "messages": n,
        "message_count_in_index": count,
        "gyro_columns": ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z"],
        "gyro_unit": "rad/s",
        "accel_columns": ["linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z"],
        "accel_unit": "m/s^2",
        "time_source": {"header": "header.stamp", "receive": "bag receive time",
                        "none": ParameterText("stated sample rate ({@sample_rate})")}[time_source],
    }


def bag_files(path, sha=None):
    """SHA-256 of a bag (file, or folder manifest) and of each of its files: (sha256, {name: sha256}).

    `sha`, when the caller already hashed the file through its reader's descriptor
    (:func:`hash_through`), is used instead of reading the file again.
    """
    path = Path(path)
    sha = sha or file_sha256(path)  # a ROS 2 bag (SQLite opens it) and folders: hashed on their own
    if path.is_dir():
        return sha, {p.relative_to(path).as_posix(): file_sha256(p) for p in sorted(path.rglob("*")) if p.is_file()}
    return sha, {path.name: sha}


def hash_through(reader, path):
    """SHA-256 of the bag file `path` read through the descriptor its reader holds open, or None.

    rosbags opens a ROS 1 bag or an MCAP file itself and reads it by its
    index, not from start to end, so the hash cannot come from the bytes it
    parses; it is read here with ``os.pread`` on rosbags' own descriptor
    (found by device and inode among the readers' ``bio`` files), so the file
    is opened once. None when no such descriptor is found (a ROS 2 bag read
    through SQLite, another rosbags version): the caller hashes the file itself.
    """
    target = os.stat(path)
    stack, seen = [reader], set()
    while stack:
        obj = stack.pop()
        if id(obj) in seen or len(seen) > 50:
            continue
        seen.add(id(obj))
        bio = getattr(obj, "bio", None)
        try:
            st = os.fstat(bio.fileno()) if bio is not None and not bio.closed else None
        except (AttributeError, OSError, ValueError):
            st = None
        if st is not None and (st.st_dev, st.st_ino) == (target.st_dev, target.st_ino):
            digest, offset, fd = hashlib.sha256(), 0, bio.fileno()
            while chunk := os.pread(fd, 1 << 23, offset):
                digest.update(chunk)
                offset += len(chunk)
            return digest.hexdigest()
        for name in ("readers", "storage", "reader"):
            child = getattr(obj, name, None)
            stack.extend(child if isinstance(child, (list, tuple)) else [child] if child is not None else [])
    return None


def open_imu_topic(path, fmt, topic, time_column, sample_rate):
    """Open a bag and find its sensor_msgs/msg/Imu topic; the reader (open: close it), topic, connections and time source.

    `topic` (None: the bag's one Imu topic), `time_column` ("header", "receive"
    or "none") and `sample_rate` [Hz] are the reader's options. Raises InputError for an
    unreadable bag, no or several Imu topics, or a topic that is missing or
    carries another type; OptionError for bad time options.
    """
    time_source = "header" if time_column is None else str(time_column).lower()
    choice_option(time_source, ("header", "receive", "none"), "time_column", " for a ROS bag")
    if time_source == "none" and sample_rate is None:
        raise OptionError("sample_rate", f"{path}: {{@time_column=none}} needs {{@sample_rate}} in Hz")
    try:
        reader = highlevel.AnyReader([path], default_typestore=typesys.get_typestore(typesys.Stores.ROS2_HUMBLE))
        if not reader.is2:  # a ROS 1 bag: read chunk by chunk, without rosbags' index of every message
            reader.readers = [_bag1_reader_class()(path)]
        reader.open()
    except Exception as exc:  # rosbags raises its own ReaderError/AnyReaderError family and others
        if isinstance(exc, (MemoryError, KeyboardInterrupt, MissingExtra)):  # no rosbags: its one-line hint
            raise
        raise InputError(
            f"is not a readable {fmt} ({type(exc).__name__}: {exc})",
            _repair_hint(fmt),
            file=path,
        ) from None
    try:
        topics = {}
        for c in reader.connections:
            topics.setdefault(c.topic, []).append(c)
        imu = {t: cs for t, cs in topics.items() if any(c.msgtype == IMU_MSGTYPE for c in cs)}
        listing = ", ".join(f"{t} ({cs[0].msgtype})" for t, cs in sorted(topics.items())) or "none"
        if topic is None:
            if not imu:
                raise InputError(
                    f"has no {IMU_MSGTYPE} topic (topics: {listing})",
                    "record the IMU as sensor_msgs/Imu, or convert the log to CSV",
                    file=path,
                )
            if len(imu) > 1:
                raise InputError(
                    f"has several {IMU_MSGTYPE} topics: {', '.join(sorted(imu))}",
                    "choose one with {@topic}",
                    file=path,
                )
            topic = next(iter(imu))
        elif topic not in topics:
            raise InputError(
                f"has no topic {topic!r} (topics: {listing})", "check the {@topic} name", file=path
            )
        elif topic not in imu:
            raise InputError(
                f"topic {topic!r} carries {topics[topic][0].msgtype}, not {IMU_MSGTYPE}",
                f"choose an Imu topic ({', '.join(sorted(imu)) or 'there is none'})",
                file=path,
            )
        conns = [c for c in imu[topic] if c.msgtype == IMU_MSGTYPE]
    except BaseException:
        reader.close()
        raise
    return reader, topic, conns, time_source


@functools.cache
def _bag1_reader_class():
    """rosbags' ROS 1 bag reader, reading the bag chunk by chunk instead of by its index of every message.

    ``rosbags.rosbag1.Reader`` reads, when it opens a bag, the index records
    of every chunk into one Python tuple per message (measured by
    ``bench/bench_ros.py``: 177 bytes per message, 4.7 GB for a 13,210 s log at
    2 kHz) and then reads the messages through that index. This subclass keeps
    only what the bag's own summary holds (its connections and one record per
    chunk: position, time range, messages per connection), so its memory grows
    with the chunks, not with the messages (measured: 2.3 bytes per message, the
    chunks' records; rosbags' MCAP reader keeps the same, 2.2); it reads a chunk
    whole when the merge below first needs it and drops it when its messages
    are passed on.

    The messages come in rosbags' own order, which the index gave: by time,
    ties by the connection's place in ``connections``, then by chunk (in the
    order of the bag's chunk records) and position in the chunk
    (``heapq.merge`` over the chunks, each opened when its start time is
    reached). In a bag whose chunks follow one another in time, one or two
    chunks are held at once; chunks that overlap in time are held together
    (rosbags' index reader decompresses them again and again instead).
    ``tests/test_outofcore.py`` compares every message with rosbags' reader;
    ``bench/bench_ros.py`` measures the memory.
    """
    from rosbags.rosbag1.reader import Header, Reader, RecordType, read_bytes, read_uint32

    class ChunkedBag1Reader(Reader):
        def read_index_data(self, pos, indexes):
            """Skip a chunk's index records: :meth:`messages` reads the chunks themselves."""

        def open(self):
            super().open()  # the connections, the chunk records and each chunk's header; no index (above)
            counts = {}
            for info in self.chunk_infos:
                for conn, n in info.connection_counts.items():
                    counts[conn] = counts.get(conn, 0) + n
            # each connection's message count from the chunk records, as rosbags counts it from its index
            self.connections = [c._replace(msgcount=counts.get(c.id, 0)) for c in self.connections]
            self.indexes = {}

        def messages(self, connections=(), start=None, stop=None):
            self._check_open()
            if not connections:
                connections = self.connections
            rank = {}
            for k, c in enumerate(connections):
                rank.setdefault(c.id, k)
            by_id = {c.id: c for c in self.connections}
            sources = [
                self._chunk_messages(k, info, rank, by_id, start, stop)
                for k, info in enumerate(self.chunk_infos)
                if any(info.connection_counts.get(i) for i in rank)
                and (start is None or info.end_time > start) and (stop is None or info.start_time < stop)
            ]
            for key, conn, data in heapq.merge(*sources, key=lambda item: item[0]):
                if conn is not None:  # not a chunk's opening marker
                    yield conn, key[0], data

        def _chunk_messages(self, k, info, rank, by_id, start, stop):
            # a marker that sorts before every message of the chunk: the chunk is read when it is reached
            yield (info.start_time, -1, k, -1), None, None
            chunk = self.chunks[info.pos]
            self.bio.seek(chunk.datapos)
            data = chunk.decompressor(read_bytes(self.bio, chunk.datasize))
            size, raw = len(data), BytesIO(data)
            del data  # the BytesIO holds the bytes
            items = []
            while raw.tell() < size:
                offset = raw.tell()
                header = Header.read(raw)
                length = read_uint32(raw)
                if header.get_uint8("op") == RecordType.MSGDATA:
                    conn = header.get_uint32("conn")
                    if conn in rank:
                        t = header.get_time("time")
                        if (start is None or t >= start) and (stop is None or t < stop):
                            items.append(((t, rank[conn], k, offset), by_id[conn], read_bytes(raw, length)))
                            continue
                raw.seek(length, os.SEEK_CUR)
            items.sort(key=lambda item: item[0])
            del raw
            yield from items

    return ChunkedBag1Reader


def imu_messages(reader, conns, topic, path):
    """The Imu messages of `conns`, in order: (header.stamp [ns], receive time [ns], (wx, wy, wz, ax, ay, az)).

    Rates [rad/s] and accelerations [m/s^2] as the messages carry them; a
    message that cannot be decoded raises InputError naming its number.
    """
    k = 0
    for conn, stamp, rawdata in reader.messages(connections=conns):
        try:
            msg = reader.deserialize(rawdata, conn.msgtype)
        except Exception as exc:  # rosbags' AnyReaderError on a corrupt message
            if isinstance(exc, (MemoryError, KeyboardInterrupt)):
                raise
            raise InputError(
                f"message {k} on {topic} cannot be decoded ({exc})",
                "the bag is damaged; re-record or repair it",
                file=path,
            ) from None
        h = msg.header.stamp
        w, a = msg.angular_velocity, msg.linear_acceleration
        yield int(h.sec) * 1_000_000_000 + int(h.nanosec), int(stamp), (w.x, w.y, w.z, a.x, a.y, a.z)
        k += 1


def write_imu_bag(path, time, gyro, accel=None, *, topic="/imu", frame_id="imu", storage="sqlite3"):
    """Write sensor_msgs/msg/Imu messages to a ROS 1 bag, ROS 2 bag or MCAP file.

    The kind follows the path: ``.bag`` a ROS 1 bag; ``.mcap`` a single MCAP
    file; ``.db3`` a single ROS 2 SQLite file; anything else a ROS 2 bag
    folder (with ``metadata.yaml``) in the given `storage`. Written with the
    ``rosbags`` package; header.stamp and the receive time are both `time`
    (offset by 1 s so that no stamp is 0). Orientation is unknown (its
    covariance[0] = -1, as sensor_msgs/Imu specifies) and the covariances 0.

    Parameters
    ----------
    path : str or Path
        Where to write; must not exist.
    time : array_like, shape (n,)
        Time of each sample, >= 0. [s]
    gyro : array_like, shape (n, 3)
        Angular rate. [deg/s] (written as rad/s, the message's unit)
    accel : array_like, shape (n, 3), optional
        Specific force. [m/s^2] (zeros when None)
    topic, frame_id : str
        The topic and the header's frame id.
    storage : {"sqlite3", "mcap"}
        Storage of a ROS 2 bag folder.

    Returns
    -------
    Path
    """
    path = Path(path)
    if path.exists():
        raise GyrolabError(f"{path}: exists; gyrolab does not overwrite logs")
    choice(storage, ("sqlite3", "mcap"), "storage")
    t = np.asarray(time, dtype=np.float64)
    w = np.radians(np.asarray(gyro, dtype=np.float64))
    a = np.zeros_like(w) if accel is None else np.asarray(accel, dtype=np.float64)
    if t.ndim != 1 or w.shape != (t.size, 3) or a.shape != (t.size, 3):
        raise GyrolabError(f"write_imu_bag needs time (n,), gyro (n, 3), accel (n, 3); got {t.shape}, {w.shape}, {a.shape}")
    stamps = (np.rint(t * 1e9).astype(np.int64) + 1_000_000_000).tolist()
    suffix = path.suffix.lower()
    ros1 = suffix == ".bag"
    store = typesys.get_typestore(typesys.Stores.ROS1_NOETIC if ros1 else typesys.Stores.ROS2_HUMBLE)
    types = store.types
    Imu, Header, Time = types[IMU_MSGTYPE], types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    Vector3, Quaternion = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Quaternion"]
    unknown = np.zeros(9)
    unknown[0] = -1.0
    zero = np.zeros(9)

    def messages():
        for i, ns in enumerate(stamps):
            head = {"stamp": Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), "frame_id": frame_id}
            if ros1:
                head["seq"] = i
            msg = Imu(
                header=Header(**head),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=unknown,
                angular_velocity=Vector3(x=w[i, 0], y=w[i, 1], z=w[i, 2]),
                angular_velocity_covariance=zero,
                linear_acceleration=Vector3(x=a[i, 0], y=a[i, 1], z=a[i, 2]),
                linear_acceleration_covariance=zero,
            )
            yield ns, msg

    single = suffix in (".mcap", ".db3")
    mcap = suffix == ".mcap" or (not single and storage == "mcap")
    # the whole file (or bag folder) appears at once, or nothing (gyrolab.outputs.atomic_file)
    with atomic_file(path) as new:
        if ros1:
            with rosbag1.Writer(new) as writer:
                conn = writer.add_connection(topic, IMU_MSGTYPE, typestore=store)
                for ns, msg in messages():
                    writer.write(conn, ns, store.serialize_ros1(msg, IMU_MSGTYPE))
            return path
        # rosbags writes a ROS 2 bag as a folder: a single file is taken out of one beside `new`
        target = new.with_name("bag") if single else new
        plugin = rosbag2.StoragePlugin.MCAP if mcap else rosbag2.StoragePlugin.SQLITE3
        with rosbag2.Writer(target, version=9, storage_plugin=plugin) as writer:
            conn = writer.add_connection(topic, IMU_MSGTYPE, typestore=store)
            for ns, msg in messages():
                writer.write(conn, ns, store.serialize_cdr(msg, IMU_MSGTYPE))
        if single:
            os.replace(next(p for p in target.iterdir() if p.suffix in (".mcap", ".db3")), new)
    return path
