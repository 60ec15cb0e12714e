"""Nothing lies below the road (`speed.plane.lower_surface`, `plane.LowerSurface`) on real
footage with GPS: the GoPro walk along a narrow footpath between bushes. The leaves, about a
third of the camera height above the path and textured where its concrete is smooth, read a
length 1.4-1.5 times too long; where they outnumbered the path's points the window's length
was theirs, and the walk's scale jumped between the two. Skips without DASHVO_DATA.

Measured (`bench/accuracy.py --drives gopro --seeds 0 1 2 3 4`): GPS RMS 0.239, 0.218, 0.192,
0.169, 0.169 m without the rule (edc6803), 0.124, 0.124, 0.140, 0.146, 0.128 m with it; speed
r against the GPS 0.37, 0.48, 0.25, 0.31, 0.27 and 0.64, 0.77, 0.64, 0.67, 0.63. The bounds
ask for about half of that gain on the medians of seeds 0-2, not for one seed's luck.
"""

import numpy as np

import dashvo
from dashvo.config import Config, load_config
from dashvo.options import RunOptions

MAX = "gopro/max-heromode.mp4"


def _config(seed: int, lower_surface: bool) -> Config:
    """The default configuration with the samples of `seed`."""
    cfg = load_config()
    cfg.motion.seed = cfg.speed.seed = seed
    cfg.speed.plane.lower_surface = lower_surface
    return cfg


def test_the_path_below_the_leaves_sets_the_scale(data_dir):
    """Medians of seeds 0-2: the GPS RMS with the rule at most 0.8 of the one without it
    (measured 0.57), the speed's correlation with the GPS speed 0.15 higher (measured
    0.64 against 0.37)."""
    video = data_dir / MAX
    rms, corr = {}, {}
    for lower in (False, True):
        runs = [dashvo.run(video, options=RunOptions(gps="auto", config=_config(seed, lower)))
                for seed in (0, 1, 2)]
        rms[lower] = float(np.median([r.gps.rms_m for r in runs]))
        corr[lower] = float(np.median([r.gps.figure("speed_corr") for r in runs]))
        taken = [r.summary()["speed"]["lower_surface_windows"] for r in runs]
        assert all(k > 0 for k in taken) if lower else not any(taken), taken
    assert rms[True] < 0.8 * rms[False], rms
    assert corr[True] > corr[False] + 0.15, corr
