"""The numpy resizes of avoidance/depthnet/resize.py against the installed torch, bit for bit:
the estimator's antialiased downscale of uint8 images (320x240 and 640x480 to the training
size 160x120) and its bilinear upscale of the depth back, on random and fixture data; the same
for other sizes (the module's claims beyond the supported ones); and the exact fused
multiply-add against the C library's fmaf, including the cases where rounding twice is wrong.

A mismatch here means the installed torch computes (fuses) otherwise than the module replicates
(another build, CPU capability or version): see the module's docstring."""

from __future__ import annotations

import ctypes
import ctypes.util
from typing import Any

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.depthnet import resize as rs
from avoidance.depthnet.inputs import default_weights_path

TINY = default_weights_path().parent / "tiny_test.npz"
TRAIN = (160, 120)
SIZES = [(320, 240), (640, 480)]


def _bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.dtype == b.dtype == np.float32 and a.shape == b.shape and np.array_equal(
        a.view(np.uint32), b.view(np.uint32))


def _ulps(a: np.ndarray, b: np.ndarray) -> str:
    d = np.abs(np.ascontiguousarray(a).view(np.int32).astype(np.int64)
               - np.ascontiguousarray(b).view(np.int32).astype(np.int64))
    return f"{int((d > 0).sum())} of {d.size} differ, max {int(d.max())} ulp, max abs {float(np.abs(a - b).max()):.3g}"


def torch_preprocess(ims: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """CnnDepthEstimator.estimate_batch's input side, as it is written there."""
    x = torch.from_numpy(ims).permute(0, 3, 1, 2).float().div_(255.0)
    x = F.interpolate(x, size=(size[1], size[0]), mode="bilinear", align_corners=False,
                      antialias=True)
    return x.contiguous(memory_format=torch.channels_last).numpy()  # N x C x H x W, any strides


def torch_upsample(d: np.ndarray, h: int, w: int) -> np.ndarray:
    """... and its output side: N x 1 x h x w depth from N x 120 x 160."""
    out = F.interpolate(torch.from_numpy(d)[:, None], size=(h, w), mode="bilinear",
                        align_corners=False)
    return out[:, 0].numpy()


@pytest.fixture(scope="module")
def fixture_rgb() -> np.ndarray:
    return np.load(TINY)["rgb"]


def _images(kind: str, rng: np.random.Generator, n: int, w: int, h: int,
            fixture_rgb: np.ndarray) -> np.ndarray:
    if kind == "noise":
        return rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8)
    if kind == "binary":
        return (rng.integers(0, 2, (n, h, w, 3)) * 255).astype(np.uint8)
    if kind == "constant":
        return np.full((n, h, w, 3), rng.integers(0, 256), dtype=np.uint8)
    if kind == "smooth":
        small = rng.integers(0, 256, (n, h // 16, w // 16, 3), dtype=np.uint8)
        return np.stack([cv2.resize(s, (w, h), interpolation=cv2.INTER_CUBIC) for s in small])
    picks = rng.integers(0, len(fixture_rgb), n)  # "fixture": rendered scenes, upscaled
    return np.stack([cv2.resize(fixture_rgb[i], (w, h), interpolation=cv2.INTER_CUBIC) for i in picks])


@pytest.mark.property
@settings(max_examples=40, deadline=None)
@given(size=st.sampled_from(SIZES), n=st.integers(1, 3), seed=st.integers(0, 2**32 - 1),
       kind=st.sampled_from(["noise", "binary", "constant", "smooth", "fixture"]),
       threads=st.sampled_from([1, 2]))
def test_images_resized_as_torch_does_byte_for_byte(
    size: tuple[int, int], n: int, seed: int, kind: str, threads: int, fixture_rgb: np.ndarray
) -> None:
    ims = _images(kind, np.random.default_rng(seed), n, *size, fixture_rgb)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        want = torch_preprocess(ims, TRAIN)
    finally:
        torch.set_num_threads(before)
    got = rs.resize_images(ims, *TRAIN)
    assert got.flags.c_contiguous and got.shape == (n, 3, TRAIN[1], TRAIN[0])
    assert _bits_equal(got, want), _ulps(got, want)
    scratch = rs.Scratch()  # the estimator's way: work arrays kept, same bytes twice
    for _ in range(2):
        assert _bits_equal(rs.resize_images(ims, *TRAIN, scratch=scratch), want)


def _depths(kind: str, rng: np.random.Generator, n: int, fixture: np.ndarray) -> np.ndarray:
    shape = (n, TRAIN[1], TRAIN[0])
    if kind == "uniform":  # the network's range: metres
        d = rng.uniform(0.05, 80.0, shape)
    elif kind == "fixture":
        d = fixture[rng.integers(0, len(fixture), n)]
    elif kind == "zeros":  # exact zeros among values
        d = rng.uniform(0.0, 30.0, shape) * (rng.random(shape) < 0.7)
    elif kind == "wide":  # a dynamic range the float64 shortcut cannot prove exact
        d = np.exp(rng.normal(0.0, 12.0, shape))
    elif kind == "signed":
        d = rng.normal(0.0, 10.0, shape)
    else:  # "tiny": subnormal-sized values next to large ones
        d = np.where(rng.random(shape) < 0.5, rng.uniform(0, 1e-38, shape), rng.uniform(0, 1e3, shape))
    return np.ascontiguousarray(d, dtype=np.float32)


@pytest.mark.property
@settings(max_examples=40, deadline=None)
@given(size=st.sampled_from(SIZES), n=st.integers(1, 3), seed=st.integers(0, 2**32 - 1),
       kind=st.sampled_from(["uniform", "fixture", "zeros", "wide", "signed", "tiny"]))
def test_depth_upsampled_as_torch_does_byte_for_byte(
    size: tuple[int, int], n: int, seed: int, kind: str
) -> None:
    d = _depths(kind, np.random.default_rng(seed), n, np.load(TINY)["depth"])
    w, h = size
    want = torch_upsample(d, h, w)
    got = rs.upsample_bilinear(d, h, w, scratch=rs.Scratch())
    assert got.shape == (n, h, w)
    assert _bits_equal(got, want), _ulps(got, want)


@pytest.mark.property
@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 2), c=st.integers(1, 3), h=st.integers(1, 40), w=st.integers(1, 40),
       oh=st.integers(1, 40), ow=st.integers(2, 40), seed=st.integers(0, 2**32 - 1))
