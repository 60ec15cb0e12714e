"""Scan GPMF payloads: the data items of every stream with the metadata that applies to them.

A payload is KLV (key, type, size, repeat, value) items nested as DEVC (a device) > STRM
(a stream) > items. Sticky metadata: STNM, SIUN, UNIT, SCAL, TYPE, ORIN, MTRX (and GPSF/GPSP)
last seen in a stream apply to its later payloads until replaced; `dashvo.telemetry.streams`
keeps them per stream.
"""

from __future__ import annotations

import calendar
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dashvo.errors import FormatError
from dashvo.telemetry import klv

# keys inside a STRM that describe the data rather than being the data
META_KEYS = frozenset({
    "STMP", "TSMP", "STNM", "SIUN", "UNIT", "SCAL", "TYPE", "ORIN", "ORIO", "MTRX", "TMPC",
    "EMPT", "TICK", "TOCK", "GPSF", "GPSP", "GPSU", "GPSA", "VPTS", "TIMO", "DVID", "DVNM",
    "QUAN", "RMRK", "DISP",
})
# GPMF types that hold numbers ('c', 'U' are text, 'F' a FourCC, 'G' a UUID, '?' a struct)
NUMERIC_TYPES = frozenset("bBdfjJlLqQsS")
STICKY = ("STNM", "SIUN", "UNIT", "SCAL", "TYPE", "ORIN", "ORIO", "MTRX", "GPSF", "GPSP")


@dataclass
class Payload:
    """One GPMF payload: bytes `buf[start:end]` and its packet times (s) if known."""

    buf: bytes
    start: int = 0
    end: int | None = None
    t_in: float | None = None
    t_out: float | None = None


class Chunk(NamedTuple):
    """One data item of a stream in one payload, with the sticky metadata then in force."""

    payload: int
    type: str
    size: int
    repeat: int
    offset: int
    meta: dict
    stmp: int | None
    tsmp: int | None


def parse_gpsu(s: str) -> float:
    """GPSU 'yymmddhhmmss.sss' (UTC) -> seconds since 1970."""
    s = s.strip()
    try:
        yy, mo, dd, hh, mi = (int(s[i:i + 2]) for i in range(0, 10, 2))
        sec = float(s[10:])
        if not (0 <= hh < 24 and 0 <= mi < 60 and 0 <= sec < 61 and 1 <= dd <= 31):
            raise ValueError(s)
        return calendar.timegm((2000 + yy, mo, dd, hh, mi, 0)) + sec
    except ValueError as exc:
        raise FormatError(f"GPSU time {s!r} is not yymmddhhmmss.sss") from exc


def meta_value(buf: bytes, item: klv.Klv):
    if item.key in ("STNM", "TYPE", "ORIN", "ORIO"):
        return klv.text(buf, item)
    if item.key in ("SIUN", "UNIT"):
        return klv.strings(buf, item) if item.repeat > 1 else [klv.text(buf, item)]
    if item.key == "GPSU":
        return parse_gpsu(klv.text(buf, item))
    if item.key in ("SCAL", "MTRX", "GPSF", "GPSP") and item.type not in NUMERIC_TYPES:
        raise FormatError(f"{item.key} must hold numbers, not type {item.type!r}")
    if item.type in "cUF":
        return klv.text(buf, item)
    if item.type == "?":
        return None
    v = klv.values(buf, item)
    if item.key in ("SCAL", "MTRX"):
        return np.asarray(v, dtype=np.float64).ravel()
    if item.key in ("GPSF", "GPSP") and v.size != 1:
        raise FormatError(f"{item.key} must be one number, not {v.size}")
    return v.ravel()[0].item() if v.size == 1 else v.ravel()


def _bad(buf, off: int, limit: int) -> FormatError:
    key, typ, size, rep = klv.HEADER.unpack_from(buf, off)
    if key.translate(None, klv.KEY_CHARS) or typ not in klv.TYPE_CODES:
        return FormatError(f"not GPMF data at byte {off} (key {key!r})")
    return FormatError(f"GPMF item {key.decode('latin-1')} at byte {off} is truncated "
                       f"({size * rep} bytes announced, {limit - off - 8} left)")


_META_B = {k.encode(): k for k in META_KEYS}
_STICKY_B = {k.encode() for k in STICKY} | {b"GPSU"}


# C901 (complexity) accepted: the reader's hot path, in one function on purpose (see the docstring)
def scan_payload(p: Payload, memo: dict) -> list[tuple]:  # noqa: C901
    """Scan one payload without building a tree: (device, key, type, size, repeat, offset,
    new sticky values, STMP, TSMP) per data item; `memo` keeps decoded sticky values across
    payloads (an unchanged SCAL is then the same object). Raises FormatError on a broken
    header or length. (The three nested loops are written out in one function on purpose:
    this is the reader's hot path, and a call per KLV item costs more than the rest.)"""
    buf = p.buf
    unpack = klv.HEADER.unpack_from
    chars = klv.KEY_CHARS
    types = klv.TYPE_CODES
    meta_b = _META_B
    sticky_b = _STICKY_B
    end = len(buf) if p.end is None else p.end
    out: list[tuple] = []
    off = p.start
    while off + 8 <= end:
        key, typ, size, rep = unpack(buf, off)
        if key == b"\0\0\0\0" and typ == 0:
            break
        d0 = off + 8
        if key.translate(None, chars) or typ not in types or d0 + size * rep > end:
            raise _bad(buf, off, end)
        off = d0 + ((size * rep + 3) & ~3)
        if key != b"DEVC" or typ != 0:
            continue
        dev_end = d0 + size * rep
        dev_name = "?"
        o = d0
        while o + 8 <= dev_end:
            k2, t2, s2, r2 = unpack(buf, o)
            d2 = o + 8
            if k2.translate(None, chars) or t2 not in types or d2 + s2 * r2 > dev_end:
                raise _bad(buf, o, dev_end)
            o = d2 + ((s2 * r2 + 3) & ~3)
            if k2 == b"DVNM":
                dev_name = bytes(buf[d2:d2 + s2 * r2]).split(b"\0")[0].decode("latin-1")
            elif k2 == b"STRM" and t2 == 0:
                s_end = d2 + s2 * r2
                local: dict = {}
                stmp = tsmp = None
                q = d2
                while q + 8 <= s_end:
                    k3, t3, s3, r3 = unpack(buf, q)
                    d3 = q + 8
                    n3 = s3 * r3
                    if k3.translate(None, chars) or t3 not in types or d3 + n3 > s_end:
                        raise _bad(buf, q, s_end)
                    q = d3 + ((n3 + 3) & ~3)
                    if k3 in meta_b:
                        if k3 == b"STMP" and s3 == 8:
                            stmp = int.from_bytes(buf[d3:d3 + 8], "big")
                        elif k3 == b"TSMP" and s3 == 4:
                            tsmp = int.from_bytes(buf[d3:d3 + 4], "big")
                        elif k3 == b"EMPT":
                            local["EMPT"] = local.get("EMPT", 0) + 1
                        elif k3 in sticky_b:
                            ks = meta_b[k3]
                            raw = bytes(buf[d3:d3 + n3])
                            mk = (ks, t3, s3, r3, raw)
                            val = memo.get(mk, memo)
                            if val is memo:
                                val = meta_value(raw, klv.Klv(ks, chr(t3), s3, r3, 0))
                                if ks != "GPSU":
                                    memo[mk] = val
                            local[ks] = val
                    else:
                        ks = k3.decode("ascii")
                        out.append((dev_name, ks, chr(t3), s3, r3, d3, local, stmp, tsmp))
                        local = {}
    return out
