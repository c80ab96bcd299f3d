"""Where the contacts' errors are (bench/contact_errors.py, issue #27): each wrong frame by what it is,
the scores with a frame's tolerance, the truth's own short gaps; and the fitted speed
(motion.body.contacts.fitted_speed, ContactSettings.speed_fit) the benchmark's candidate rule uses."""
from __future__ import annotations

import numpy as np
import pytest

from bench.contact_errors import KINDS, error_kinds, gaps_closed, tolerant_scores
from motion.body.contacts import ContactError, ContactSettings, contact_scores, fitted_speed, foot_contacts, point_speed
from tests.conftest import stepping_feet


def _mask(s: str) -> np.ndarray:
    return np.array([c == "#" for c in s])


def _feet(left: str, right: str) -> np.ndarray:
    return np.stack([_mask(left), _mask(right)], axis=1)


def test_each_wrong_frame_is_named_by_what_borders_it():
    truth = _feet("..####.####.....####......", "####......................")
    found = _feet(".#########.......##...###.", "######........###.........")
    k = error_kinds(found, truth)
    assert set(k) == set(KINDS)
    assert k["early landing"] == [1, 0]           # found starts a frame before the truth's landing
    assert k["short truth gap bridged"] == [1, 0]  # the truth's one-frame gap inside a stance closed
    assert k["late lift-off"] == [0, 2]            # the right foot lifts two frames late
    assert k["early lift-off"] == [2, 0] and k["late landing"] == [1, 0]
    assert k["false stance"] == [3, 3]             # a found stance where the truth has none
    # every wrong frame is counted once
    assert sum(sum(v) for v in k.values()) == int((found != truth).sum())
    # a long truth gap bridged is a missed lift or slide, a stance with nothing found is missed
    k = error_kinds(_feet("###########", "######.####"), _feet("###.....###", ".#########."))
    assert k["lift or slide missed"] == [5, 0] and k["stance split"] == [0, 1]
    k = error_kinds(_feet("...........", "..........."), _feet(".####......", "..........."))
    assert k["stance missed"] == [4, 0]


def test_a_frames_tolerance_forgives_boundaries_only():
    truth = _feet("...######.......", "................")
    late = _feet("....######......", "................")
    assert contact_scores(late, truth)["f1"] < 0.9
    assert tolerant_scores(late, truth, 1)["f1"] == pytest.approx(1.0)
    far = _feet("...######...###.", "................")
    assert tolerant_scores(far, truth, 1)["precision"] == pytest.approx(6 / 9)
    assert tolerant_scores(np.zeros_like(truth), truth)["recall"] == 0.0


def test_the_truths_short_gaps_closed():
    truth = _feet("##.###..###...##", "................")
    np.testing.assert_array_equal(gaps_closed(truth)[:, 0], _mask("###########...##"))
    assert contact_scores(gaps_closed(truth), truth)["f1"] < 1.0


def test_the_fitted_speed_is_a_lines_slope_through_the_seen_samples():
    t = np.arange(40) / 30.0
    p = np.zeros((40, 2, 3))
    p[:, 0, 0] = 0.5 * t                         # 0.5 m/s along X
    p[:, 1, 2] = -0.2 * t
    rng = np.random.default_rng(0)
    noisy = p + rng.normal(0.0, 0.01, p.shape)   # a landmark's centimetre of scatter
    noisy[10, 0] = np.nan                        # an unseen frame: NaN there, its neighbours still measured
    v = fitted_speed(t, noisy, 0.267)
    assert np.isnan(v[10, 0]) and np.isfinite(v[9, 0]) and np.isfinite(v[11, 0])
    np.testing.assert_allclose(fitted_speed(t, p, 0.267), [[0.5, 0.2]] * 40, atol=1e-9)
    # over the same span its scatter is less than the chord's (two samples)
    chord = point_speed(t, noisy, 0.267)
    assert np.nanstd(v[:, 0]) < 0.8 * np.nanstd(chord[:, 0])
    assert np.isnan(fitted_speed(t[:2], p[:2])).all()


def test_settings_with_the_fitted_speed_find_steps_and_check_their_flag():
    times, feet, truth = stepping_feet()
    cs = ContactSettings(speed_fit=True, speed_window_s=0.2)
    assert contact_scores(foot_contacts(times, feet, settings=cs).planted, truth)["f1"] > 0.9
    with pytest.raises(ContactError, match="speed_fit"):
        ContactSettings(speed_fit=0.5).check()
