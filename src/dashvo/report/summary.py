"""Write a run's files: trajectories, CSV, plot, the camera and summary.json (each whole or
not at all)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dashvo.camera.io import write_camera
from dashvo.outputs import write_json
from dashvo.report.plots import plot_trajectory
from dashvo.runner import PipelineResult
from dashvo.trajectory.writers import write_kitti, write_trajectory_csv, write_tum


def write_run_outputs(result: PipelineResult, out: Path, summary: dict,
                      other_files: dict[str, Path] | None = None) -> dict[str, Path]:
    """The trajectory files, the plot and summary.json (`summary` with the list of outputs
    added) in `out`; returns them by name. `other_files` (written by other stages) are
    listed in the summary too."""
    rec = result.records
    times = [r.time for r in rec]
    poses = [r.pose for r in rec]
    # the camera the run assumed, at the processing size (`--camera` takes it back for the
    # same video): a guess can be looked at, refined or compared; its source is in summary
    write_camera(out / "camera.yaml", result.camera)
    files = {
        "tum": write_tum(out / "trajectory.tum", times, poses),
        "kitti": write_kitti(out / "trajectory.kitti", poses),
        "csv": write_trajectory_csv(out / "trajectory.csv", [r.__dict__ for r in rec]),
        "camera": out / "camera.yaml",
    }
    lost = np.array([r.state == "lost" for r in rec])
    name = Path(result.source.path).name
    title = (f"{name}: {len(rec)} frames, path {result.path_length:.1f} {result.unit}"
             + ("  (camera guessed)" if result.camera.is_guess else ""))
    files["plot"] = plot_trajectory(out / "trajectory.png", result.positions, title,
                                    unit=result.unit, lost=lost)
    summary = dict(summary)
    files.update(other_files or {})
    summary["outputs"] = {k: (v.relative_to(out).as_posix() if v.is_relative_to(out) else v.name)
                          for k, v in files.items()} | {"summary": "summary.json"}
    files["summary"] = write_json(out / "summary.json", summary)
    return files

