"""Reading bags: messages as edgedrive objects (:func:`read_bag`) and what a bag holds (:func:`bag_info`)."""

from __future__ import annotations

import io
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

from mcap.reader import make_reader

from edgedrive.config import ConfigError, load_yaml, load_yaml_text
from edgedrive.data import bag_messages as bm
from edgedrive.data.bag.damage import check_mcap
from edgedrive.data.bag.layout import (
    INTERRUPTED_KEY,
    METADATA_FILE,
    RECOVERED_KEY,
)
from edgedrive.data.bag_messages import BagError


class BagMessage(NamedTuple):
    """One message read back: topic, log time (s) and the converted object."""

    topic: str
    stamp: float
    msg: Any


def _locate(path: Path) -> Path:
    """Check that ``path`` looks like a readable bag; return what to hand to rosbags."""
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path}: not a bag (expected a rosbag2 directory or an .mcap file)")
        _check_magic(path)
        return path
    from edgedrive.data.dataset import UnsafePathError, safe_path

    try:
        # A metadata.yaml or .mcap that is a link may point anywhere: never read it.
        meta = safe_path(path, METADATA_FILE)
        mcaps = sorted(safe_path(path, f.name) for f in path.glob("*.mcap"))
    except UnsafePathError as err:
        raise BagError(f"{err.path}: {err.reason}: {err.detail}") from None
    if not meta.is_file():
        if mcaps:
            raise BagError(
                f"{path}: missing {METADATA_FILE}; the recording was probably interrupted. "
                f"Run `edgedrive bag recover {path}` to rebuild it from its complete chunks."
            )
        raise BagError(f"{path}: not a rosbag2 directory (no {METADATA_FILE}, no .mcap file)")
    storage = _bag_metadata(meta).get("storage_identifier")
    if storage == "mcap":
        for f in mcaps:
            _check_magic(f)
    elif storage != "sqlite3":
        raise BagError(f"{meta}: storage_identifier {storage!r}; expected mcap or sqlite3")
    return path


def _bag_metadata(meta: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a metadata.yaml, read within the limits
    of the project's YAML loader."""
    try:
        info = load_yaml(meta)
    except ConfigError as err:
        raise BagError(f"{meta}: not a rosbag2 metadata file ({err})") from None
    body = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    if not isinstance(body, dict) or "storage_identifier" not in body:
        raise BagError(
            f"{meta}: not a rosbag2 metadata file (expected a rosbag2_bagfile_information "
            "mapping with a storage_identifier)"
        )
    return body


def _custom_data(path: Path) -> dict[str, str]:
    """metadata.yaml's ``custom_data`` of a bag folder, or the copy inside a finished .mcap."""
    if path.is_dir():
        data = _bag_metadata(path / METADATA_FILE).get("custom_data")
        return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}
    try:
        with open(path, "rb") as fh:
            for m in make_reader(fh).iter_metadata():
                if m.name == "rosbag2":
                    text = m.metadata.get("serialized_metadata", "")
                    inner = load_yaml_text(text, f"{path} (rosbag2 metadata record)") or {}
                    data = inner.get("custom_data") if isinstance(inner, dict) else None
                    return {str(k): str(v) for k, v in (data or {}).items()}
    except Exception:  # a foreign or unfinished file simply has none
        return {}
    return {}


def _check_magic(f: Path) -> None:
    with open(f, "rb") as fh:
        head = fh.read(8)
        tail = b""
        if f.stat().st_size >= 16:
            fh.seek(-8, io.SEEK_END)
            tail = fh.read(8)
    if head != b"\x89MCAP0\r\n":
        raise BagError(f"{f}: not an MCAP file (bad magic bytes)")
    if tail != b"\x89MCAP0\r\n":
        raise BagError(
            f"{f}: truncated MCAP file (no footer; the recording did not finish). "
            f"Run `edgedrive bag recover {f.parent}` to rebuild it from its complete chunks."
        )


def _open_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    target = _locate(path)
    reader = AnyReader([target], default_typestore=bm.typestore())
    try:
        reader.open()
    except Exception as err:  # rosbags raises several kinds; all mean "cannot read this bag"
        raise BagError(f"{path}: cannot open bag: {err}") from None
    return reader


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Yield ``(topic, stamp_s, msg)`` in log-time order, converted to edgedrive types.

    Image (CompressedImage decoded with OpenCV), LaserScan, Twist (also from TwistStamped),
    Odometry, CarCommand and the ground-truth dict come back as edgedrive objects; other types
    as rosbags' decoded message. ``topics`` restricts the topics (an unknown name is an error).
    A missing, truncated or foreign bag raises :class:`BagError`.
    """
    p = Path(path)
    reader = _open_reader(p)
    try:
        wanted = None if topics is None else set(topics)
        conns = reader.connections
        if wanted is not None:
            missing = sorted(wanted - {c.topic for c in conns})
            if missing:
                have = ", ".join(sorted({c.topic for c in conns}))
                raise BagError(f"{p}: no topic(s) {', '.join(missing)} in bag (has: {have})")
            conns = [c for c in conns if c.topic in wanted]
        it = reader.messages(connections=conns)
        while True:
            try:
                conn, ts, raw = next(it)
            except StopIteration:
                return
            except Exception as err:
                raise BagError(
                    f"{p}: corrupt bag data: {err}. `edgedrive bag info {p}` lists the damage; "
                    f"`edgedrive bag recover {p}` keeps every intact chunk"
                ) from None
            try:
                obj = bm.from_ros(conn.msgtype, reader.deserialize(raw, conn.msgtype))
            except Exception as err:
                raise BagError(
                    f"{p}: cannot decode {conn.msgtype} on {conn.topic} at {ts * 1e-9:.9f} s: {err}"
                ) from None
            yield BagMessage(conn.topic, ts * 1e-9, obj)
    finally:
        reader.close()


def bag_info(path: str | Path, check: bool = True) -> dict[str, Any]:
    """Topics (type, count), start and duration (s) of a bag, and whether it can be trusted.

    ``interrupted`` is how a recording was stopped early (None if it was not), ``recovered``
    what :func:`recover` did to make it. With ``check`` every chunk's CRC is verified (the whole
    file is read): ``damage`` lists the damaged spans (see :func:`check_mcap`) and ``damaged``
    says whether there are any.
    """
    p = Path(path)
    reader = _open_reader(p)
    try:
        topics = {
            name: {"type": info.msgtype, "count": info.msgcount}
            for name, info in reader.topics.items()
        }
        info: dict[str, Any] = {
            "path": str(p),
            "topics": topics,
            "messages": sum(v["count"] for v in topics.values()),
            "start_s": reader.start_time * 1e-9,
            "duration_s": (reader.end_time - reader.start_time) * 1e-9,
        }
    finally:
        reader.close()
    custom = _custom_data(p)
    info["interrupted"] = custom.get(INTERRUPTED_KEY)
    info["recovered"] = custom.get(RECOVERED_KEY)
    if check:
        files = [p] if p.is_file() else sorted(p.glob("*.mcap"))
        damage = [d for f in files for d in check_mcap(f).damaged]
        info["damage"] = [d.describe() for d in damage]
        info["damaged"] = bool(damage)
    return info
