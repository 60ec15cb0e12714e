"""Frame sources: videos, image folders, KITTI sequences, and their errors."""

import cv2
import numpy as np
import pytest
from conftest import write_grey_clip

from dashvo.errors import InputError
from dashvo.input import open_source
from dashvo.input.frames import processing_size


def test_video_frames_have_container_times_and_processing_size(data_dir):
    src = open_source(data_dir / "gopro/max-heromode.mp4", 800)
    assert (src.width, src.height) == (848, 480)
    assert (src.out_width, src.out_height) == processing_size(848, 480, 800) == (800, 452)
    times = []
    for f in src:
        assert f.image.shape == (452, 800) and f.image.dtype == np.uint8
        times.append(f.time)
        if len(times) == 30:
            break
    dt = np.diff(times)
    assert times[0] == 0.0 and np.allclose(dt, 1 / 29.97, atol=2e-3)


def test_kitti_sequence_has_camera_ground_truth_and_10hz(data_dir):
    src = open_source(data_dir / "kitti/snippet_a", 800)
    assert src.kind == "kitti" and src.frame_count == 51 and src.fps == 10.0
    assert src.camera is not None and src.camera.fx == pytest.approx(707.0912)
    assert src.ground_truth is not None and src.ground_truth.name == "poses.txt"
    last = list(src)[-1]
    assert last.index == 50 and last.time == pytest.approx(5.0)


def test_image_folder_with_times_or_fps(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"im{i:02d}.png"), np.full((20, 30), i * 40, np.uint8))
    with pytest.raises(InputError, match="--fps"):
        open_source(tmp_path)
    src = open_source(tmp_path, 800, fps=5.0)
    assert [f.time for f in src] == pytest.approx([0, 0.2, 0.4])
    (tmp_path / "times.txt").write_text("10.0\n10.5\n11.5\n")
    # times.txt keeps its own clock, so estimates line up with the dataset's ground truth
    assert [f.time for f in open_source(tmp_path)] == pytest.approx([10.0, 10.5, 11.5])


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "missing.mp4", "not found"),
    (lambda p: (p / "notes.mp4").write_text("hello") and p / "notes.mp4", "not a readable video"),
    (lambda p: p, "holds no images"),
])
def test_bad_inputs(tmp_path, make, message):
    with pytest.raises(InputError, match=message):
        open_source(make(tmp_path))


def test_file_without_video_stream(tmp_path):
    import av

    path = tmp_path / "audio.mp4"
    with av.open(str(path), "w") as out:
        stream = out.add_stream("aac", rate=16000)
        frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp",
                                           layout="mono")
        frame.sample_rate = 16000
        for packet in stream.encode(frame):
            out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    with pytest.raises(InputError, match="no video stream"):
        open_source(path)


@pytest.mark.parametrize("clip", ["gopro/max-heromode.mp4", "kitti/snippet_a"])
def test_decode_thread_gives_the_same_frames_and_times(data_dir, clip):
    """Frames read ahead on the decode thread are those read on the caller's thread."""
    inline = open_source(data_dir / clip, 800, prefetch_frames=0)
    threaded = open_source(data_dir / clip, 800)
    n = 0
    for a, b in zip(inline, threaded, strict=True):
        assert (a.index, a.time) == (b.index, b.time)
        assert np.array_equal(a.image, b.image)
        n += 1
    assert n == (315 if clip.endswith(".mp4") else 51)


