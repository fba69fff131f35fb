"""State logs as an attacker or a bad disk makes them: frames edited with valid checksums, zstd
bombs, flipped bytes. Written from the file layout in `sar_viz.runs.statelog`'s docstring and
RFC 8878 (the zstd frame format), not from the reader's code.

    file  := MAGIC (15 bytes) FORMAT_VERSION (1 byte) frame*
    frame := u32 meta_len, u32 body_len, u32 crc32(meta + body), meta (msgpack), body
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

PREFIX = 16
"""MAGIC and the version byte."""
TIB = 1 << 40
BOMB_ZEROS = 3 << 30
"""3 GiB of zeros: 24 576 RLE blocks of 128 KiB, 98 kB of zstd."""


@dataclass
class Frame:
    meta: dict[str, Any]
    body: bytes
    offset: int
    """Where it started in the file it was read from."""
    size: int
    """Its bytes in that file (head included)."""


def read_frames(data: bytes) -> list[Frame]:
    frames, pos = [], PREFIX
    while pos + 12 <= len(data):
        meta_len, body_len, _ = struct.unpack_from("<III", data, pos)
        start = pos + 12
        stop = start + meta_len + body_len
        meta = msgspec.msgpack.decode(data[start:start + meta_len])
        frames.append(Frame(meta, data[start + meta_len:stop], pos, stop - pos))
        pos = stop
    return frames


def write_frames(data: bytes, frames: list[Frame]) -> bytes:
    """The file's prefix and `frames`, each with its checksum made right."""
    out = bytearray(data[:PREFIX])
    for f in frames:
        head = msgspec.msgpack.encode(f.meta)
        crc = zlib.crc32(f.body, zlib.crc32(head))
        out += struct.pack("<III", len(head), len(f.body), crc) + head + f.body
    return bytes(out)


def step_frame(frames: list[Frame], step: int) -> int:
    """Index of the frame holding `step`."""
    return next(i for i, f in enumerate(frames)
                if f.meta.get("type") == "step" and f.meta["step"] == step)


def put_blob(frame: Frame, path: tuple[Any, ...], blob: bytes) -> None:
    """Point the reference at `path` in the frame's meta (e.g. ("record",), ("grids",
    "terrain", "layers", "mean")) to `blob`, appended to the body; a grid layer's entry keeps
    its encoding and width."""
    node: Any = frame.meta
    for key in path[:-1]:
        node = node[key]
    ref = node[path[-1]]
    placed = [len(frame.body), len(blob)]
    node[path[-1]] = ([ref[0], *placed, *ref[3:]] if isinstance(ref[0], str) else
                      [*placed, *ref[2:]])
    frame.body += blob


def zstd_rle(total: int, *, declare: int | None = None, byte: int = 0) -> bytes:
    """A zstd frame of `total` copies of `byte` as RLE blocks of 128 KiB (RFC 8878 3.1.1.2:
    a 3-byte block header, Last_Block | Block_Type = 1 (RLE) << 1 | Block_Size << 3, then the
    byte), so about 4 bytes per 128 KiB. `declare`: a Frame_Content_Size (8 bytes) to put in
    the frame header, true or not; None leaves it out (then a decoder cannot tell the size
    before decoding)."""
    out = bytearray(struct.pack("<I", 0xFD2FB528))
    window = (21 - 10) << 3  # Window_Descriptor: 2 MiB
    if declare is None:
        out += bytes([0x00, window])  # no content size, no checksum, not single-segment
    else:
        out += bytes([0xC0, window]) + struct.pack("<Q", declare)  # 8-byte content size
    block = 128 << 10
    n = max(1, total // block)
    for i in range(n):
        header = (1 if i == n - 1 else 0) | (1 << 1) | (block << 3)
        out += struct.pack("<I", header)[:3] + bytes([byte])
    return bytes(out)


def tebibyte_declaration() -> bytes:
    """A small zstd frame whose header says it holds 1 TiB."""
    return zstd_rle(128 << 10, declare=TIB)


def zeros_bomb(*, declared: bool = True) -> bytes:
    """~98 kB of zstd that decompress to 3 GiB of zeros: with its true size in the frame
    header (what zstd writes; a decoder that trusts it allocates 3 GiB), or without."""
    return zstd_rle(BOMB_ZEROS, declare=BOMB_ZEROS if declared else None)


def edit_log(path: Path, edit: Any) -> None:
    """Rewrite the log at `path` through `edit(frames)` (in place), checksums made right."""
    data = path.read_bytes()
    frames = read_frames(data)
    edit(frames)
    path.write_bytes(write_frames(data, frames))


def flip_byte(path: Path, frame_index: int, where: str = "body") -> int:
    """Flip one byte in the middle of a frame's meta or body (not its head: the checksum then
    tells); returns its offset in the file."""
    data = bytearray(path.read_bytes())
    f = read_frames(bytes(data))[frame_index]
    meta_len = struct.unpack_from("<I", data, f.offset)[0]
    start = f.offset + 12
    at = start + meta_len // 2 if where == "meta" or not f.body else (
        start + meta_len + len(f.body) // 2)
    data[at] ^= 0x5A
    path.write_bytes(bytes(data))
    return at
