"""What a trajectory evaluation takes and gives: `EvalOptions` and `EvaluationResult`.

Shared by `dashvo.evaluation.report` (which computes the result) and
`dashvo.evaluation.plots` (which draws it), so neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dashvo.evaluation.alignment import AlignMode
from dashvo.evaluation.ate import ATEResult
from dashvo.evaluation.kitti import KittiResult
from dashvo.evaluation.reference_fill import FilledSpan
from dashvo.evaluation.rpe import RPEResult
from dashvo.trajectory.align import Alignment


@dataclass
class EvalOptions:
    """How to pair, align and measure (see `dashvo evaluate --help`)."""

    align: AlignMode | str = AlignMode.SIM3  # made an AlignMode
    align_frames: int | None = None
    by_index: bool = False
    t_max_diff: float = 0.01
    t_offset: float = 0.0
    delta: float = 1.0
    delta_unit: str = "frames"
    # leave out the reference's constant-motion fill at its ends (`reference_fill`)
    skip_fill: bool = False

    def __post_init__(self) -> None:
        self.align = AlignMode.of(self.align)


@dataclass
class EvaluationResult:
    """Everything measured, plus the paired arrays the plots need."""

    options: EvalOptions
    association: str  # "time" or "index"
    n_ref: int
    n_est: int
    alignment: Alignment
    sim3_scale: float
    ate: ATEResult
    rpe: RPEResult
    kitti: KittiResult
    times: np.ndarray  # (M,) reference time (s) or frame id of each pair
    ref_poses: np.ndarray  # (M, 4, 4)
    est_poses: np.ndarray  # (M, 4, 4) aligned
    plots: list[str] = field(default_factory=list)
    # spans of the paired reference that repeat one motion (indices into all the pairs),
    # and the pairs [start, stop) evaluated when some were left out (skip_fill)
    reference_fill: list[FilledSpan] = field(default_factory=list)
    kept_pairs: tuple[int, int] | None = None

    @property
    def n_pairs(self) -> int:
        return len(self.times)

    def to_dict(self) -> dict:
        """JSON-ready summary (no per-pose arrays)."""
        o = self.options
        r = self.rpe
        return {
            "pairs": self.n_pairs,
            "reference_poses": self.n_ref,
            "estimate_poses": self.n_est,
            "association": self.association,
            "align": o.align,
            "align_frames": o.align_frames,
            "alignment": {"R": self.alignment.R.tolist(), "t": self.alignment.t.tolist(),
                          "scale": self.alignment.s},
            "sim3_scale": self.sim3_scale,
            "ate_m": self.ate.stats.to_dict(),
            "rpe": {"delta": r.delta, "unit": r.unit, "trans_m": r.trans.to_dict(),
                    "trans_pct": r.trans_pct.to_dict(), "rot_deg": r.rot_deg.to_dict()},
            "kitti": self.kitti.to_dict(),
            "reference_fill": [sp.to_dict() for sp in self.reference_fill],
            "kept_pairs": None if self.kept_pairs is None else list(self.kept_pairs),
            "plots": list(self.plots),
        }