@pytest.mark.parametrize("rotation", [90, -90, 180])
def test_video_frames_are_turned_upright_by_the_display_rotation(tmp_path, rotation):
    """A phone held upright or upside down stores its frames turned and a display rotation to
    show them by: the frames come upright, at the upright frame's processing size, equal to
    those of the same footage stored upright (scaled too: 240x160 to 120 px wide)."""
    rng = np.random.default_rng(1)
    upright = [cv2.GaussianBlur(rng.integers(0, 256, (160, 240), dtype=np.uint8), (5, 5), 0)
               for _ in range(3)]
    write_grey_clip(tmp_path / "up.mp4", upright)
    turned = [np.rot90(f, -rotation // 90) for f in upright]  # showing it turns it back
    write_grey_clip(tmp_path / "turned.mp4", turned, rotation)
    ref_full = [f.image for f in open_source(tmp_path / "up.mp4", 800)]
    for width, exact in ((800, True), (120, False)):
        ref = [f.image for f in open_source(tmp_path / "up.mp4", width)]
        src = open_source(tmp_path / "turned.mp4", width)
        got = [f.image for f in src]
        assert (src.width, src.height) == (240, 160)
        assert got[0].shape == ref[0].shape == (src.out_height, src.out_width)
        for a, b in zip(ref, got):
            d = np.abs(a.astype(int) - b.astype(int))
            # unscaled: the same pixels; scaled: libswscale averages the other axis first
            assert d.max() == 0 if exact else (d.max() <= 1 and d.mean() < 0.1)
        assert src.describe()["rotation_deg"] == rotation % 360
    live = open_source(tmp_path / "turned.mp4", 800, realtime=True)  # played as if live
    assert live.kind == "live" and (live.width, live.height) == (240, 160)
    assert np.array_equal(next(iter(live)).image, ref_full[0])
    raw = open_source(tmp_path / "turned.mp4", 800, autorotate=False)
    assert next(iter(raw)).image.shape == turned[0].shape
    assert "rotation_deg" not in raw.describe()


@pytest.mark.parametrize("turns", [1, 2, 3])
def test_upright_axes_move_points_as_np_rot90_moves_their_pixels(turns):
    """A point's pixel in the stored frame, turned by np.rot90, is where the upright camera
    (axes `upright_axes`) projects it: the trajectory and the gyro follow the image."""
    from dashvo.input.frames import upright_axes

    h, w, f = 40, 60, 50.0
    stored = np.zeros((h, w), np.uint8)
    X = np.array([7.0, -3.0, 20.0])
    u, v = f * X[0] / X[2] + (w - 1) / 2, f * X[1] / X[2] + (h - 1) / 2
    stored[int(round(v)), int(round(u))] = 255
    up = np.rot90(stored, turns)
    Y = upright_axes(turns) @ X
    hu, wu = up.shape
    pu, pv = f * Y[0] / Y[2] + (wu - 1) / 2, f * Y[1] / Y[2] + (hu - 1) / 2
    assert np.argwhere(up == 255).tolist() == [[int(round(pv)), int(round(pu))]]
    assert np.allclose(upright_axes(turns) @ upright_axes(4 - turns), np.eye(3))


def test_video_frames_with_wide_pixels_are_scaled_to_square_ones(tmp_path):
    """Anamorphic footage (pixels 4:3 as wide as high: 480x360 stored, 640x360 shown) comes
    as shown, like the same scene stored with square pixels; `square_pixels = false` keeps
    it as stored."""
    from fractions import Fraction

    rng = np.random.default_rng(2)
    scene = [cv2.GaussianBlur(rng.integers(0, 256, (360, 640), dtype=np.uint8), (0, 0), 4)
             for _ in range(3)]
    write_grey_clip(tmp_path / "square.mp4", scene)
    squeezed = [cv2.resize(f, (480, 360), interpolation=cv2.INTER_AREA) for f in scene]
    write_grey_clip(tmp_path / "wide.mp4", squeezed, pixel_aspect=Fraction(4, 3))
    ref = [f.image for f in open_source(tmp_path / "square.mp4", 800)]
    src = open_source(tmp_path / "wide.mp4", 800)
    assert (src.width, src.height) == (640, 360)
    assert src.describe()["pixel_aspect"] == "4/3"
    for a, b in zip(ref, (f.image for f in src)):
        assert a.shape == b.shape == (360, 640)
        d = np.abs(a.astype(int) - b.astype(int))  # resampled twice: 0.25 mean, 2 at most
        assert d.mean() < 0.5 and d.max() <= 3
    raw = open_source(tmp_path / "wide.mp4", 800, square_pixels=False)
    assert next(iter(raw)).image.shape == (360, 480) and "pixel_aspect" not in raw.describe()
