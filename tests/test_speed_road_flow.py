"""Road points followed by Lucas-Kanade, and the texture test, on images with known motion."""

import cv2
import numpy as np

from dashvo.speed.road_flow import RoadFlow, structure_tensors, texture_along
from dashvo.speed.still_mask import STILL_HELD_S, STILL_RETAKEN, RetakenSpots


def _texture(h=240, w=320, seed=0):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (h // 4, w // 4)).astype(np.uint8)
    return cv2.GaussianBlur(cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC), (3, 3), 0)


def _shifted(img, dx, dy):
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, M, img.shape[::-1], flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def test_points_follow_a_known_shift_through_a_window_and_carry_on():
    base = _texture()
    mask = np.zeros(base.shape, bool)
    mask[120:220, 40:280] = True
    flow = RoadFlow(base.shape[1], base.shape[0], max_points=60)
    flow.set_region(mask)
    shift = np.array([1.5, 2.25])
    for k in range(4):  # window of three frame steps
        flow.track(_shifted(base, *(k * shift)))
    start, end, tensors, frac, *_ = flow.close_window()
    assert np.all(frac == 1.0)  # none lost on this texture
    assert len(start) >= 30 and tensors.shape == (len(start), 3)
    assert np.all(mask[start[:, 1].astype(int), start[:, 0].astype(int)])
    np.testing.assert_allclose(end - start, np.tile(3 * shift, (len(start), 1)), atol=0.1)
    # the next window starts where this one ended, topped up with new points
    for k in range(4, 6):
        flow.track(_shifted(base, *(k * shift)))
    start2, end2, *_ = flow.close_window()
    assert len(start2) >= len(start)
    np.testing.assert_allclose(end2 - start2, np.tile(2 * shift, (len(start2), 1)), atol=0.1)


def test_points_lost_within_a_window_give_their_last_position_and_share():
    """12 px a frame down: points near the frame's bottom leave it before the window's third
    step. They come back at their last position with the share of the window's time they
    were followed (frames 0.10 and 0.25 s into a 0.30 s window); without `partial`, not."""
    base = _texture(seed=2)
    h, w = base.shape
    mask = np.zeros(base.shape, bool)
    mask[150:232, 40:280] = True
    times = [0.0, 0.10, 0.25, 0.30]
    got = []
    for partial in (True, False):
        flow = RoadFlow(w, h, max_points=80, partial=partial)
        flow.set_region(mask)
        for k, t in enumerate(times):
            flow.track(_shifted(base, 0, 12 * k), t)
        got.append(flow.close_window())
    tracks, whole = got
    full = tracks.fraction == 1.0
    assert full.sum() >= 10 and (~full).sum() >= 10
    assert set(np.round(tracks.fraction[~full], 6)) <= {round(0.10 / 0.30, 6),
                                                         round(0.25 / 0.30, 6)}
    frames = np.where(full, 3, np.where(tracks.fraction < 0.5, 1, 2))
    err = np.abs(tracks.end - tracks.start - np.c_[np.zeros(len(frames)), 12.0 * frames])
    # LK finds a wrong match now and then at the frame's edge: the robust fit's to reject
    assert np.mean(err.max(axis=1) < 0.5) > 0.9 and np.mean(err[full].max(axis=1) < 0.1) > 0.9
    assert np.all(whole.fraction == 1.0) and len(whole.start) == full.sum()
    np.testing.assert_array_equal(whole.start, tracks.start[full])


def test_homography_prediction_finds_points_that_jump_far():
    """40 px a frame is beyond a 3-level pyramid without a good first guess."""
    base = _texture(seed=1)
    mask = np.zeros(base.shape, bool)
    mask[100:200, 100:220] = True
    results = []
    for predict in (False, True):
        flow = RoadFlow(base.shape[1], base.shape[0], max_points=40, levels=1)
        flow.set_region(mask)
        if predict:
            flow.set_prediction(np.array([[1, 0, 0], [0, 1, 30.0], [0, 0, 1]]))
        flow.track(base)
        flow.track(_shifted(base, 0, 30))
        results.append(flow.close_window())
    (s0, e0, *_), (s1, e1, *_) = results
    good0 = np.abs((e0 - s0)[:, 1] - 30) < 0.2
    good1 = np.abs((e1 - s1)[:, 1] - 30) < 0.2
    assert good1.sum() > 0.9 * len(s1) and good1.sum() > good0.sum()