def test_antialiased_resize_of_any_size_is_torchs(
    n: int, c: int, h: int, w: int, oh: int, ow: int, seed: int
) -> None:
    """Beyond the supported sizes: down and up, integer factors or not."""
    x = np.random.default_rng(seed).random((n, c, h, w), dtype=np.float32)
    want = F.interpolate(torch.from_numpy(x), size=(oh, ow), mode="bilinear",
                         align_corners=False, antialias=True).contiguous().numpy()
    got = rs.downscale_aa(x, oh, ow)
    assert _bits_equal(got, want), _ulps(got, want)


@pytest.mark.property
@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 2), h=st.integers(1, 150), w=st.integers(1, 150),
       oh=st.integers(1, 300), ow=st.integers(1, 300), seed=st.integers(0, 2**32 - 1))
def test_bilinear_resize_of_any_size_is_torchs(
    n: int, h: int, w: int, oh: int, ow: int, seed: int
) -> None:
    if oh + ow <= 128:
        with pytest.raises(ValueError, match="other kernel"):
            rs.upsample_bilinear(np.zeros((n, h, w), np.float32), oh, ow)
        return
    d = (np.random.default_rng(seed).random((n, h, w), dtype=np.float32) * 50).astype(np.float32)
    want = torch_upsample(d, oh, ow)
    got = rs.upsample_bilinear(d, oh, ow)
    assert _bits_equal(got, want), _ulps(got, want)


def test_a_width_1_output_with_a_height_pass_is_refused() -> None:
    with pytest.raises(ValueError, match="width-1"):
        rs.downscale_aa(np.zeros((1, 1, 8, 5), np.float32), 4, 1)
    x = np.random.default_rng(0).random((1, 2, 8, 5), dtype=np.float32)
    want = F.interpolate(torch.from_numpy(x), size=(8, 1), mode="bilinear", align_corners=False,
                         antialias=True).numpy()  # the width alone is torch's
    assert _bits_equal(rs.downscale_aa(x, 8, 1), want)


