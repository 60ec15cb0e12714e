"""Frames that repeat the frame before (input/repeats.py): footage converted to a higher
frame rate shows some frames twice, and a run that tracked the repeats read KITTI's drives
10-25 % off (`bench/accuracy.py --shown-at 12.5 / 15 / 30`, README)."""

from __future__ import annotations

from fractions import Fraction

import cv2
import numpy as np
import pytest
from conftest import load_bench, write_grey_clip

import dashvo
from dashvo.config import load_config
from dashvo.input.frames import Frame
from dashvo.input.repeats import ConversionClock, RepeatDetector, RepeatFilter
from dashvo.input.sources import open_source
from dashvo.options import RunOptions
from dashvo.runner import summary_dict
from dashvo.trajectory.poses import path_length


def nearest_slots(source_fps: float, shown_fps: float, seconds: float) -> np.ndarray:
    """For each slot of footage shown at `shown_fps`, the source frame nearest its time."""
    slots = np.arange(0.0, seconds, 1.0 / shown_fps)
    return np.minimum(np.round(slots * source_fps).astype(int),
                      int(seconds * source_fps) - 1)


def drifting_texture(n: int, step: float = 2.0, seed: int = 0) -> list[np.ndarray]:
    """`n` views (240, 320) uint8 of a smooth random texture sliding `step` px a frame."""
    rng = np.random.default_rng(seed)
    big = cv2.GaussianBlur(rng.uniform(0, 255, (300, 320 + int(step * n) + 40)), (0, 0), 2.0)
    return [np.ascontiguousarray(big[30:270, int(step * k):int(step * k) + 320]
                                 .astype(np.uint8)) for k in range(n)]


def test_repeats_are_found_in_lossy_video(data_dir, tmp_path):
    """snippet_a's 10 Hz frames shown at 12.5 (every 5th slot repeats one), encoded lossy
    (x264 CRF 35: the repeat is the encoder's residual, not an exact copy): exactly the
    repeated slots are called repeats, after the first slot's."""
    files = sorted((data_dir / "kitti" / "snippet_a" / "image_0").glob("*.png"))
    shown = nearest_slots(10.0, 12.5, len(files) / 10.0)
    frames = [cv2.imread(str(files[k]), cv2.IMREAD_GRAYSCALE)[:370, :1226] for k in shown]
    clip = tmp_path / "shown_at_12.5.mp4"
    write_grey_clip(clip, frames, rate=Fraction(25, 2), options={"crf": "35"})
    detector = RepeatDetector()
    called = [detector.is_repeat(f.image) for f in open_source(str(clip), 800, None)]
    repeated = [bool(k > 0 and shown[k] == shown[k - 1]) for k in range(len(shown))]
    assert sum(repeated) == 13
    assert called == repeated


def test_a_still_camera_and_black_frames_are_not_repeats():
    """A still camera's frames differ by their noise only, and every one of them is kept
    (none is a view seen before: its noise is new); black frames, all alike, are no view."""
    rng = np.random.default_rng(1)
    scene = drifting_texture(1)[0].astype(np.float64)
    detector = RepeatDetector()
    for _ in range(60):
        noisy = np.clip(scene + rng.normal(0, 1.5, scene.shape), 0, 255).astype(np.uint8)
        assert not detector.is_repeat(noisy)
    moving = RepeatDetector()
    for image in drifting_texture(20):
        assert not moving.is_repeat(image)
    black = np.zeros((240, 320), np.uint8)
    assert not any(moving.is_repeat(black) for _ in range(10))


def test_a_repeat_differs_from_the_clips_views_by_a_small_share():
    """After views 4 px apart, a frame within the encoder's residual of the last is a
    repeat, and one moved by half the views' motion is a view."""
    texture = drifting_texture(60, step=1.0)  # 1 px apart
    detector = RepeatDetector()
    for image in texture[0:40:4]:
        assert not detector.is_repeat(image)
    last = texture[36]
    rng = np.random.default_rng(2)
    residual = np.clip(np.rint(last + rng.normal(0, 0.3, last.shape)), 0, 255).astype(np.uint8)
    assert detector.is_repeat(residual)
    assert detector.is_repeat(last)
    assert not detector.is_repeat(texture[38])


