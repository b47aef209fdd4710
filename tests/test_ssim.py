"""SSIM of saliency maps: identity, closed forms, an independent implementation of Wang et al.'s
formula with the docs/science.md §5 settings, twin matching, and noise monotonicity on a fixed conv head."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from scipy.ndimage import gaussian_filter

from synbench.errors import UserError
from synbench.metrics.saliency import map_ssim, ssim_table, summarize
from synbench.perception.head import ConvHead
from synbench.perception.noise import episode_generator
from synbench.perception.visualbackprop import visualbackprop


def test_ssim_of_a_map_with_itself_is_one():
    m = np.random.default_rng(0).uniform(size=(40, 60))
    assert map_ssim(m, m) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("a,b", [(0.2, 0.7), (0.0, 1.0), (0.5, 0.5)])
def test_constant_maps_closed_form(a, b):
    # zero variances: SSIM = luminance term (2ab + C1) / (a^2 + b^2 + C1), C1 = (0.01 * data_range)^2
    c1 = (0.01 * 1.0) ** 2
    got = map_ssim(np.full((20, 30), a), np.full((20, 30), b))
    assert got == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1), rel=1e-9)


def _wang_ssim(x: np.ndarray, y: np.ndarray, sigma: float = 1.5) -> float:
    """Wang et al. 2004 with a Gaussian window (population moments), mean over the interior pixels."""
    f = lambda im: gaussian_filter(im, sigma, truncate=3.5, mode="reflect")  # noqa: E731
    mx, my = f(x), f(y)
    vx, vy, cxy = f(x * x) - mx * mx, f(y * y) - my * my, f(x * y) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    s = (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    pad = int(3.5 * sigma + 0.5)
    return float(s[pad:-pad, pad:-pad].mean())


def test_matches_an_independent_implementation_of_the_formula():
    rng = np.random.default_rng(1)
    x = gaussian_filter(rng.uniform(size=(50, 80)), 2)
    x = (x - x.min()) / np.ptp(x)
    y = np.clip(x + rng.normal(scale=0.1, size=x.shape), 0, 1)
    assert map_ssim(x, y) == pytest.approx(_wang_ssim(x, y), rel=1e-9)
    assert map_ssim(x, y) != pytest.approx(_wang_ssim(x, y, sigma=1.0), rel=1e-3)  # the sigma matters


def test_map_too_small_or_mismatched():
    with pytest.raises(UserError, match="smaller than"):
        map_ssim(np.zeros((5, 40)), np.zeros((5, 40)))
    with pytest.raises(ValueError):
        map_ssim(np.zeros((20, 20)), np.zeros((20, 21)))


def _index(rows):
    return pd.DataFrame(rows, columns=["season", "noise", "frame", "map_index"])


def test_table_pairs_each_noisy_map_with_its_clean_twin():
    rng = np.random.default_rng(2)
    maps = rng.uniform(size=(5, 16, 16))
    maps[3] = maps[0]  # summer frame 0 at noise 0.1 is identical to its clean twin
    idx = _index([("summer", 0.0, 0, 0), ("summer", 0.0, 1, 1), ("winter", 0.0, 0, 2),
                  ("summer", 0.1, 0, 3), ("winter", 0.1, 0, 4)])
    t = ssim_table(maps, idx)
    assert list(t.columns) == ["season", "noise", "frame", "ssim"]
    assert t.loc[(t.season == "summer") & (t.frame == 0), "ssim"].item() == pytest.approx(1.0)
    assert t.loc[t.season == "winter", "ssim"].item() == pytest.approx(map_ssim(maps[2], maps[4]))
    with pytest.raises(UserError, match="no clean .* map for season .winter. frame 1"):
        ssim_table(maps, _index([("winter", 0.0, 0, 2), ("winter", 0.2, 1, 4)]))


def test_table_scores_both_abs_settings_from_the_raw_masks():
    """raw (signed) masks -> ssim_noabs on min-max(raw), ssim_abs on min-max(|raw|), by hand."""
    rng = np.random.default_rng(4)
    raw = rng.normal(size=(2, 16, 16))
    raw[1, :8] *= -1.0                                    # the noisy mask flips sign on its upper half
    idx = _index([("summer", 0.0, 0, 0), ("summer", 0.1, 0, 1)])

    def mm(a):
        return (a - a.min()) / (a.max() - a.min())

    t = ssim_table(np.stack([mm(raw[0]), mm(raw[1])]), idx, raw)
    assert list(t.columns) == ["season", "noise", "frame", "ssim", "ssim_noabs", "ssim_abs"]
    r = t.iloc[0]
    assert r.ssim_noabs == pytest.approx(map_ssim(mm(raw[0]), mm(raw[1]))) == pytest.approx(r.ssim)
    assert r.ssim_abs == pytest.approx(map_ssim(mm(np.abs(raw[0])), mm(np.abs(raw[1]))))
    assert r.ssim_abs > r.ssim_noabs + 0.1                # |a| ignores the flipped sign


def test_summary_mean_and_spread():
    t = pd.DataFrame({"season": ["summer"] * 3 + ["winter"], "noise": [0.1] * 4, "frame": [0, 1, 2, 0],
                      "ssim": [0.5, 0.7, 0.9, 0.4]})
    s = summarize(t).set_index("season")
    assert s.loc["summer", "n"] == 3 and s.loc["summer", "ssim_mean"] == pytest.approx(0.7)
    assert s.loc["summer", "ssim_std"] == pytest.approx(0.2)               # sample std of .5 .7 .9
    assert s.loc["summer", "ssim_sem"] == pytest.approx(0.2 / np.sqrt(3))
    assert s.loc["winter", "ssim_std"] == 0.0


def _road_frames(n: int, h: int = 48, w: int = 96) -> torch.Tensor:
    """Grass, a grey road trapezoid and a white centre line, with the road shifted per frame."""
    ys, xs = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    out = []
    for i in range(n):
        c = 0.5 + 0.15 * np.sin(i)
        half = 0.05 + 0.4 * ys                                    # wider towards the bottom
        road = np.abs(xs - c) < half
        line = np.abs(xs - c) < 0.01 + 0.02 * ys
        img = np.stack([0.2 + 0.1 * ys, 0.5 + 0.1 * ys, 0.2 + 0 * ys])       # grass
        img[:, road] = 0.45
        img[:, line & road] = 0.95
        img[:, ys < 0.3] = np.array([0.6, 0.7, 0.9])[:, None]                # sky
        out.append(img)
    return torch.as_tensor(np.stack(out), dtype=torch.float32)


@pytest.mark.parametrize("variant", ["ncp2020", "original"])
def test_noisier_input_gives_lower_ssim_on_a_fixed_net(variant):
    torch.manual_seed(0)
    head = ConvHead(input_size=(48, 96))
    x = _road_frames(6)
    gens = lambda: [episode_generator(0, i) for i in range(len(x))]  # noqa: E731 - same noise streams
    clean = visualbackprop(head, x, variant).numpy()
    means = []
    for std in (0.02, 0.1, 0.3):
        noisy = visualbackprop(head, x, variant, noise_std=std, generators=gens()).numpy()
        means.append(np.mean([map_ssim(c, m) for c, m in zip(clean, noisy)]))
    assert means[0] > means[1] > means[2], means
    assert means[0] < 1.0
