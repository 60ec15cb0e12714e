"""Settings of the visual speedometry stage (METHOD.md stage 6)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SpeedConfig:
    """Visual speedometry. Disabled: the pipeline integrates with unit speed."""

    enabled: bool = False
