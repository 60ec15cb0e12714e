"""bench/synth_sweep.py's own arithmetic: the direction of travel's elevation against the
rendered poses (a frame or sign slip would read degrees, not tenths)."""

import numpy as np
from conftest import load_bench


def test_elevation_is_up_positive_in_camera_coordinates():
    sweep = load_bench("synth_sweep")
    up = np.array([0.0, -np.sin(np.radians(2.0)), np.cos(np.radians(2.0))])  # y points down
    assert abs(sweep._elevation(up) - 2.0) < 1e-9
    assert abs(sweep._elevation(3.0 * up * [1, -1, 1]) + 2.0) < 1e-9


def test_a_pitched_drive_has_the_direction_of_travel_where_the_poses_say(tmp_path):
    """A camera pitched down 6 deg sees its direction of travel 6 deg above its axis; the
    sweep's error is the estimate against that, so it must be tenths of a degree."""
    sweep = load_bench("synth_sweep")
    setup = sweep.Setup("pitched", fps=20.0, width=480, height=270, pitch=6.0)
    seq = tmp_path / "drive"
    sweep.render(setup, 3, 3.0, seq)
    assert abs(sweep.direction_elevation_error(seq)) < 0.5
