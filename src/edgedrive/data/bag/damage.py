"""Damage: scanning an MCAP file record by record, every chunk's CRC checked (:func:`check_mcap`)."""

from __future__ import annotations

import io
import mmap
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, Message
from mcap.records import Schema as McapSchema
from mcap.stream_reader import breakup_chunk

from edgedrive.data.bag.layout import (
    _MAGIC,
)
from edgedrive.data.bag_messages import BagError

# The records a resynchronization may land on: a chunk (trusted once its CRC matches) or the
# data section's end. Schema and channel records are not: a compressor stores such short
# records verbatim inside chunk data, so a damaged chunk's bytes hold look-alikes.
_SYNC = re.compile(rb"\x06[\x00-\xff]{5}\x00\x00\x00|\x0f\x04\x00\x00\x00\x00\x00\x00\x00")
_OPCODES: Final = frozenset(int(o) for o in Opcode)
# Larger than any chunk a recorder writes; a header claiming more is damaged (and decompressing
# to a size read from damaged bytes could exhaust the memory).
_MAX_CHUNK_BYTES: Final = 1 << 30


@dataclass(frozen=True)
class Damage:
    """Bytes of an MCAP file that could not be used: where, how many, why, and the log-time span
    (s) of the chunk when its header was still readable."""

    file: str
    offset: int
    length: int
    reason: str
    start_s: float | None = None
    end_s: float | None = None

    def describe(self) -> str:
        span = (
            f", messages {self.start_s:.3f}-{self.end_s:.3f} s"
            if self.start_s is not None and self.end_s is not None
            else ""
        )
        return f"{self.file}: {self.length} bytes at offset {self.offset}{span}: {self.reason}"


@dataclass
class McapCheck:
    """What a scan of one MCAP file found: damaged spans, the unfinished tail, how it ended."""

    file: str
    damaged: list[Damage] = field(default_factory=list)
    tail_bytes: int = 0
    complete: bool = False  # reached the data section's end record
    stop_reason: str = ""
    chunks: int = 0  # intact chunks

    @property
    def ok(self) -> bool:
        return self.complete and not self.damaged


class _Parsed(NamedTuple):
    """A record that read back: where it ends and what it holds (None: nothing to salvage)."""

    end: int
    records: list[Any] | None


class _BadChunk(NamedTuple):
    """A chunk whose framing is intact (its lengths agree) but whose content is not."""

    end: int
    reason: str


