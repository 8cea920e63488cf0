"""TinyTaxiNet preprocessing against hand-computed examples."""

import numpy as np
import pytest
import torch
from PIL import Image

from visreach.core.errors import UserError
from visreach.plugins.policies.estimator.preprocess import PREPROCESSORS, resize as _resize
from visreach.plugins.policies.tiny_taxinet.preprocess import preprocess


def gray_image(values: np.ndarray) -> np.ndarray:
    """A [H, W] array of 0..255 values as a uint8 RGB image with R = G = B (luma = the value)."""
    v = values.astype(np.uint8)
    return np.stack([v, v, v], axis=-1)


def example() -> np.ndarray:
    """128x256 image: three non-zero 16x16 blocks, all else 0."""
    img = np.zeros((128, 256), dtype=np.uint8)
    # block (row 0, col 0): pixel values 0..255 in raster order -> 16 brightest are 240..255
    img[0:16, 0:16] = np.arange(256).reshape(16, 16)
    # block (3, 7): 10 pixels at 200, rest 0 -> 16 brightest: ten 200s and six 0s
    blk = np.zeros(256, dtype=np.uint8)
    blk[[3, 17, 40, 41, 99, 100, 150, 200, 254, 255]] = 200
    img[48:64, 112:128] = blk.reshape(16, 16)
    # block (7, 15): all 100
    img[112:128, 240:256] = 100
    return img


def expected_example() -> np.ndarray:
    means = np.zeros((8, 16))
    means[0, 0] = sum(range(240, 256)) / 16 / 255  # 247.5 / 255
    means[3, 7] = (10 * 200 + 6 * 0) / 16 / 255  # 125 / 255
    means[7, 15] = 100 / 255
    shift = 0.5 - (247.5 + 125 + 100) / 255 / 128
    out = np.clip(means + shift, 0, 1)
    # by hand: zero blocks 0.5 - 0.014476 = 0.485524; (0,0) 1.456 -> clipped 1; (3,7) 0.975720; (7,15) 0.877681
    assert out[0, 0] == 1.0
    assert abs(out[1, 1] - 0.485524) < 1e-6
    assert abs(out[3, 7] - 0.975720) < 1e-6
    assert abs(out[7, 15] - 0.877681) < 1e-6
    return out.reshape(128)


def test_hand_computed_blocks():
    feats = preprocess(gray_image(example())[None])
    assert feats.shape == (1, 128) and feats.dtype == torch.float32
    np.testing.assert_allclose(feats[0].numpy(), expected_example(), atol=1e-6)
    # row-major flattening: block (row i, col j) is feature 16 * i + j
    assert feats[0, 16 * 3 + 7].item() == pytest.approx(0.975720, abs=1e-6)
    assert feats[0, 127].item() == pytest.approx(0.877681, abs=1e-6)


def test_luma_of_colours():
    img = np.zeros((128, 256, 3), dtype=np.uint8)
    img[0:16, 0:16] = (255, 0, 0)  # red -> 0.299
    img[16:32, 16:32] = (0, 0, 255)  # blue -> 0.114
    feats = preprocess(img[None])[0].reshape(8, 16).numpy()
    shift = 0.5 - (0.299 + 0.114) / 128
    assert feats[0, 0] == pytest.approx(0.299 + shift, abs=1e-6)
    assert feats[1, 1] == pytest.approx(0.114 + shift, abs=1e-6)
    assert feats[5, 5] == pytest.approx(shift, abs=1e-6)


def test_crop_box_before_resize():
    big = np.full((200, 300), 255, dtype=np.uint8)  # bright garbage outside the box
    big[30:158, 20:276] = example()
    feats = preprocess(gray_image(big)[None], crop=(20, 30, 276, 158))
    np.testing.assert_allclose(feats[0].numpy(), expected_example(), atol=1e-6)
    # without the crop the garbage changes everything
    assert not np.allclose(preprocess(gray_image(big)[None])[0].numpy(), expected_example(), atol=1e-3)


def test_crop_out_of_image_is_user_error():
    with pytest.raises(UserError, match=r"crop box .* does not fit in the 256x128"):
        preprocess(gray_image(example())[None], crop=(0, 0, 300, 100))


def test_resize_matches_pil_bilinear():
    rng = np.random.default_rng(1)
    for h, w in [(256, 512), (200, 360), (64, 128)]:
        a = rng.random((h, w)).astype(np.float32)
        ours = _resize(torch.from_numpy(a)[None], (256, 128))[0].numpy()
        pil = np.asarray(Image.fromarray(a, mode="F").resize((256, 128), Image.BILINEAR))
        np.testing.assert_allclose(ours, pil, atol=1e-5)


def test_batch_is_per_image():
    rng = np.random.default_rng(2)
    imgs = rng.integers(0, 256, size=(5, 100, 180, 3), dtype=np.uint8)
    batch = preprocess(imgs, crop=(10, 5, 170, 95))
    singles = torch.cat([preprocess(imgs[i : i + 1], crop=(10, 5, 170, 95)) for i in range(5)])
    torch.testing.assert_close(batch, singles)
    # each image re-centred to mean 0.5 before clipping: with no clipping, means are exactly 0.5
    mid = preprocess((imgs // 4 + 96).astype(np.uint8))
    np.testing.assert_allclose(mid.mean(1).numpy(), 0.5, atol=1e-6)
    assert batch.min() >= 0 and batch.max() <= 1


def test_float_images_and_bad_shapes():
    img = gray_image(example())[None]
    torch.testing.assert_close(preprocess(img.astype(np.float32) / 255.0), preprocess(img))
    with pytest.raises(UserError, match="expected images"):
        preprocess(np.zeros((2, 128)))


def test_named_preprocessors():
    assert set(PREPROCESSORS) == {"none", "image", "tiny-taxinet"}
    img = gray_image(example())[None]
    x = PREPROCESSORS["image"](img, (0, 0, 64, 32), "t")
    assert x.shape == (1, 3, 32, 64) and float(x.max()) == pytest.approx(1.0)
    assert PREPROCESSORS["none"](np.ones((2, 3), dtype=np.float64), None, "t").dtype == torch.float32


def test_chunked_preprocessing_is_the_same():
    imgs = np.random.default_rng(4).integers(0, 256, size=(19, 128, 256, 3), dtype=np.uint8)
    whole = preprocess(imgs, chunk=256)
    assert torch.equal(preprocess(imgs, chunk=2), whole) and torch.equal(preprocess(imgs), whole)  # bit for bit
    torch.testing.assert_close(preprocess(torch.from_numpy(imgs)), preprocess(imgs))
