"""The configuration tree: presets, TOML files, validation."""

import pytest

from dashvo.config import Config, config_to_toml, load_config
from dashvo.errors import ConfigError


def test_default_is_the_paper_preset():
    cfg = load_config()
    assert cfg.detect.grid_rows == 2 and cfg.detect.grid_cols == 2  # quadrants
    assert cfg.detect.fast_threshold[1] < cfg.detect.fast_threshold[0]  # lower at the bottom
    assert cfg.detect.max_features == 200
    assert cfg.track.tracker == "mosse" and cfg.track.fallback == "medianflow"
    assert cfg.motion.estimator == "lmeds" and cfg.motion.selection == "heuristic"


def test_toml_overrides_and_round_trip(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[motion]\nestimator = "ransac"\ninterval = 4\n[detect]\nfast_threshold = 20\n'
                 '[gps_fusion]\nscale_prior = "guessed"\n')
    cfg = load_config(p)
    assert cfg.motion.estimator == "ransac" and cfg.motion.interval == 4
    assert cfg.gps_fusion.scale_prior == "guessed"
    assert cfg.detect.fast_threshold == [20]
    p2 = tmp_path / "back.toml"
    p2.write_text(config_to_toml(cfg))
    assert load_config(p2) == cfg


@pytest.mark.parametrize("text, message", [
    ("[motion]\nestimater = 'lmeds'\n", "unknown setting motion.estimater"),
    ("[motion]\nestimator = 'svd'\n", "motion.estimator"),
    ("[track]\nmax_strikes = 'five'\n", "must be an integer"),
    ("[detect]\ngrid_rows = 3\nfast_threshold = [1, 2]\n", "grid_rows=3"),
    ("[motion]\nspread = 'cluster'\n", "motion.spread"),
    ("[motion]\nbucket_max = 0\n", "bucket_max"),
    ("[motion]\nseed = -1\n", "motion.seed"),
    ("[gps_fusion]\nscale_prior = 'sure'\n", "gps_fusion.scale_prior"),
    ("[speed.plane]\nlk_retry = 'always'\n", "speed.plane.lk_retry"),
    ("[speed.plane]\nhypothesis_motion_px = -1\n", "speed.plane.hypothesis_motion_px"),
    ("[motion\n", "not valid TOML"),
])
def test_bad_config_files(tmp_path, text, message):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(p)


def test_motion_interval_follows_frame_rate():
    cfg = Config()
    assert cfg.motion_interval(10.0) == 2
    assert cfg.motion_interval(30.0) >= 4
    cfg.motion.interval = 3
    assert cfg.motion_interval(60.0) == 3


def test_fast_preset_takes_usacs_solver_and_two_pyramid_levels(tmp_path):
    cfg = load_config(preset="fast")
    assert cfg.motion.estimator == "usac-lmeds" and cfg.speed.plane.lk_levels == 2
    assert cfg.motion.spread == load_config().motion.spread  # the rest is the default's
    p = tmp_path / "c.toml"
    p.write_text("[speed.plane]\nlk_levels = 3\n")
    over = load_config(p, preset="fast")  # a file overrides the preset
    assert over.speed.plane.lk_levels == 3 and over.motion.estimator == "usac-lmeds"