def test_the_supported_sizes_take_the_fast_exact_paths() -> None:
    """Where the float64 sum is provably exact the check is skipped (speed); these are the
    modes the bounds of images / 255 give (any "fma" here would be correct, only slower)."""
    w_modes, b = rs._aa_modes(320, 160, rs._IMAGE_BOUNDS)
    assert w_modes == ("f64", "f64", "add") and rs._aa_modes(240, 120, b)[0] == w_modes
    w_modes, b = rs._aa_modes(640, 160, rs._IMAGE_BOUNDS)
    assert w_modes == ("add",) * 4 + ("f64", "f64", "add")
    assert rs._aa_modes(480, 120, b)[0] == w_modes


# -- the fused multiply-add ------------------------------------------------------------------

def _libm_fmaf() -> Any:
    name = ctypes.util.find_library("m")
    if name is None:
        pytest.skip("no C math library to compare with")
    fmaf = ctypes.CDLL(name).fmaf
    fmaf.argtypes = [ctypes.c_float, ctypes.c_float, ctypes.c_float]
    fmaf.restype = ctypes.c_float
    return fmaf


def _reference(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    fmaf = _libm_fmaf()
    return np.array([fmaf(float(x), float(y), float(z)) for x, y, z in zip(a, b, c, strict=True)],
                    dtype=np.float32)


def _f32(v: float) -> np.float32:
    out = np.float32(v)
    assert float(out) == v  # exact
    return out


def test_fma32_where_rounding_twice_is_wrong() -> None:
    e = 2.0 ** -23
    cases = [  # (a, b, c): the float64 sum is exactly halfway, the exact sum is not
        (_f32((1 + e) * 2.0 ** -24), _f32(1 - e), _f32(1 + e)),  # just below: rounds down
        (_f32((1 + e) * 2.0 ** -24), _f32(-(1 - e)), _f32(1 + 3 * e)),  # just above: rounds up
        (_f32(-(1 + e) * 2.0 ** -24), _f32(1 - e), _f32(-(1 + e))),  # negative
        (_f32(2.0 ** -75 * (1 + e)), _f32(2.0 ** -75 * (1 - e)), _f32((2 ** 23 - 1) * 2.0 ** -149)),  # subnormal
    ]
    a, b, c = (np.array(col, dtype=np.float32) for col in zip(*cases, strict=True))
    naive = (a.astype(np.float64) * b + c).astype(np.float32)
    want = _reference(a, b, c)
    assert not np.array_equal(naive, want)  # the cases do catch double rounding
    assert _bits_equal(rs.fma32(a, b, c), want)


@settings(max_examples=200, deadline=None)
@given(m=st.integers(2**22, 2**23 - 1), e=st.integers(-100, 100), sign_b=st.sampled_from([1.0, -1.0]),
       sign_c=st.sampled_from([1.0, -1.0]), k=st.integers(1, 23))
def test_fma32_near_halfway_is_the_c_librarys(m: int, e: int, sign_b: float, sign_c: float, k: int) -> None:
    """c of odd significand, a * b half its ulp times (1 - 2**-2k): halfway in float64."""
    c = _f32(sign_c * (2 * m + 1) * 2.0 ** (e - 23))
    a = _f32((1 + 2.0 ** -k) * 2.0 ** (e - 24))
    b = _f32(sign_b * (1 - 2.0 ** -k))
    arr = [np.array([v], np.float32) for v in (a, b, c)]
    assert _bits_equal(rs.fma32(*arr), _reference(*arr))


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spread=st.integers(0, 60))
def test_fma32_random_is_the_c_librarys(seed: int, spread: int) -> None:
    rng = np.random.default_rng(seed)
    a, b, c = ((rng.standard_normal(300) * np.exp2(rng.integers(-spread, spread + 1, 300)))
               .astype(np.float32) for _ in range(3))
    assert _bits_equal(rs.fma32(a, b, c), _reference(a, b, c))