def _parse_record(mm: Any, pos: int, size: int, strict: bool) -> _Parsed | _BadChunk | str:
    """The record at ``pos``, parsed with mcap's record readers; a string says why it is not.

    ``strict`` (when resynchronizing) accepts only a chunk whose CRC matches, or the data end.
    """
    if size - pos < 9:
        return "a partial record header"
    opcode = mm[pos]
    length = int.from_bytes(mm[pos + 1 : pos + 9], "little")
    end = pos + 9 + length
    if opcode not in _OPCODES:
        return f"unknown record type 0x{opcode:02x}"
    if end > size:
        return f"a {Opcode(opcode).name.lower()} record that runs past the end of the file"
    if opcode == Opcode.DATA_END:
        return _Parsed(end, None) if length == 4 else "a damaged data-end record"
    if strict and opcode != Opcode.CHUNK:
        return "not a record to resynchronize on"
    if opcode not in (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
        return _Parsed(end, None)  # indexes, metadata, attachments: nothing to salvage
    name = Opcode(opcode).name.lower()
    stream = ReadDataStream(io.BytesIO(mm[pos + 9 : end]))
    try:
        if opcode == Opcode.CHUNK:
            chunk = Chunk.read(stream)
        elif opcode == Opcode.SCHEMA:
            rec: Any = McapSchema.read(stream)
        elif opcode == Opcode.CHANNEL:
            rec = McapChannel.read(stream)
        else:
            rec = Message.read(stream, length)
    except Exception as err:  # mcap's readers raise struct, EndOfFile and Unicode errors
        return f"a damaged {name} record ({type(err).__name__})"
    if stream.count != length:
        return f"a damaged {name} record (its fields do not add up to its length)"
    if opcode != Opcode.CHUNK:
        return _Parsed(end, [rec])
    # The chunk's own lengths agree, so its end is trusted even if its content is damaged.
    if chunk.uncompressed_size > _MAX_CHUNK_BYTES:
        return _BadChunk(end, f"a damaged chunk (claims {chunk.uncompressed_size} bytes)")
    try:
        return _Parsed(end, breakup_chunk(chunk, validate_crc=True))
    except Exception as err:  # CRC, decompression or record errors: all mean damage
        return _BadChunk(end, f"a damaged chunk ({type(err).__name__}: {str(err)[:120]})")


def _chunk_span(mm: Any, pos: int, size: int) -> tuple[float | None, float | None]:
    """The log-time span (s) a chunk header at ``pos`` claims, if it is readable."""
    if mm[pos] != Opcode.CHUNK or size - pos < 25:
        return None, None
    start = int.from_bytes(mm[pos + 9 : pos + 17], "little")
    end = int.from_bytes(mm[pos + 17 : pos + 25], "little")
    if start > end or end > 2**63:
        return None, None
    return start * 1e-9, end * 1e-9


def _resync(mm: Any, start: int, size: int) -> tuple[int, _Parsed] | None:
    """The first intact chunk (or the data end) at or after ``start``, parsed; or None."""
    for m in _SYNC.finditer(mm, start):
        got = _parse_record(mm, m.start(), size, strict=True)
        if isinstance(got, _Parsed):
            return m.start(), got
    return None


def _scan_mcap(path: Path, check: McapCheck) -> Iterator[list[Any]]:
    """Yield the records (schemas, channels, messages) of every intact chunk and top-level
    record of one MCAP file, in file order; fill ``check`` with what could not be used.

    A chunk whose CRC fails but whose framing is intact is skipped and counted, and reading
    goes on after it. Any other record that fails (a damaged header, unknown bytes) is counted
    as damage and reading resumes at the next intact chunk, searched from the end of the last
    record known to be good (a skipped index record may have had a wrong length). What is left
    at the end without any intact chunk is the unfinished tail.
    """
    size = path.stat().st_size
    if size < len(_MAGIC):
        check.tail_bytes, check.stop_reason = size, "shorter than the MCAP magic bytes"
        return
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[: len(_MAGIC)] != _MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic bytes)")
        pos = good_end = len(_MAGIC)
        while True:
            if pos >= size:
                check.stop_reason = "the file ends after its last complete record (no summary)"
                return
            got = _parse_record(mm, pos, size, strict=False)
            if isinstance(got, _BadChunk):
                check.damaged.append(
                    Damage(str(path), pos, got.end - pos, got.reason, *_chunk_span(mm, pos, size))
                )
                pos = good_end = got.end
                continue
            if isinstance(got, str):
                found = _resync(mm, good_end, size)
                span = _chunk_span(mm, pos, size)
                if found is None:
                    if "past the end" in got or "partial record header" in got:
                        check.stop_reason = f"an unfinished record at offset {pos}: {got}"
                        check.tail_bytes = size - good_end
                    else:
                        n = size - good_end
                        check.damaged.append(Damage(str(path), good_end, n, got, *span))
                        check.stop_reason = f"damaged from offset {good_end} to the end"
                    return
                nxt, parsed = found
                reason = f"{got}; resumed at offset {nxt}"
                check.damaged.append(Damage(str(path), good_end, nxt - good_end, reason, *span))
                pos, got = nxt, parsed
            if mm[pos] == Opcode.DATA_END:
                check.complete, check.stop_reason = True, "complete file"
                return
            if mm[pos] == Opcode.CHUNK:
                check.chunks += 1
            pos = good_end = got.end
            if got.records:
                yield got.records


def check_mcap(path: str | Path) -> McapCheck:
    """Verify every chunk's CRC and every record's framing of one MCAP file; nothing is kept."""
    p = Path(path)
    check = McapCheck(str(p))
    for _ in _scan_mcap(p, check):
        pass
    return check
