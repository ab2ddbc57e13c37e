"""The integrity of an MCAP file, checked before its messages are read
(docs/decisions/31-ros-bag-import.md "Damaged MCAP bags").

rosbags reads MCAP chunks without checking their CRCs, and a record length damaged in the
middle of a file makes it try to allocate that length (a ``MemoryError`` for 8e18 bytes). So
every record is walked once with the mcap library, the format's reference reader: each
record's length bounded by the file's size, every chunk's records parsed, and the chunks' and
the data section's CRCs checked where the writer stored them (rosbag2's writer does by
default; rosbags' does not, and stores 0, "none"). A damaged file is refused with the byte
offset of the damage: nothing is imported from it.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import NamedTuple

from seaspline.errors import RosbagError


class McapIntegrity(NamedTuple):
    """What :func:`check_mcap` found in an intact file."""

    path: Path
    #: Records walked (chunks counted once, with their messages) and messages in them.
    records: int
    messages: int
    #: Chunks whose CRC was stored and matched, of all chunks.
    chunks_checked: int
    chunks: int
    #: The data section's CRC was stored and matched.
    data_crc_checked: bool
    #: The writer's ``library`` string from the header ("" if none).
    library: str

    @property
    def fully_checked(self) -> bool:
        """Every byte of the data was under a CRC (a damaged message would have been found)."""
        return self.data_crc_checked or (self.chunks > 0 and self.chunks_checked == self.chunks)

    def line(self) -> str:
        """One line for an import summary."""
        if self.fully_checked:
            return f"{self.path.name}: {self.messages} messages, CRCs checked"
        by = f" (written by {self.library})" if self.library else ""
        return (
            f"{self.path.name}: {self.messages} messages, record structure checked; no CRCs stored{by}, "
            "so damage inside a message cannot be detected"
        )


def check_mcap(path: str | os.PathLike[str]) -> McapIntegrity:
    """Walk every record of the MCAP file ``path``.

    Raises
    ------
    RosbagError
        The file is not MCAP, is cut short, or is damaged (a record longer than the file, a
        record that does not parse, a CRC that does not match); the message names the byte
        offset where reading stopped.
    """
    from mcap.exceptions import McapError
    from mcap.records import Chunk, DataEnd, Header, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    p = Path(path)
    size = p.stat().st_size
    records = messages = chunks = checked = 0
    data_crc = False
    library = ""
    with open(p, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True, emit_chunks=True, record_size_limit=size)
        try:
            for rec in reader.records:
                records += 1
                if isinstance(rec, Header):
                    library = rec.library
                elif isinstance(rec, Chunk):
                    chunks += 1
                    inner = breakup_chunk(rec, validate_crc=True)
                    checked += rec.uncompressed_crc != 0
                    messages += sum(isinstance(r, Message) for r in inner)
                elif isinstance(rec, Message):
                    messages += 1
                elif isinstance(rec, DataEnd):
                    data_crc = rec.data_section_crc != 0
        except (McapError, EOFError, ValueError, OverflowError, struct.error, UnicodeDecodeError) as exc:
            what = str(exc) or type(exc).__name__
            raise RosbagError(
                f"{p}: cannot read the bag: damaged or truncated MCAP at byte {fh.tell()} of {size} "
                f"({type(exc).__name__}: {what}); nothing imported"
            ) from None
    return McapIntegrity(p, records, messages, checked, chunks, data_crc, library)


def mcap_files(bag: Path) -> list[Path]:
    """The MCAP files of a bag: the file itself, or those in a ROS 2 bag folder."""
    if bag.is_file():
        return [bag] if bag.suffix == ".mcap" else []
    return sorted(q for q in bag.glob("*.mcap") if q.is_file())
