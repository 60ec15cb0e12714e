"""`dashvo telemetry`: what a GoPro file's GPMF track holds; GPS to GPX/CSV, sensors to CSV."""

from __future__ import annotations

import argparse
import sys

from dashvo.validate import flag


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "telemetry", help="read GoPro GPMF telemetry (GPS, IMU); export GPX/CSV",
        description="Print the streams of a GoPro MP4/MOV metadata track or a raw GPMF file "
                    "(.bin/.raw): sample counts, rates, GPS fix quality, time span and path "
                    "length; export the GPS track (GPX 1.1, CSV) and sensor streams (CSV). "
                    "GPS points without the required fix or with a DOP above the limit are "
                    "dropped and counted.")
    p.add_argument("input", metavar="VIDEO_OR_GPMF", help="GoPro video or raw GPMF file")
    p.add_argument("--gpx", metavar="FILE", help="write the GPS track as GPX 1.1")
    p.add_argument("--csv", metavar="FILE", help="write the GPS track as CSV")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--sensors-csv", metavar="DIR",
                   help="write ACCL, GYRO, CORI (those present) as DIR/<KEY>.csv")
    p.add_argument("--min-fix", type=int, default=3, choices=(0, 2, 3),
                   help="drop GPS points with a lower fix (0 none, 2 2D, 3 3D; default 3)")
    p.add_argument("--max-dop", type=flag(-1e6, 1e6), default=5.0,
                   help="drop GPS points with a larger dilution of precision (default 5.0; "
                        "GoPro's GPSP is DOP x 100); a negative value keeps all")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.set_defaults(func=run)


# C901 (complexity) accepted: one branch per output asked for, each refused or written
def run(args: argparse.Namespace) -> int:  # noqa: C901
    from pathlib import Path

    from dashvo.errors import FormatError
    from dashvo.outputs import refuse_existing, write_json
    from dashvo.telemetry.gps import empty_track_reason, implausible_warning, track_from_telemetry
    from dashvo.telemetry.gpx import write_gpx, write_sensor_csvs, write_track_csv
    from dashvo.telemetry.report import summary_text, telemetry_summary
    from dashvo.telemetry.settings import read_gopro_settings
    from dashvo.telemetry.source import read_telemetry

    for f in (args.gpx, args.csv, args.json):
        if f:
            refuse_existing(f, args.overwrite)
    sensor_keys = ("ACCL", "GYRO", "CORI")
    if args.sensors_csv:
        for k in sensor_keys:
            refuse_existing(Path(args.sensors_csv) / f"{k}.csv", args.overwrite)
    max_dop = None if args.max_dop < 0 else args.max_dop
    tel = read_telemetry(args.input)
    for w in tel.warnings:
        print(f"dashvo telemetry: warning: {w}", file=sys.stderr)
    track, gps_error = None, None
    try:
        track = track_from_telemetry(tel, args.min_fix, max_dop)
        if len(track) == 0 and track.stats.get("total", 0):
            gps_error = empty_track_reason(track.stats)
    except FormatError as exc:
        gps_error = str(exc)
    if track is not None and implausible_warning(track):
        print(f"dashvo telemetry: warning: {implausible_warning(track)}", file=sys.stderr)
    summary = telemetry_summary(tel, track, gps_error, read_gopro_settings(args.input))
    if gps_error and track is not None:
        summary["gps"]["error"] = gps_error
    print(summary_text(summary))
    written = []
    if args.sensors_csv:
        written += [str(p) for p in write_sensor_csvs(args.sensors_csv, tel, sensor_keys,
                                                       args.overwrite)]
    if args.json:
        written.append(str(write_json(args.json, summary)))
    if args.gpx or args.csv:
        if gps_error or track is None or len(track) == 0:
            for w in written:
                print(f"wrote {w}")
            raise FormatError(f"{args.input}: no GPS track to write: {gps_error}")
        if args.gpx:
            written.append(str(write_gpx(args.gpx, track,
                                         name=", ".join(tel.devices) or "GoPro")))
        if args.csv:
            written.append(str(write_track_csv(args.csv, track)))
    for w in written:
        print(f"wrote {w}")
    return 0
