"""`dashvo evaluate ESTIMATE REFERENCE`: ATE, RPE and the KITTI metric, as a table/JSON/plots."""

from __future__ import annotations

import argparse
import math

from dashvo.validate import flag

FORMAT_CHOICES = ["tum", "kitti", "euroc", "csv"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="compare a trajectory with a reference (ATE, RPE, KITTI metric)",
        description="Compare an estimated trajectory with a reference. Formats: TUM, KITTI "
                    "(3x4 per line; times from --times or --fps), EuRoC ground-truth CSV, "
                    "dashvo trajectory.csv; detected from the file unless given.")
    p.add_argument("estimate", help="estimated trajectory file")
    p.add_argument("reference", help="reference (ground-truth) trajectory file")
    p.add_argument("--est-format", choices=FORMAT_CHOICES, help="format of ESTIMATE")
    p.add_argument("--ref-format", choices=FORMAT_CHOICES, help="format of REFERENCE")
    p.add_argument("--times", metavar="FILE",
                   help="times file (one per line, s) for KITTI files without times")
    p.add_argument("--est-times", metavar="FILE", help="times file for a KITTI ESTIMATE only")
    p.add_argument("--ref-times", metavar="FILE", help="times file for a KITTI REFERENCE only")
    p.add_argument("--fps", type=flag(0, 1000, lo_open=True),
                   help="frame rate giving KITTI files times (frame / fps)")
    p.add_argument("--by-index", action="store_true",
                   help="pair poses by frame index instead of timestamp")
    p.add_argument("--t-max-diff", type=flag(0, 1e6, lo_open=True), default=0.01, metavar="S",
                   help="largest time difference of a pair, s (default 0.01)")
    p.add_argument("--t-offset", type=flag(-1e10, 1e10), default=0.0, metavar="S",
                   help="time offset added to the estimate's times, s (default 0)")
    p.add_argument("--align", choices=["none", "se3", "sim3", "scale"], default="sim3",
                   help="alignment of the estimate onto the reference (default sim3)")
    p.add_argument("--align-frames", type=flag(1, 1e9, integer=True), metavar="N",
                   help="fit the alignment on the first N pairs only")
    p.add_argument("--delta", type=flag(0, 1e9, lo_open=True), default=1.0,
                   help="RPE step (default 1)")
    p.add_argument("--delta-unit", choices=["frames", "m"], default="frames",
                   help="unit of --delta (default frames)")
    p.add_argument("--skip-fill", action="store_true",
                   help="leave out the reference's constant-motion fill at its start or end "
                        "(poses that repeat one motion exactly: filled in, not measured; "
                        "KITTI 00 begins with 14) and evaluate from the first measured pose")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--plot", metavar="DIR", help="write plots (PNG) into DIR")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.set_defaults(func=run)


def _f(v: float, nd: int = 4) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def fill_lines(d: dict) -> list[str]:
    """What `EvaluationResult.to_dict()` says of the reference's constant-motion fill."""
    from dashvo.evaluation.reference_fill import spans_text

    spans = d.get("reference_fill") or []
    if not spans:
        return []
    where = spans_text(spans)
    kept = d.get("kept_pairs")
    tail = (f"pairs {kept[0]}-{kept[1] - 1} evaluated (--skip-fill)" if kept
            else "--skip-fill evaluates without it")
    return [f"reference: pairs {where} repeat one motion exactly (a constant-velocity fill, "
            f"not a measurement); {tail}"]


def format_table(d: dict) -> str:
    """Human-readable report of `EvaluationResult.to_dict()`."""
    a, r, k = d["ate_m"], d["rpe"], d["kitti"]
    lines = [
        f"pairs: {d['pairs']} (by {d['association']}; estimate {d['estimate_poses']} poses, "
        f"reference {d['reference_poses']})",
        f"alignment: {d['align']}"
        + (f" on the first {d['align_frames']} pairs" if d["align_frames"] else "")
        + f", scale {_f(d['alignment']['scale'], 6)}; sim3 scale {_f(d['sim3_scale'], 6)}",
        *fill_lines(d),
        "",
        "ATE (m)      rmse      mean    median       std       min       max",
        "         " + "".join(f"{_f(a[x]):>10}" for x in
                              ("rmse", "mean", "median", "std", "min", "max")),
        "",
        f"RPE, delta {r['delta']:g} {r['unit']} ({r['trans_m']['count']} pairs)"
        "      rmse      mean    median       max",
    ]
    for name, s in (("translation (m)", r["trans_m"]), ("translation (%)", r["trans_pct"]),
                    ("rotation (deg)", r["rot_deg"])):
        lines.append(f"  {name:<31}" + "".join(f"{_f(s[x]):>10}" for x in
                                               ("rmse", "mean", "median", "max")))
    lines.append("")
    if k["segments"]:
        lines.append(f"KITTI odometry: t_err {_f(k['t_err_pct'], 3)} %, r_err "
                     f"{_f(k['r_err_deg_per_100m'], 3)} deg/100 m ({k['segments']} segments)")
        lines.append("  length (m)  segments  t_err (%)  r_err (deg/100 m)")
        for x in k["per_length"]:
            lines.append(f"  {x['length']:>10.0f}  {x['count']:>8d}  {_f(x['t_err_pct'], 3):>9}"
                         f"  {_f(x['r_err_deg_per_100m'], 3):>17}")
    else:
        lines.append("KITTI odometry: n/a (path shorter than 100 m)")
    if d.get("plots"):
        lines.append("")
        lines += [f"plot: {p}" for p in d["plots"]]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from dashvo.errors import FormatError
    from dashvo.evaluation.report import EvalOptions, evaluate_files, write_plots
    from dashvo.outputs import refuse_existing, write_json
    from dashvo.trajectory.readers import read_times

    if args.json:
        refuse_existing(args.json, args.overwrite)
    if args.plot:
        from pathlib import Path

        from dashvo.evaluation.plots import PLOT_NAMES

        for name in PLOT_NAMES:
            refuse_existing(Path(args.plot) / name, args.overwrite)
    if args.fps is not None and args.fps <= 0:
        raise FormatError("--fps must be positive")
    shared = read_times(args.times) if args.times else None
    est_times = read_times(args.est_times) if args.est_times else shared
    ref_times = read_times(args.ref_times) if args.ref_times else shared
    opts = EvalOptions(align=args.align, align_frames=args.align_frames, by_index=args.by_index,
                       t_max_diff=args.t_max_diff, t_offset=args.t_offset, delta=args.delta,
                       delta_unit=args.delta_unit, skip_fill=args.skip_fill)
    result = evaluate_files(args.estimate, args.reference, opts, args.est_format,
                            args.ref_format, est_times, ref_times, args.fps)
    if args.plot:
        write_plots(result, args.plot)
    d = result.to_dict()
    print(format_table(d))
    if args.json:
        write_json(args.json, d)
        print(f"json: {args.json}")
    return 0
