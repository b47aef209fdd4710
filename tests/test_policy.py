"""Policy: the step API equals the sequence API, noise and sizes as specified, checkpoints round-trip."""
import numpy as np
import pytest
import torch

from synbench.config import compose
from synbench.errors import UserError
from synbench.perception.head import frames_to_tensor
from synbench.perception.noise import add_noise, episode_generator
from synbench.policy import build_policy, load_policy
from tests.test_train_support import tiny_overrides

SIZE = (24, 32)


@pytest.fixture(scope="module")
def policy():
    cfg = compose(tiny_overrides("/nonexistent"))
    return build_policy(cfg, SIZE).double().eval()


def _frames(b, t, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(b, t, *SIZE, 3), dtype=np.uint8)


def test_step_by_step_equals_forward_sequence(policy):
    frames = _frames(3, 6)
    # the input step() sees: uint8 -> float32 / 255 (frames_to_tensor), then the head's float64. A float64
    # / 255 here instead differs by float32's rounding of the pixels, which comes out at ~2e-8 relative in
    # kappa (80 % of rtol 1e-9, measured): that is input rounding, not a step/sequence difference
    seq = frames_to_tensor(frames.reshape(-1, *SIZE, 3)).double().reshape(3, 6, 3, *SIZE)
    with torch.no_grad():
        y, xs = policy.forward_sequence(seq)
    assert y.shape == (3, 6) and xs.shape == (3, 6, 19)
    policy.reset(3)
    for t in range(6):
        kappa, x = policy.step(frames[:, t])
        assert kappa.dtype == np.float64 and kappa.shape == (3,)
        assert x.dtype == np.float32 and x.shape == (3, 19)
        np.testing.assert_allclose(kappa, y[:, t].numpy() / 1000.0, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(x, xs[:, t].numpy(), rtol=1e-5, atol=1e-6)


def test_noise_is_added_to_the_unit_frame_before_the_head(policy):
    frames = _frames(2, 1, seed=1)[:, 0]
    gens = [episode_generator(0, e) for e in range(2)]
    policy.reset(2)
    kappa, _ = policy.step(frames, noise_std=0.2, generators=gens)
    ref_in = add_noise(frames_to_tensor(frames), 0.2, [episode_generator(0, e) for e in range(2)]).double()
    with torch.no_grad():
        y, _ = policy.forward_sequence(ref_in[:, None])
    np.testing.assert_allclose(kappa, y[:, 0].numpy() / 1000.0, rtol=1e-9, atol=1e-12)
    policy.reset(2)
    clean, _ = policy.step(frames)
    assert not np.allclose(clean, kappa)


def test_wrong_frame_size_names_both_sizes(policy):
    policy.reset(1)
    with pytest.raises(ValueError, match=r"\(1, 20, 32, 3\).*\(24, 32\)"):
        policy.step(np.zeros((1, 20, 32, 3), np.uint8))
    policy.reset(2)
    with pytest.raises(ValueError, match="reset"):
        policy.step(np.zeros((3, *SIZE, 3), np.uint8))


def test_neurons_and_describe(policy):
    layers = [layer for _, layer in policy.neurons]
    assert layers.count("motor") == 1 and layers.count("command") == 6 and layers.count("inter") == 12
    assert policy.neurons[0] == ("x_0", "motor")
    assert "19 neurons" in policy.describe() and policy.label_scale == 1000.0
    assert policy.input_size == SIZE and policy.head.out_features == 64


def test_fully_wiring_neurons_get_the_specific_layer():
    cfg = compose(tiny_overrides("/x", "wiring=fully"))
    p = build_policy(cfg, SIZE)
    layers = [layer for _, layer in p.neurons]
    assert layers[0] == "motor" and set(layers[1:]) == {"all"}


def test_features_are_float32_under_bf16_autocast():
    cfg = compose(tiny_overrides("/x", "precision=bf16"))
    p = build_policy(cfg, SIZE)
    u = p.features(torch.rand(2, 3, *SIZE))
    assert u.dtype == torch.float32


def test_load_policy_errors(tmp_path):
    with pytest.raises(UserError, match="no such checkpoint"):
        load_policy(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="not a readable checkpoint"):
        load_policy(tmp_path / "junk.pt")
    torch.save({"model": {}}, tmp_path / "partial.pt")
    with pytest.raises(UserError, match="lacks config, input_size"):
        load_policy(tmp_path / "partial.pt")