def test_on_smooth_footage_the_bound_is_the_clips_own():
    """Views of a smooth, low-contrast scene differ by less than a grey level (at the
    quarter size compared); there the clip's own differences set the bound: a frame moved
    by half the views' motion is still a view, the encoder's residual a repeat."""
    rng = np.random.default_rng(3)
    big = cv2.GaussianBlur(rng.uniform(0, 255, (300, 420)), (0, 0), 10.0)
    big = 128 + (big - big.mean()) / big.std() * 8.0

    def view(x: int) -> np.ndarray:
        return np.clip(big[30:270, x:x + 320], 0, 255).astype(np.uint8)

    detector = RepeatDetector()
    for x in range(0, 40, 2):  # views 2 px apart
        assert not detector.is_repeat(view(x))
    small = cv2.resize(view(38), None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    moved = cv2.resize(view(36), None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    assert cv2.mean(cv2.absdiff(small, moved))[0] < 1.0  # below the absolute bound
    residual = np.clip(np.rint(view(38) + rng.normal(0, 0.3, (240, 320))), 0,
                       255).astype(np.uint8)
    assert detector.is_repeat(residual)
    assert not detector.is_repeat(view(39))


@pytest.mark.parametrize("source_fps,shown_fps", [(10.0, 12.5), (10.0, 15.0), (10.0, 25.0),
                                                  (10.0, 30.0), (25.0, 30.0), (23.976, 29.97)])
def test_a_conversions_frames_are_timed_as_taken(source_fps, shown_fps):
    """A regular conversion: once its repeats have shown their period (2 s in), the time
    between two frames kept is within a tenth of a slot of the time between their takes,
    and within a twentieth from 6 s on (the line is fitted to more frames); as shown it is
    up to a slot off (but where each frame is shown a whole number of times). A frame is
    first shown up to half a slot before or after its take, by the converter's rounding;
    that constant offset moves no length or speed."""
    shown = nearest_slots(source_fps, shown_fps, 20.0)
    clock = ConversionClock()
    kept, first_shown, taken = [], [], []
    for k, frame in enumerate(shown):
        if k > 0 and frame == shown[k - 1]:
            clock.repeat()
        else:
            kept.append(clock.kept(k / shown_fps))
            first_shown.append(k / shown_fps)
            taken.append(frame / source_fps)
    slot = 1.0 / shown_fps
    start = int(2 * source_fps)  # after 2 s
    true_steps = np.diff(taken)[start:]
    err = np.abs(np.diff(kept)[start:] - true_steps)
    shown_err = np.abs(np.diff(first_shown)[start:] - true_steps)
    if not (shown_fps / source_fps).is_integer():  # 10 shown at 30: shown as taken
        assert shown_err.max() > 0.4 * slot
    assert err.max() < 0.1 * slot
    assert err[int(4 * source_fps):].max() < 0.05 * slot
    assert clock.rate == pytest.approx(source_fps, rel=1e-3)


def test_a_repeat_not_found_does_not_end_the_conversions_clock():
    """25 fps shown at 30, one repeat missed (a repeat coded as a key frame differs the most
    from its twin): the repeats still show their period, before and after it."""
    shown = nearest_slots(25.0, 30.0, 20.0)
    repeats = [k for k in range(1, len(shown)) if shown[k] == shown[k - 1]]
    missed = repeats[len(repeats) // 2]
    clock = ConversionClock()
    regular = []
    for k in range(len(shown)):
        if k in repeats and k != missed:
            clock.repeat()
        else:
            clock.kept(k / 30.0)
        regular.append(clock.regular())
    assert all(regular[60:])


def test_frames_filled_in_now_and_then_keep_the_times_they_are_shown_at():
    """A dashcam that fills a dropped frame with the one before, at no period: the frames
    kept were taken when they are shown."""
    clock = ConversionClock()
    drops = {40, 170, 230, 420, 433, 700}
    for k in range(800):
        if k in drops:
            clock.repeat()
        else:
            assert clock.kept(k / 30.0) == k / 30.0


def test_the_filter_passes_views_on_at_their_times():
    views = drifting_texture(12)
    f = RepeatFilter()
    out = [f(Frame(k, k / 30.0, views[min(k, 11)])) for k in range(14)]
    assert [o is None for o in out] == [False] * 12 + [True, True]
    assert [o.time for o in out[:12]] == [k / 30.0 for k in range(12)]  # no period: as shown


@pytest.fixture(scope="module")
def shown_at(data_dir, tmp_path_factory):
    """snippet_a shown at 15 frames/s (every 3rd slot a repeat: bench/accuracy.py's
    conversion) and its ground truth repeated the same way, (N, 3)."""
    folder = tmp_path_factory.mktemp("shown_at") / "snippet_a"
    load_bench("accuracy").shown_at_kitti(data_dir / "kitti" / "snippet_a", folder, 15.0)
    gt = np.loadtxt(folder / "poses.txt").reshape(-1, 3, 4)[:, :, 3]
    return folder, gt


@pytest.mark.parametrize("skip", [True, False])
def test_converted_footage_reads_the_drives_length(shown_at, skip):
    """Measured (metric at 1.65 m): snippet_a shown at 15 frames/s reads +1.5 % with the
    repeats held, -24.3 % when each is tracked as a frame (the vehicle seems to stop for a
    frame, and the road's lengths jump: the speed filter takes them for a poor measurement);
    as recorded it reads +1.0 %. Every slot gets a pose, a repeat its twin's."""
    folder, gt = shown_at
    cfg = load_config()
    cfg.input.skip_repeats = skip
    r = dashvo.run(folder, options=RunOptions(camera_height=1.65, config=cfg))
    est = r.positions
    assert len(est) == len(gt) == 76
    err = 100.0 * (path_length(est) / path_length(gt) - 1.0)
    repeats = [k for k, rec in enumerate(r.records) if rec.state == "repeat"]
    if skip:
        assert abs(err) < 3.0, err
        assert len(repeats) == 25
        assert all(np.array_equal(est[k], est[k - 1]) for k in repeats)
        assert np.all(np.diff(r.times) > 0)
        assert r.pipeline.repeated_frames == 25
        assert r.pipeline.taken_fps == pytest.approx(10.0, rel=0.01)
        summary = summary_dict(r.pipeline)
        assert summary["repeated_frames"] == 25
        assert summary["taken_fps"] == pytest.approx(10.0, rel=0.01)
        assert any("25 of 76 frames" in w and "10 frames/s" in w for w in r.warnings)
    else:
        assert err < -10.0, err
        assert not repeats
        assert r.pipeline.repeated_frames == 0 and r.pipeline.taken_fps is None
