"""Read GPMF payloads from an MP4/MOV (PyAV, the `gpmd` data track) or a raw GPMF file."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from dashvo.errors import FormatError, InputError
from dashvo.telemetry import klv
from dashvo.telemetry.streams import DEFAULT_KEYS, Payload, Telemetry, assemble

RAW_SUFFIXES = (".bin", ".raw", ".gpmf")


def read_telemetry(path: str | os.PathLike, keys=DEFAULT_KEYS, timing: str = "fit") -> Telemetry:
    """Read and assemble the GPMF track of a video or a raw GPMF file.

    Raises InputError (unreadable file), FormatError (no GPMF, nothing parseable). A payload
    that is truncated or corrupt is skipped with a message in `Telemetry.warnings`.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    warnings: list[str] = []
    head = p.open("rb").read(8)
    if p.suffix.lower() in RAW_SUFFIXES or head[:4] == b"DEVC":
        payloads = read_raw_payloads(p.read_bytes(), warnings, str(p))
    else:
        payloads = read_mp4_payloads(p, warnings)
    if not payloads:
        raise FormatError(f"{p}: no readable GPMF payload" +
                          (f" ({warnings[0]})" if warnings else ""))
    tel = assemble(payloads, str(p), keys=keys, timing=timing)
    tel.warnings[:0] = warnings
    return tel


# C901 (complexity) accepted: demux, then fill in missing packet times, in one pass
def read_mp4_payloads(path: Path, warnings: list[str]) -> list[Payload]:  # noqa: C901
    """The packets of the GoPro metadata track, timed on the video clock (s)."""
    import av

    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise InputError(f"{path} is not a readable video file ({exc})") from exc
    with container:
        stream = _find_gpmd(container)
        if stream is None:
            raise FormatError(f"{path} has no GoPro GPMF metadata track (gpmd)")
        # the demuxer then skips the other streams' data instead of reading the whole file
        # (max-heromode.mp4: 0.9 MB read instead of 4.7 MB); older PyAV lacks Stream.discard
        for other in container.streams:
            if other is not stream:
                with contextlib.suppress(AttributeError, TypeError):
                    other.discard = av.stream.Discard.all
        video_t0 = 0.0
        if container.streams.video:
            v = container.streams.video[0]
            if v.start_time is not None and v.time_base is not None:
                video_t0 = float(v.start_time * v.time_base)
        tb = stream.time_base
        payloads: list[Payload] = []
        for pkt in _demux(container, stream, warnings):
            buf = bytes(pkt)
            if not buf:
                continue
            t_in = float(pkt.pts * tb) - video_t0 if pkt.pts is not None else None
            dur = float(pkt.duration * tb) if pkt.duration else None
            payloads.append(Payload(buf, 0, len(buf), t_in,
                                    t_in + dur if dur and t_in is not None else None))
    if payloads and any(p.t_out is None for p in payloads):
        # no durations: each payload ends where the next begins
        for a, b in zip(payloads, payloads[1:]):
            a.t_out = b.t_in if a.t_out is None else a.t_out
        last, first_t = payloads[-1], payloads[0].t_in
        if last.t_out is None and last.t_in is not None and first_t is not None:
            last.t_out = last.t_in + (last.t_in - first_t) / max(1, len(payloads) - 1)
        if any(p.t_in is None or p.t_out is None for p in payloads):
            warnings.append("gpmd packets have no times: using nominal 1.001 s payloads")
            for j, p in enumerate(payloads):
                p.t_in, p.t_out = j * 1.001, (j + 1) * 1.001
    return payloads


def _demux(container, stream, warnings):
    import av

    try:
        yield from container.demux(stream)
    except av.error.FFmpegError as exc:
        warnings.append(f"video container is damaged, metadata read up to the damage ({exc})")


def _find_gpmd(container):
    """The data stream holding GPMF: handler 'GoPro MET' or codec tag gpmd or DEVC packets."""
    data = [s for s in container.streams if s.type == "data"]
    for s in data:
        handler = (s.metadata or {}).get("handler_name", "")
        if "GoPro MET" in handler:
            return s
    for s in data:
        try:
            for pkt in container.demux(s):
                if pkt.size:
                    if bytes(pkt)[:4] == b"DEVC":
                        container.seek(0)
                        return s
                    break
        except Exception:  # noqa: BLE001 - probing only
            pass
        container.seek(0)
    return None


def read_raw_payloads(data: bytes, warnings: list[str], name: str = "") -> list[Payload]:
    """Split a raw GPMF file (concatenated payloads) into payloads by repeating DEVC ids.

    Only the DEVC headers (and their DVID) are read here; stops at the first truncated or
    corrupt DEVC header with a warning, keeping what came before.
    """
    if data[:4] != b"DEVC":
        raise FormatError(f"{name}: not a GPMF file (does not start with DEVC)")
    payloads: list[Payload] = []
    seen: set[bytes] = set()
    cur_start = 0
    off = 0
    end = len(data)
    unpack = klv.HEADER.unpack_from
    while off + 8 <= end:
        key, typ, size, repeat = unpack(data, off)
        if key == b"\0\0\0\0" and typ == 0:
            break
        length = size * repeat
        if key != b"DEVC" or typ != 0:
            warnings.append(f"corrupt GPMF at byte {off} (key {key!r}); stopped there")
            break
        if off + 8 + length > end:
            warnings.append(f"GPMF data truncated at byte {off} (a {length}-byte DEVC, "
                            f"{end - off - 8} bytes left); stopped there")
            break
        dvid = b""
        body_end = off + 8 + length
        if length >= 8 and data[off + 8:off + 12] == b"DVID":  # its DVID lies inside it
            _, _, s2, r2 = unpack(data, off + 8)
            dvid = data[off + 16:min(off + 16 + s2 * r2, body_end)]
        if dvid in seen:
            payloads.append(Payload(data, cur_start, off))
            seen = set()
            cur_start = off
        seen.add(dvid)
        off += 8 + ((length + 3) & ~3)
    if off > cur_start:
        payloads.append(Payload(data, cur_start, off))
    return payloads
