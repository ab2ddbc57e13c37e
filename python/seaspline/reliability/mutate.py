"""Byte- and text-level damage to a valid input: truncation, bit flips, inserted garbage,
NaN/inf/huge numbers, wrong types, swapped (out-of-order) and duplicated lines."""

from __future__ import annotations

import random
import re
from collections.abc import Callable

_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
#: Values put in place of a number: non-finite, huge, wrong types, empty.
BAD_VALUES = (
    b"nan", b"NaN", b"inf", b"-inf", b"Infinity", b"1e308", b"1e309", b"-1e400",
    b"99999999999999999999999", b"0", b"-1", b'"x"', b"null", b"true", b"[]", b"{}", b"", b"0x1F",
)  # fmt: skip


def truncate(data: bytes, rng: random.Random) -> bytes:
    """The first k bytes (0 <= k < len)."""
    return data[: rng.randrange(max(len(data), 1))]


def flip_bits(data: bytes, rng: random.Random) -> bytes:
    """1-8 random bits flipped."""
    if not data:
        return data
    b = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def insert_garbage(data: bytes, rng: random.Random) -> bytes:
    """1-64 random bytes inserted at a random place."""
    i = rng.randrange(len(data) + 1)
    return data[:i] + rng.randbytes(rng.randint(1, 64)) + data[i:]


def bad_number(data: bytes, rng: random.Random) -> bytes:
    """One number replaced by a value from :data:`BAD_VALUES`."""
    found = list(_NUMBER.finditer(data))
    if not found:
        return insert_garbage(data, rng)
    m = rng.choice(found)
    return data[: m.start()] + rng.choice(BAD_VALUES) + data[m.end() :]


def swap_lines(data: bytes, rng: random.Random) -> bytes:
    """Two lines swapped (rows out of time order) or one duplicated or deleted."""
    lines = data.split(b"\n")
    if len(lines) < 3:
        return flip_bits(data, rng)
    i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
    op = rng.randrange(3)
    if op == 0:
        lines[i], lines[j] = lines[j], lines[i]
    elif op == 1:
        lines.insert(i, lines[j])
    else:
        del lines[i]
    return b"\n".join(lines)


MUTATORS: tuple[Callable[[bytes, random.Random], bytes], ...] = (
    truncate,
    flip_bits,
    insert_garbage,
    bad_number,
    swap_lines,
)


def mutate(data: bytes, rng: random.Random, binary: bool = False) -> tuple[bytes, str]:
    """One to three damages (text ones too unless ``binary``); returns the bytes and their names."""
    pool = MUTATORS[:3] if binary else MUTATORS
    names = []
    for _ in range(rng.choice((1, 1, 2, 3))):
        m = rng.choice(pool)
        data = m(data, rng)
        names.append(m.__name__)
    return data, "+".join(names)
