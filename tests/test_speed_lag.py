"""The delay of a reference speed against the visual speed (`evaluation.speed_lag`), on
synthetic speeds with a known delay, and on the shared footage: the GoPro walk's GPS speed
comes about 0.2 s late, while the visual speed follows KITTI's poses with no delay (so the
delay is the GPS's, not a shift of dashvo's speed). Real parts skip without DASHVO_DATA."""

import numpy as np
import pytest

import dashvo
from dashvo.evaluation.speed_lag import MAX_LAG_S, MIN_SAMPLES, speed_lag
from dashvo.options import RunOptions


def _speed(t):
    """A walker's or a car's speed: a slow swell, a quicker wobble and a stop at the end."""
    stop = 0.6 / (1 + np.exp(-4 * (t - 9)))
    return 1.2 + 0.2 * np.sin(0.9 * t) + 0.08 * np.sin(5.3 * t + 1.0) - stop


@pytest.mark.parametrize("delay", [0.23, -0.12, 0.0])
def test_a_known_delay_is_found(delay):
    """The reference: the same speed `delay` s late, sampled at 18 Hz with 3 cm/s of noise;
    the visual speed at 30 frames/s."""
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 10.5, 1 / 30)
    rt = np.arange(0.05, 10.5, 1 / 18)
    ref = _speed(rt - delay) + rng.normal(0, 0.03, len(rt))
    lag = speed_lag(t, _speed(t), rt, ref)
    assert lag is not None
    assert lag.lag_s == pytest.approx(delay, abs=0.02)
    assert lag.corr > 0.95 and lag.n > 250
    if delay:  # at zero delay the same speeds correlate less
        same = (t >= rt[0] + MAX_LAG_S) & (t <= rt[-1] - MAX_LAG_S)  # the samples searched
        assert same.sum() == lag.n
        zero = np.corrcoef(_speed(t[same]), np.interp(t[same], rt, ref))[0, 1]
        assert zero < lag.corr - 0.01


def test_no_delay_is_told_without_a_speed_that_changes_or_enough_samples():
    t = np.arange(0.0, 10.0, 0.1)
    assert speed_lag(t, np.full(len(t), 1.5), t, _speed(t)) is None  # constant visual speed
    short = t[: MIN_SAMPLES + 5]  # 1.4 s: shorter than the span a delay needs
    assert speed_lag(short, _speed(short), t, _speed(t)) is None
    assert speed_lag(t, _speed(t), t[:1], _speed(t[:1])) is None  # one reference sample
    rng = np.random.default_rng(2)  # speeds that share nothing
    assert speed_lag(t, _speed(t), t, rng.normal(1.0, 0.1, len(t))) is None


def test_the_gopro_walks_gps_speed_comes_late(data_dir):
    """Seeds 0 and 1 (the delay 0.17-0.18 s at seeds 0-4, 24 December): the GPS check gives
    the delay, and the correlation once it is taken off is the higher one."""
    for seed in (0, 1):
        cfg = dashvo.config.load_config()
        cfg.motion.seed = cfg.speed.seed = seed
        run = dashvo.run(data_dir / "gopro/max-heromode.mp4",
                         options=RunOptions(gps="auto", config=cfg))
        lag, at_lag = run.gps.figure("speed_lag_s"), run.gps.figure("speed_corr_at_lag")
        assert 0.1 <= lag <= 0.3, lag
        assert at_lag > run.gps.figure("speed_corr") + 0.05, (at_lag, seed)
