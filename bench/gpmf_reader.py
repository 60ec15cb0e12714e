"""Benchmark the GPMF reader on a one-hour track built from real samples.

Builds two raw GPMF files in a temp folder and times `read_telemetry` + the GPS track on each
(best of 3; wall and process CPU time, the latter less sensitive to other load):
  - hero11: the HERO11 stream (GPS5 + GPS9, 2 payloads/s) repeated until it spans an hour;
  - max: the GoPro MAX payloads of max-heromode.mp4 (200 Hz ACCL/GYRO, 18 Hz GPS5, 30 Hz
    CORI/IORI/GRAV, 1 payload/s) repeated to 3600 payloads.
Usage: DASHVO_DATA=/work/shared/data python bench/gpmf_reader.py
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path


def _build(data_dir: Path, tmp: Path) -> dict[str, tuple[Path, float]]:
    import av

    out = {}
    h11 = (data_dir / "gpmf_streams" / "hero11.bin").read_bytes()
    span = 339.1  # seconds of GPS in hero11.bin
    reps = int(3600 / span) + 1
    p = tmp / "hero11_1h.bin"
    p.write_bytes(h11 * reps)
    out["hero11"] = (p, reps * span)
    with av.open(str(data_dir / "gopro" / "max-heromode.mp4")) as c:
        s = next(s for s in c.streams if s.type == "data"
                 and "GoPro MET" in s.metadata.get("handler_name", ""))
        packets = [bytes(pkt) for pkt in c.demux(s) if pkt.size]
    reps = 3600 // len(packets) + 1
    p = tmp / "max_1h.bin"
    p.write_bytes(b"".join(packets) * reps)
    out["max"] = (p, reps * len(packets) * 1.001)
    return out


def main() -> int:
    from dashvo.telemetry.gps import track_from_telemetry
    from dashvo.telemetry.source import read_telemetry

    data_dir = Path(os.environ.get("DASHVO_DATA", "../shared/data"))
    if not (data_dir / "gpmf_streams").is_dir():
        print(f"no data at {data_dir} (set DASHVO_DATA)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as td:
        for name, (path, span) in _build(data_dir, Path(td)).items():
            best = cpu = float("inf")
            for _ in range(3):
                t0, c0 = time.perf_counter(), time.process_time()
                tel = read_telemetry(path)
                track = track_from_telemetry(tel, min_fix=0, max_dop=None)
                best = min(best, time.perf_counter() - t0)
                cpu = min(cpu, time.process_time() - c0)
            samples = sum(s.count for s in tel.streams.values())
            decoded = sum(len(s.values) for s in tel.streams.values() if s.values is not None)
            print(f"{name}: {path.stat().st_size / 1e6:.1f} MB, {span / 60:.0f} min, "
                  f"{tel.n_payloads} payloads, {len(track)} GPS points, {decoded} decoded "
                  f"samples ({samples} in all streams): parse {best:.2f} s wall, {cpu:.2f} s CPU, "
                  f"{len(track) / best:,.0f} GPS points/s, {decoded / best:,.0f} samples/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