def test_texture_along_is_low_on_an_edge_that_runs_along_the_motion():
    img = np.zeros((100, 100), np.uint8)
    img[:, 50:] = 200  # a vertical edge: texture across x only
    img[20:30, 20:30] = 255  # a corner patch
    pts = np.array([[50.0, 70.0], [25.0, 25.0], [30.0, 20.0]])
    S = structure_tensors(img, pts)
    down = np.array([[0.0, 1.0]] * 3)
    across = np.array([[1.0, 0.0]] * 3)
    along_edge = texture_along(S, down)
    assert along_edge[0] < 0.05 and texture_along(S, across)[0] > 0.95
    assert along_edge[2] > 0.3  # the corner can be followed either way


def test_warping_the_frame_before_follows_road_that_grows_and_shears():
    """Near road grows and shears from frame to frame (here a homography that stretches the
    rows by 40 %, the columns by 20 %, and shears them): on the frame before warped by the
    predicted motion the points are found where the homography puts them; on the frame as
    it is half of them are lost and the rest found about a pixel off (0.45 px already at a
    25 % stretch: Lucas-Kanade's shifted window does not model the patch's change)."""
    base = _texture(seed=2)
    h, w = base.shape
    mask = np.zeros(base.shape, bool)
    mask[60:200, 60:260] = True
    # rows further down move further down and spread out, as road below the horizon does
    H = np.array([[1.2, 0.2, -14.0], [0.0, 1.4, -35.0], [0.0, 0.0, 1.0]])
    nxt = cv2.warpPerspective(base, H, (w, h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REFLECT)
    out = []
    for warp, retry in ((False, False), (True, False), (False, True)):
        flow = RoadFlow(w, h, max_points=60, warp=warp, retry=retry)
        flow.set_region(mask)
        flow.set_prediction(H)
        flow.track(base)
        flow.track(nxt)
        start, end, *_ = flow.close_window()
        want = cv2.perspectiveTransform(start.reshape(-1, 1, 2).astype(np.float64), H)
        out.append((len(start), np.linalg.norm(end - want.reshape(-1, 2), axis=1)))
    (n_plain, err_plain), (n_warp, err_warp), (n_retry, err_retry) = out
    assert n_warp >= 45 and np.median(err_warp) < 0.01
    assert n_plain < 0.7 * n_warp and np.median(err_plain) > 0.3
    # `retry`: the points the plain search lost are looked for on the warped frame; those it
    # found keep its answer
    assert n_retry >= n_warp - 2
    assert np.sum(err_retry < 0.01) >= n_retry - n_plain - 2


def test_points_keep_where_and_when_they_were_taken_and_go_when_dropped():
    """A point carried on into the next window keeps its origin and the time it was taken
    (what shows a hood's points standing still for seconds); the points that lie in the area
    given as `drop` are let go at the next frame, and no new ones are taken there."""
    base = _texture(seed=3)
    h, w = base.shape
    mask = np.zeros(base.shape, bool)
    mask[120:140, 40:280] = True
    flow = RoadFlow(w, h, max_points=80)
    flow.set_region(mask)
    shift = np.array([1.0, 0.5])
    for k in range(3):
        flow.track(_shifted(base, *(k * shift)), 0.1 * k)
    first = flow.close_window()
    np.testing.assert_array_equal(first.origin, first.start)
    assert np.all(first.taken == 0.0)
    mask[120:220, 40:280] = True  # the region grows: the next window is topped up
    flow.set_region(mask)
    for k in range(3, 5):
        flow.track(_shifted(base, *(k * shift)), 0.1 * k)
    second = flow.close_window()
    carried = second.taken == 0.0
    assert carried.sum() >= 0.9 * len(first.start) and (~carried).any()
    np.testing.assert_allclose(second.end[carried] - second.origin[carried],
                               np.tile(4 * shift, (int(carried.sum()), 1)), atol=0.1)
    np.testing.assert_array_equal(second.origin[~carried], second.start[~carried])
    assert np.all(second.taken[~carried] == 0.2)  # topped up on the window's first frame
    drop = np.zeros(base.shape, bool)
    drop[:, :160] = True
    flow.set_region(mask & ~drop, drop=drop)
    for k in range(5, 7):
        flow.track(_shifted(base, *(k * shift)), 0.1 * k)
    third = flow.close_window()
    assert len(third.start) >= 10 and np.all(third.start[:, 0] >= 160 - 1.0)


def test_a_pixel_taken_again_and_again_for_a_second_is_reported_with_its_streak():
    """A corner taken at one pixel (within a pixel's jitter) STILL_RETAKEN times over
    STILL_HELD_S is reported with the time its streak began; one that drifts by more than a
    pixel a take, or comes back after a gap of over STILL_HELD_S, is not."""
    spots = RetakenSpots(100, 80)
    still = np.array([[30.0, 40.0]])
    times = np.arange(0.0, 1.5, 0.15)
    for k, t in enumerate(times):  # a pixel either way of the first take's, now and then
        jitter = np.array([[(0.0, 1.2, -0.6, 0.4)[k % 4], (0.0, -0.7, 1.1)[k % 3]]])
        again = spots.take(still + jitter, t)
        if k + 1 >= STILL_RETAKEN and t >= STILL_HELD_S:
            assert again[0] == 0.0
        else:
            assert np.isnan(again[0])
    drifting = RetakenSpots(100, 80)
    for k, t in enumerate(times):  # 1.5 px a take: a slow road texture, not an overlay
        assert np.isnan(drifting.take(np.array([[20.0 + 1.5 * k, 40.0]]), t)[0])
    sparse = RetakenSpots(100, 80)
    for t in (0.0, 1.2, 2.4, 3.6):  # taken again only after more than STILL_HELD_S
        assert np.isnan(sparse.take(still, t)[0])
    assert spots.take(np.zeros((0, 2)), 2.0).shape == (0,)


def test_corners_lost_and_taken_again_at_one_pixel_are_marked_retaken():
    """A still overlay over flowing texture whose points are lost every window (here let go,
    as Lucas-Kanade loses a timestamp's glyphs where the road flows behind them): its corners
    are taken again at the same pixels window after window, and RoadFlow marks the points
    taken there, once the streak is a second old, with the time it began. Corners of the
    flowing texture are not marked."""
    base = _texture(seed=5)
    h, w = base.shape
    overlay = np.zeros_like(base)
    overlay[150:170, 60:260] = 0
    for x in range(70, 250, 30):  # white squares with a black rim: strong corners
        cv2.rectangle(overlay, (x, 154), (x + 14, 166), 255, -1)
    on_overlay = np.zeros(base.shape, bool)
    on_overlay[150:170, 60:260] = True
    mask = np.zeros(base.shape, bool)
    mask[100:200, 20:300] = True
    flow = RoadFlow(w, h, max_points=60)
    flow.set_region(mask)
    marked = []
    t = 0.0
    for window in range(12):
        flow.set_region(mask, drop=on_overlay)
        for _ in range(3):
            img = _shifted(base, 0.0, 4.0 * t * 20)  # the texture flows down 4 px a frame
            img[on_overlay] = overlay[on_overlay]
            flow.track(img, t)
            t += 0.05
        tracks = flow.close_window()
        if window >= 8:
            marked.append((tracks.origin, tracks.retaken))
    origins = np.vstack([o for o, _ in marked])
    retaken = np.concatenate([r for _, r in marked])
    on = on_overlay[np.rint(origins[:, 1]).astype(int), np.rint(origins[:, 0]).astype(int)]
    assert np.isfinite(retaken[on]).sum() >= 0.5 * on.sum() > 0
    assert np.isfinite(retaken[~on]).sum() <= 0.05 * (~on).sum()
    assert np.all(retaken[np.isfinite(retaken)] <= t - STILL_HELD_S)


def _fisheye(w=320, h=240, f=110.0):
    from dashvo.camera.model import CameraModel

    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    return CameraModel(K, w, h, np.zeros(4), model="fisheye")


def test_a_polygon_of_ideal_pixels_is_placed_where_the_lens_shows_it():
    """Every pixel of the mask is inside the polygon exactly when its ideal (pinhole)
    position is, at steps of 1 px; at steps of 4 px (a run's) all but the cells on the
    polygon's edge agree."""
    from dashvo.speed.region import LensMask, polygon_mask

    poly = np.array([[140.0, 130.0], [180.0, 130.0], [520.0, 600.0], [-200.0, 600.0]])
    cam = _fisheye()
    mask = LensMask(cam, step=1)(poly)
    ideal = cam.ideal_grid(1).reshape(-1, 2)
    inside = np.array([cv2.pointPolygonTest(poly.astype(np.float32), (float(x), float(y)),
                                            True) for x, y in ideal])
    clear = np.abs(inside) > 1.0  # not on the edge, where rounding decides
    assert np.array_equal(mask.ravel()[clear], inside[clear] > 0)
    assert mask.sum() > 0.1 * mask.size
    assert not np.array_equal(mask, polygon_mask(320, 240, poly))
    coarse = LensMask(cam, step=4)(poly)
    assert (coarse == mask).mean() > 0.99


JUMP = 30.0  # px of ideal pixels the road moves down between the two frames of _lens_pair


def _lens_pair(seed):
    """A fisheye, a textured frame, the next frame as the fisheye sees a move of JUMP ideal
    px down (each of its pixels shows the first frame's pixel the move comes from), the
    move as a homography of ideal pixels, and a road region."""
    cam = _fisheye()
    base = _texture(seed=seed)
    ideal = cam.ideal_grid(1).reshape(-1, 2)
    back = cam.distort_points(ideal - [0.0, JUMP]).reshape(240, 320, 2).astype(np.float32)
    moved = cv2.remap(base, back[..., 0], back[..., 1], cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REFLECT)
    mask = np.zeros(base.shape, bool)
    mask[100:225, 60:260] = True
    return cam, base, moved, np.array([[1.0, 0, 0], [0, 1.0, JUMP], [0, 0, 1.0]]), mask


def _errors(cam, flow):
    """The window's points and how far (px) each was found from where the lens shows it."""
    start, end, *_ = flow.close_window()
    truth = cam.distort_points(cam.undistort_points(start) + [0.0, JUMP])
    return start, np.linalg.norm(end - truth, axis=1)


def test_the_prediction_of_ideal_pixels_is_taken_through_the_lens():
    """A road homography of ideal pixels (a 30 px jump, beyond one pyramid level) moves a
    fisheye's pixels by other amounts across the frame: followed through the lens, the
    points are found where the lens shows them (within a px: the patches shear); taken as
    pixels, far fewer are."""
    cam, base, moved, H, mask = _lens_pair(seed=2)
    found = []
    for lens in (cam, None):
        flow = RoadFlow(320, 240, max_points=60, levels=1, lens=lens)
        flow.set_region(mask)
        flow.set_prediction(H)
        flow.track(base)
        flow.track(moved)
        found.append(int((_errors(cam, flow)[1] < 1.0).sum()))
    assert found[0] >= 55
    assert found[1] < 0.7 * found[0]


def test_the_warped_search_looks_where_the_warp_put_each_patch():
    """Through a lens the warped frame before is moved by the nearest pixel homography, not
    by each point's exact prediction: a patch is looked for where the warp put it, so the
    points found are where the lens shows them (the exact prediction as the start reads
    them off by the two's difference)."""
    cam, base, moved, H, mask = _lens_pair(seed=3)
    flow = RoadFlow(320, 240, max_points=60, levels=1, lens=cam, warp=True)
    flow.set_region(mask)
    flow.track(base)
    flow.set_prediction(H)
    flow.track(moved)
    start, err = _errors(cam, flow)
    assert len(start) >= 50 and np.median(err) < 0.3 and (err < 1.0).mean() > 0.9
