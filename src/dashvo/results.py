"""What `dashvo.run` returns: the pipeline's result with its speed, its evaluation against
ground truth and its GPS check, as typed objects; `summary()` is summary.json's content."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dashvo.evaluation.result import EvaluationResult
from dashvo.motion.prior_motion import ImuPriorReport
from dashvo.runner import PipelineResult, summary_dict
from dashvo.speed.reference import speed_summary
from dashvo.speed.sample import SpeedSample
from dashvo.telemetry.gps import GpsTrack
from dashvo.trajectory.integrate import PoseRecord


@dataclass(frozen=True)
class SpeedCurve:
    """A reference speed over time for speed.png: `times` (M,) s, `speeds` (M,) in the run's
    speed unit."""

    label: str
    times: np.ndarray
    speeds: np.ndarray


@dataclass
class SpeedReport:
    """The speed stage's result: one sample per frame, the stage's settings (its
    `describe()`), the pitch the first motion estimates gave (deg, KCF), and the comparison
    with the ground truth's speed (`compare_speed`) when there was one."""

    samples: list[SpeedSample]
    unit_free: bool
    settings: dict[str, Any]
    pitch_from_motion_deg: float | None = None
    vs_ground_truth: dict[str, Any] | None = None
    reference: SpeedCurve | None = None  # the curve drawn over speed.png

    @property
    def unit(self) -> str:
        return "camera heights/s" if self.unit_free else "m/s"

    @property
    def speeds(self) -> np.ndarray:
        """(N,) the smoothed speed per frame."""
        return np.array([s.smoothed for s in self.samples], dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        """summary.json's `speed` section."""
        out = speed_summary(self.samples, self.unit_free, self.settings)
        if self.pitch_from_motion_deg is not None:
            out["pitch_from_motion_deg"] = round(self.pitch_from_motion_deg, 3)
        if self.vs_ground_truth is not None:
            out["vs_ground_truth"] = self.vs_ground_truth
        return out


@dataclass
class RunEvaluation:
    """The run against its ground truth (`--ground-truth`, or a KITTI sequence's poses.txt).
    `result` is None when the reference could not be used; `skipped` then says why."""

    reference: str
    reference_source: str  # "--ground-truth" or "sequence poses.txt"
    result: EvaluationResult | None = None
    skipped: str | None = None
    plots: list[Path] = field(default_factory=list)  # in the final output folder

    @property
    def ate_rmse(self) -> float | None:
        """ATE RMSE after alignment, in the reference's unit (m)."""
        return None if self.result is None else float(self.result.ate.stats.rmse)

    def to_dict(self) -> dict[str, Any]:
        """summary.json's `evaluation` section."""
        if self.result is None:
            return {"skipped": self.skipped, "reference": self.reference}
        out = self.result.to_dict()
        out["plots"] = [str(p) for p in self.plots]
        out["reference"] = self.reference
        out["reference_source"] = self.reference_source
        return out


@dataclass
class GpsCheck:
    """The run against a GPS track (`gps`): `summary` holds the verification figures
    (rms_m, max_m, scale, path_length_ratio, speed_factor, ...; see
    `dashvo.evaluation.gps.SUMMARY_KEYS`), None when the GPS could not be used (`skipped`
    says why)."""

    source: str
    summary: dict[str, Any] | None = None
    skipped: str | None = None
    track: GpsTrack | None = None
    outputs: dict[str, Path] = field(default_factory=dict)

    def figure(self, key: str) -> float | None:
        """One figure of the summary (None when skipped or not a number)."""
        v = (self.summary or {}).get(key)
        return float(v) if isinstance(v, (int, float)) else None

    @property
    def rms_m(self) -> float | None:
        return self.figure("rms_m")

    def to_dict(self) -> dict[str, Any]:
        """summary.json's `gps` section."""
        return {"skipped": self.skipped} if self.summary is None else self.summary


@dataclass
class RunResult:
    """One run: the pipeline's result and what was measured against references.

    `warnings` are the pipeline's and the checks' in the order they came; `rotation_check`
    is the heading against the camera's IMU (`dashvo.evaluation.imu.heading_summary`);
    `fusion` summary.json's section of the GPS fusion (`dashvo.fusion.files`);
    `files` the files written by name (empty when the run had no output folder).
    """

    pipeline: PipelineResult
    warnings: list[str]
    speed: SpeedReport | None = None
    evaluation: RunEvaluation | None = None
    gps: GpsCheck | None = None
    rotation_check: dict[str, Any] | None = None
    fusion: dict[str, Any] | None = None
    out: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def records(self) -> list[PoseRecord]:
        return self.pipeline.records

    @property
    def times(self) -> np.ndarray:
        """(N,) s, one per frame."""
        return self.pipeline.times

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) camera-to-world, one per frame."""
        return np.array([r.pose for r in self.pipeline.records])

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera positions in the first camera's frame."""
        return self.pipeline.positions

    @property
    def path_length(self) -> float:
        """In `unit`: m, or camera heights when unit-free."""
        return self.pipeline.path_length

    @property
    def unit(self) -> str:
        return self.pipeline.unit

    @property
    def imu(self) -> ImuPriorReport | None:
        """The gyro prior of `imu = "auto"` (mapping, offset, bias, windows by rotation
        source); None when the run had none."""
        return self.pipeline.imu

    def summary(self) -> dict[str, Any]:
        """The content of summary.json (without its `outputs`, which only writing knows)."""
        out = summary_dict(self.pipeline)
        out["warnings"] = self.warnings
        if self.speed is not None:
            out["speed"] = self.speed.to_dict()
        if self.evaluation is not None:
            out["evaluation"] = self.evaluation.to_dict()
        if self.gps is not None:
            out["gps"] = self.gps.to_dict()
        if self.rotation_check:
            out["rotation_check"] = self.rotation_check
        if self.fusion is not None:
            out["fusion"] = self.fusion
        return out
