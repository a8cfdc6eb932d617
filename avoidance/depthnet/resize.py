"""Torch's two CPU resizes of the depth estimator, in numpy, bit for bit (float32).

:class:`avoidance.depthnet.estimator.CnnDepthEstimator` (and so the ONNX estimator built on it)
resizes every image to the network's training size with ``F.interpolate(mode="bilinear",
align_corners=False, antialias=True)`` and the depth back with ``F.interpolate(mode="bilinear",
align_corners=False)``. :func:`resize_images` / :func:`downscale_aa` and
:func:`upsample_bilinear` compute the same float32 numbers without torch, so that the
torch-free ONNX Runtime path (avoidance/depthnet/ort_runtime.py) gives the same depth at every
supported input size.

What torch computes (aten/src/ATen/native/cpu/UpSampleKernel.cpp, float32 inputs):

- antialiased bilinear (``separable_upsample_generic_Nd_kernel_impl``): one pass per
  dimension, the width first, then the height. Each output index ``i`` has a window
  ``[xmin, xmin + xsize)`` and weights of the triangle filter stretched by the scale
  (support = scale when downscaling), normalised by their sum, all in float32
  (``_compute_indices_min_size_weights_aa``; :func:`aa_taps` repeats it rounding for
  rounding, float64 intermediates included). The output is ``acc = x[xmin] * w[0]``, then
  ``acc += x[xmin + j] * w[j]`` for ``j = 1 .. xsize - 1``, in that order;
- plain bilinear, one channel, output height + width > 128 (``upsample_generic_Nd_kernel_impl``
  with ``Interpolate<2, ..., 2>``): source index ``scale * (dst + 0.5) - 0.5`` clamped at 0,
  lambdas as in ``guard_index_and_lambda``; per input row ``t = x[h, w0] * l0 + x[h, w1] * l1``,
  then ``out = t0 * h0 + t1 * h1``.

Fused multiply-adds. Torch's CPU kernels are built with GCC, which contracts ``a * b + c`` to a
fused multiply-add (one rounding) in the AVX2 build this project runs (torch 2.13.0+cpu, CPU
capability AVX2). Measured against it, bit for bit (tests/unit/avoidance/test_depthnet_resize.py):

- antialiased passes: of the ``n = xsize - 1`` accumulations, the first ``4 * (n // 4)`` are a
  rounded product then a rounded add (GCC vectorises them four at a time, which keeps the order
  but not the fusion), the last ``n % 4`` are fused. At the supported sizes: factor 2 (3-4
  taps) all fused; factor 4 (6-8 taps) four unfused, then fused;
- plain bilinear: every ``a * b + c * d`` is ``fma(a, b, c * d)``, and the source index is
  ``fma(scale, dst + 0.5, -0.5)``.

numpy has no fused multiply-add. :func:`fma32` computes one exactly: the float64 product of two
float32 numbers is exact, the float64 sum then rounded to float32 rounds twice, which differs
from rounding once only where the float64 sum lies exactly halfway between two float32 numbers;
there the exact error of the sum (TwoSum) says which way. Where the float64 sum is provably
exact (non-negative data of known range and weights of few significant bits, as here: images
/ 255 and dyadic weights, or a depth map of bounded dynamic range), the check is skipped
(:func:`_sum_is_exact`); the edges of the windows, whose weights have all 24 bits, are always
checked.

A torch build that fuses otherwise (another compiler, an AVX-512 kernel,
``ATEN_CPU_CAPABILITY=default``) differs from this in the last bit; the tests compare with the
installed torch, so they say so.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

F32 = np.float32
F64 = np.float64
Bounds = tuple[float, float]
"""(lo, hi): every value is 0 or in [lo, hi], lo > 0 (non-negative data)."""

# a float64 whose 29 low mantissa bits are 1 followed by 28 zeros lies halfway between two
# float32 numbers (in float32's normal range)
_LOW29 = np.uint64((1 << 29) - 1)
_HALF29 = np.uint64(1 << 28)
_F32_TINY = F32(2.0 ** -126)  # at or below it float32's spacing is 2**-149
_SUB_HALF = 2.0 ** 150  # s * 2**150 is an odd integer iff s is halfway between those
_MARGIN = 2.0 ** -20  # slack on bounds carried through float32 roundings (each 2**-24)
_LO_MIN = 2.0 ** -100  # bounds below it are not used: a product there could leave float32's
#                        normal range, where a rounding's relative error is no longer 2**-24
_IMAGE_BOUNDS: Bounds = (float(F32(1.0) / F32(255.0)), 1.0)  # uint8 / 255


def fma32(a: NDArray[np.float32], b: NDArray[np.float32] | np.float32,
          c: NDArray[np.float32] | np.float32) -> NDArray[np.float32]:
    """``a * b + c`` rounded once to float32 (a fused multiply-add), element-wise, exactly."""
    s = np.multiply(a, b, dtype=F64)  # exact: 24 + 24 significant bits fit in 53
    np.add(s, c, out=s)
    r = s.astype(F32)
    halfway = (s.view(np.uint64) & _LOW29) == _HALF29
    tiny = np.abs(r) <= _F32_TINY
    if tiny.any():
        q = s[tiny] * _SUB_HALF  # exact (a power of 2)
        halfway[tiny] = (q == np.floor(q)) & (np.fmod(q, 2.0) != 0.0)
    if halfway.any():
        # the float64 sum is halfway: the exact sum's error (TwoSum) says which way to round
        idx = np.nonzero(halfway)
        ph = np.multiply(np.broadcast_to(a, s.shape)[idx], np.broadcast_to(b, s.shape)[idx], dtype=F64)
        ch = np.broadcast_to(c, s.shape)[idx].astype(F64)
        sh = s[idx]
        bv = sh - ph
        err = (ph - (sh - bv)) + (ch - bv)
        towards = np.nextafter(sh, np.where(err > 0.0, np.inf, -np.inf))
        r[idx] = np.where(err == 0.0, sh, towards).astype(F32)
    return r


def _exponent(v: float) -> int:
    """floor(log2(v)) of v > 0."""
    return math.frexp(v)[1] - 1


def _lowest_bit(v: float) -> int:
    """The exponent of the lowest set bit of float32 v != 0 (v is a multiple of 2**that)."""
    m, e = math.frexp(abs(v))
    mant = int(m * (1 << 24))  # exact for a float32
    return e - 24 + ((mant & -mant).bit_length() - 1)


def _sum_is_exact(a: Bounds | None, w: NDArray[np.float32], c: Bounds | None,
                  c_zero: bool = False) -> bool:
    """Whether ``a * w + c`` is exact in float64 for every float32 ``a`` in bounds ``a``,
    weight in ``w`` (>= 0) and float32 ``c`` in bounds ``c`` (``c_zero``: c is 0): all its
    terms are multiples of ``2**g`` and it is below ``2**(53 + g)``."""
    nz = w[w != 0.0]
    if a is None or (c is None and not c_zero) or (w < 0.0).any() or a[0] < _LO_MIN:
        return False
    if c is not None and not c_zero and c[0] < _LO_MIN:
        return False
    if nz.size == 0:
        return True
    g_ab = _exponent(a[0]) - 23 + min(_lowest_bit(float(v)) for v in np.unique(nz))
    g = g_ab if c_zero or c is None else min(g_ab, _exponent(c[0]) - 23)
    top = a[1] * float(nz.max()) + (0.0 if c_zero or c is None else c[1])
    return top * (1.0 + _MARGIN) < math.ldexp(1.0, 53 + g)


def _product_is_exact_f32(a: Bounds | None, w: NDArray[np.float32]) -> bool:
    """Whether ``a * w`` is exact in float32 (w a power of two, the products in float32's
    normal range) for every ``a`` in bounds and every weight in ``w``."""
    if a is None or (w <= 0.0).any():
        return False
    ws = np.unique(w)
    pow2 = all(math.frexp(float(v))[0] == 0.5 for v in ws)
    return pow2 and a[0] * float(ws.min()) >= 2.0 ** -126 and a[1] * float(ws.max()) < 2.0 ** 127


def _scaled(b: Bounds | None, w_min: float, w_sum: float) -> Bounds | None:
    """Bounds of float32 sums of terms ``x * w`` (x in ``b``, non-negative weights, the least
    nonzero one ``w_min``, at most ``w_sum`` in all), rounded along the way; None when unknown
    or too small to carry (:data:`_LO_MIN`)."""
    if b is None or w_min <= 0.0:
        return None
    lo = b[0] * w_min * (1.0 - _MARGIN)  # a nonzero sum is at least its least nonzero term
    return (lo, b[1] * w_sum * (1.0 + _MARGIN)) if lo >= _LO_MIN else None


def data_bounds(x: NDArray[np.float32]) -> Bounds | None:
    """Bounds of non-negative finite ``x`` (None otherwise, when all zero, or when its least
    nonzero value is below :data:`_LO_MIN`)."""
    if x.size == 0:
        return None
    lo_all, hi = float(x.min()), float(x.max())
    if not (lo_all >= 0.0 and math.isfinite(hi)) or hi == 0.0:
        return None
    lo = float(np.min(x, where=x > 0, initial=np.inf))
    return (lo, hi) if lo >= _LO_MIN else None


def aa_taps(
    in_size: int, out_size: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float32]]:
    """Torch's antialiased bilinear windows for one dimension (float32 inputs, align_corners
    False, no scale factor given): per output index the first input index ``xmin``, the window
    size ``xsize`` and ``max_interp_size`` weights (zero past ``xsize``).

    ``HelperInterpBase::_compute_indices_min_size_weights_aa`` with ``scalar_t = float``: the
    same roundings (float32 variables, float64 where C++ mixes in a double literal)."""
    scale = F32(in_size) / F32(out_size)  # area_pixel_compute_scale<float>
    support = F32(1.0 * float(scale)) if scale >= 1.0 else F32(1.0)  # (interp_size / 2) * scale
    max_size = int(np.ceil(float(support))) * 2 + 1
    invscale = F32(1.0 / float(scale)) if scale >= 1.0 else F32(1.0)
    i = np.arange(out_size, dtype=F64)
    center = (float(scale) * (i + 0.5)).astype(F32)
    xmin = np.maximum(((center - support).astype(F64) + 0.5).astype(np.int64), 0)
    xmax = np.minimum(((center + support).astype(F64) + 0.5).astype(np.int64), in_size)
    xsize = np.clip(xmax - xmin, 0, max_size)
    w = np.zeros((out_size, max_size), dtype=F32)
    total = np.zeros(out_size, dtype=F32)
    for j in range(max_size):
        arg = (((j + xmin).astype(F32) - center).astype(F64) + 0.5) * float(invscale)
        x = np.abs(arg.astype(F32))
        wj = np.where(x < 1.0, (1.0 - x.astype(F64)).astype(F32), F32(0.0))
        wj = np.where(j < xsize, wj, F32(0.0))
        w[:, j] = wj
        total = (total + wj).astype(F32)
    nz = total != 0.0
    w[nz] = w[nz] / total[nz, None]
    return xmin, xsize, w


@dataclass(frozen=True)
class _AaPlan:
    xmin: NDArray[np.int64]
    xsize: NDArray[np.int64]
    w: NDArray[np.float32]
    run: tuple[int, int, int]  # outputs [a, b) whose windows are xmin[a] + step * k, one size
    edges: NDArray[np.int64]  # the other outputs


@functools.lru_cache(maxsize=32)
def _aa_plan(in_size: int, out_size: int) -> _AaPlan:
    xmin, xsize, w = aa_taps(in_size, out_size)
    best = (0, 0, 1)
    a = 0
    while a < out_size:  # the longest run of equal window sizes at a constant step
        b = a + 1
        step = int(xmin[a + 1] - xmin[a]) if a + 1 < out_size else 1
        while b < out_size and xsize[b] == xsize[a] and xmin[b] - xmin[b - 1] == step and step > 0:
            b += 1
        if b - a > best[1] - best[0]:
            best = (a, b, max(step, 1))
        a = b
    rest = np.array([i for i in range(out_size) if not best[0] <= i < best[1]], dtype=np.int64)
    for arr in (xmin, xsize, w, rest):
        arr.setflags(write=False)
    return _AaPlan(xmin, xsize, w, best, rest)


class Scratch:
    """Work arrays kept between calls, by name, shape and dtype: a resize of the same size
    allocates nothing (fresh megabyte-sized temporaries per call cost more than the arithmetic
    here, the allocator handing memory back to the system and faulting it in again). Not
    thread-safe: one per caller."""

    def __init__(self) -> None:
        self._arrays: dict[tuple[str, tuple[int, ...], str], NDArray[Any]] = {}

    def get(self, name: str, shape: Sequence[int], dtype: type[np.generic]) -> NDArray[Any]:
        key = (name, tuple(int(n) for n in shape), np.dtype(dtype).str)
        arr = self._arrays.get(key)
        if arr is None:
            arr = self._arrays[key] = np.empty(key[1], dtype)
        return arr


def _along(ndim: int, axis: int, index: slice | NDArray[np.int64]) -> tuple[slice | NDArray[np.int64], ...]:
    key: list[slice | NDArray[np.int64]] = [slice(None)] * ndim
    key[axis] = index
    return tuple(key)


def _strided(start: int, step: int, count: int) -> slice:
    return slice(start, start + step * (count - 1) + 1, step)


class _Source:
    """Float32 data read along one axis by a pass: the array as it is, or its last axis split
    into ``s`` phases (``phases[r] = x[..., r::s]``, contiguous), so that a run of windows at
    step ``s`` reads contiguous slices instead of every s-th value."""

    def __init__(self, x: NDArray[np.float32] | None, axis: int,
                 phases: NDArray[np.float32] | None = None) -> None:
        self.x, self.phases = x, phases
        if phases is not None:
            self.step = phases.shape[0]
            self.shape: tuple[int, ...] = (*phases.shape[1:-1], phases.shape[-1] * self.step)
        elif x is not None:
            self.step, self.shape = 0, x.shape
        else:
            raise ValueError("_Source: no data")
        self.ndim = len(self.shape)
        self.axis = axis % self.ndim
        if phases is not None and self.axis != self.ndim - 1:
            raise ValueError("_Source: phases split the last axis")

    def run(self, start: int, step: int, count: int) -> NDArray[np.float32]:
        """Indices ``start + step * k``, k < count, along the axis."""
        if self.phases is not None and step == self.step:
            blk = start // step
            return self.phases[start % step][..., blk:blk + count]
        if self.x is None:
            return np.stack([self._column(start + step * k) for k in range(count)], axis=-1)
        return self.x[_along(self.ndim, self.axis, _strided(start, step, count))]

    def _column(self, c: int) -> NDArray[np.float32]:
        assert self.phases is not None
        return self.phases[c % self.step][..., c // self.step]

    def gather(self, idx: NDArray[np.int64]) -> NDArray[np.float32]:
        if self.x is None:
            return np.stack([self._column(int(c)) for c in idx], axis=-1)
        return np.take(self.x, idx, axis=self.axis)


@functools.lru_cache(maxsize=64)
def _aa_modes(in_size: int, out_size: int,
              bounds: Bounds | None) -> tuple[tuple[str, ...], Bounds | None]:
    """How the run of a pass computes accumulations 1, 2, ...: ``"add"`` (a rounded product
    then a rounded add: torch's unfused ones, or a product exact in float32), ``"f64"`` (fused,
    the float64 sum provably exact) or ``"fma"`` (fused, checked: :func:`fma32`); and the
    bounds of the pass's output (None: unknown)."""
    plan = _aa_plan(in_size, out_size)
    a, b, _ = plan.run
    taps = int(plan.xsize[a]) if b > a else 0
    w = plan.w[a:b]
    unfused = 4 * ((taps - 1) // 4)
    modes = []
    for j in range(1, taps):
        wj, prev = w[:, j], w[:, :j]
        if j <= unfused or _product_is_exact_f32(bounds, wj):
            modes.append("add")
            continue
        c_zero = not (prev != 0.0).any()
        acc_bounds = None if c_zero else _scaled(
            bounds, float(prev[prev != 0.0].min()), float(prev.astype(F64).sum(axis=1).max()))
        exact = _sum_is_exact(bounds, wj, acc_bounds, c_zero=c_zero)
        modes.append("f64" if exact else "fma")
    nz = plan.w[plan.w != 0.0]
    if not nz.size:
        return tuple(modes), None
    return tuple(modes), _scaled(bounds, float(nz.min()), float(plan.w.astype(F64).sum(axis=1).max()))


def _aa_run(src: _Source, acc: NDArray[np.float32], x0: int, step: int,
            w: NDArray[np.float32], modes: tuple[str, ...], scratch: Scratch) -> None:
    """The outputs of a run (windows ``x0 + step * k``, weights ``w``: count x max taps,
    accumulations as ``modes`` say) into ``acc``."""
    count = acc.shape[src.axis]
    bshape = [1] * src.ndim
    bshape[src.axis] = count
    np.multiply(src.run(x0, step, count), w[:, 0].reshape(bshape), out=acc)
    for j, mode in enumerate(modes, start=1):
        wb = w[:, j].reshape(bshape)
        t = src.run(x0 + j, step, count)
        if mode == "add":
            tmp32 = scratch.get("aa-t32", acc.shape, F32)
            np.multiply(t, wb, out=tmp32)
            np.add(acc, tmp32, out=acc)
        elif mode == "f64":
            tmp64 = scratch.get("aa-t64", acc.shape, F64)
            np.multiply(t, wb, out=tmp64, dtype=F64)  # float64 from float32 factors: exact
            np.add(tmp64, acc, out=acc, casting="unsafe")  # the exact sum, rounded once
        else:
            acc[...] = fma32(t, wb, acc)


def _aa_general(src: _Source, plan: _AaPlan, outs: NDArray[np.int64]) -> NDArray[np.float32]:
    """Outputs ``outs`` of a pass, gathered, each window with its own size (exact fma32)."""
    in_size = src.shape[src.axis]
    xmin, xsize, w = plan.xmin[outs], plan.xsize[outs], plan.w[outs]
    bshape = [1] * src.ndim
    bshape[src.axis] = len(outs)
    unfused = 4 * ((xsize - 1) // 4)  # accumulations 1 .. unfused are not fused
    acc = src.gather(np.minimum(xmin, in_size - 1)) * w[:, 0].reshape(bshape)
    for j in range(1, int(xsize.max())):
        t = src.gather(np.minimum(xmin + j, in_size - 1))
        wj = w[:, j].reshape(bshape)
        live = j < xsize  # past the window the weight is 0: either way leaves acc as it is
        fused = live & (j > unfused)
        plain = live & (j <= unfused)
        if not fused.any():
            acc = acc + t * wj
        elif not plain.any():
            acc = fma32(t, wj, acc)
        else:
            acc = np.where(fused.reshape(bshape), fma32(t, wj, acc), acc + t * wj)
    return acc


def _aa_pass(src: _Source, out_size: int, bounds: Bounds | None, y: NDArray[np.float32],
             scratch: Scratch) -> Bounds | None:
    """One antialiased bilinear pass along ``src``'s axis into ``y`` (torch's
    ``_separable_upsample_generic_Nd_kernel_impl_single_dim``, as fused by its AVX2 build);
    returns the bounds of its output."""
    axis = src.axis
    plan = _aa_plan(src.shape[axis], out_size)
    modes, out_bounds = _aa_modes(src.shape[axis], out_size, bounds)
    a, b, step = plan.run
    if b > a:
        _aa_run(src, y[_along(src.ndim, axis, slice(a, b))], int(plan.xmin[a]), step,
                plan.w[a:b], modes, scratch)
    if plan.edges.size:
        y[_along(src.ndim, axis, plan.edges)] = _aa_general(src, plan, plan.edges)
    return out_bounds


def _downscale(src_w: _Source, out_h: int, out_w: int, h_axis: int, bounds: Bounds | None,
               scratch: Scratch, own: bool) -> NDArray[np.float32] | None:
    """The width pass from ``src_w`` (if the width changes), then the height pass; None when
    neither changes. ``own``: the result may be a scratch array."""
    y: NDArray[np.float32] | None = None
    b = bounds
    if src_w.shape[src_w.axis] != out_w:
        shape = list(src_w.shape)
        shape[src_w.axis] = out_w
        y = scratch.get("aa-w", shape, F32)
        b = _aa_pass(src_w, out_w, b, y, scratch)
    if src_w.shape[h_axis] != out_h:
        src_h = _Source(y, h_axis) if y is not None else _Source(src_w.x, h_axis)
        shape = list(src_h.shape)
        shape[h_axis] = out_h
        out = scratch.get("aa-h", shape, F32) if own else np.empty(shape, F32)
        _aa_pass(src_h, out_h, b, out, scratch)
        return out
    return y if y is None or own else y.copy()


def downscale_aa(x: NDArray[np.float32], out_h: int, out_w: int, h_axis: int = -2,
                 w_axis: int = -1, bounds: Bounds | None = None) -> NDArray[np.float32]:
    """``F.interpolate(x, size=(out_h, out_w), mode="bilinear", align_corners=False,
    antialias=True)`` of float32 ``x`` whose height and width are ``h_axis`` and ``w_axis``
    (default: ... x H x W, torch's layout), byte for byte; the width first. ``bounds``: of
    ``x``'s values when known (else measured; they only decide where the exact fused
    multiply-add needs its check).

    Not for a width-1 output with a height pass: there torch's height pass repeats its first
    output row (its vertical kernel reads the weights of the first index of a run, and with
    width 1 a run goes down the height); ValueError."""
    x = np.asarray(x, dtype=F32)
    h_axis, w_axis = h_axis % x.ndim, w_axis % x.ndim
    if out_w == 1 and x.shape[h_axis] != out_h:
        raise ValueError("downscale_aa: a width-1 output with a height pass is not torch's resize")
    b = data_bounds(x) if bounds is None else bounds
    y = _downscale(_Source(x, w_axis), out_h, out_w, h_axis, b, Scratch(), own=False)
    return x.copy() if y is None else y


def resize_images(images: NDArray[np.uint8], out_w: int, out_h: int,
                  scratch: Scratch | None = None) -> NDArray[np.float32]:
    """N x H x W x C uint8 images -> N x C x out_h x out_w float32 (contiguous):
    ``x.permute(0, 3, 1, 2).float() / 255`` then torch's antialiased bilinear resize, byte for
    byte (the values are in [0, 1] with no nonzero value below 1/255: known bounds). With
    ``scratch`` the result may be one of its arrays (valid until its next use).

    When the width's windows step by ``s`` (the factor of an integer downscale), the images
    are converted straight into ``s`` phases of their columns, which the width pass then reads
    contiguously."""
    n, h, w, c = images.shape
    if out_w == 1 and h != out_h:
        raise ValueError("resize_images: a width-1 output with a height pass is not torch's resize")
    ws = scratch if scratch is not None else Scratch()
    s = _aa_plan(w, out_w).run[2] if w != out_w else 1
    if s > 1 and w % s == 0:
        phases = ws.get("img-phases", (s, n, c, h, w // s), F32)
        np.copyto(phases, images.reshape(n, h, w // s, s, c).transpose(3, 0, 4, 1, 2),
                  casting="unsafe")
        phases /= F32(255.0)
        src = _Source(None, 3, phases)
    else:
        x = ws.get("img", (n, c, h, w), F32)
        np.copyto(x, images.transpose(0, 3, 1, 2), casting="unsafe")
        x /= F32(255.0)
        src = _Source(x, 3)
    y = _downscale(src, out_h, out_w, 2, _IMAGE_BOUNDS, ws, own=scratch is not None)
    if y is None:  # no resize: the images / 255
        y = np.empty((n, c, h, w), F32)
        np.copyto(y, images.transpose(0, 3, 1, 2), casting="unsafe")
        y /= F32(255.0)
    return y


def bilinear_taps(
    in_size: int, out_size: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float32], NDArray[np.float32]]:
    """Torch's bilinear indices and lambdas of one dimension (``compute_source_index_and_lambda``
    in float32, align_corners False, no scale factor given): ``i0, i1, l0, l1``."""
    o = np.arange(out_size)
    if in_size == out_size:
        return o, o.copy(), np.ones(out_size, F32), np.zeros(out_size, F32)
    scale = F32(in_size) / F32(out_size)
    src = fma32(np.full(out_size, scale, F32), o.astype(F32) + F32(0.5), F32(-0.5))
    src = np.where(src < 0.0, F32(0.0), src)
    i0 = np.minimum(np.floor(src).astype(np.int64), in_size - 1)
    l1 = np.clip(src - i0.astype(F32), F32(0.0), F32(1.0)).astype(F32)
    i1 = i0 + (i0 < in_size - 1)
    l0 = (F32(1.0) - l1).astype(F32)
    return i0, i1, l0, l1


@dataclass(frozen=True)
class _LerpPlan:
    """``fma(x[i0], l0, x[i1] * l1)`` along one axis: regular segments (outputs ``o0 + f * k``
    read ``i0 + k`` and ``i0 + k + 1`` with one pair of lambdas; the phases of an integer
    upscale by f), and the other outputs, gathered."""

    i0: NDArray[np.int64]
    i1: NDArray[np.int64]
    l0: NDArray[np.float32]
    l1: NDArray[np.float32]
    segments: tuple[tuple[int, int, int, int, np.float32, np.float32], ...]  # o0, f, count, i0, l0, l1
    rest: NDArray[np.int64]


@functools.lru_cache(maxsize=32)
def _lerp_plan(in_size: int, out_size: int) -> _LerpPlan:
    i0, i1, l0, l1 = bilinear_taps(in_size, out_size)
    f = out_size // in_size if out_size > in_size and out_size % in_size == 0 else 0
    segments = []
    covered = np.zeros(out_size, dtype=bool)
    for r in range(f):
        outs = np.arange(r, out_size, f)
        k = np.arange(len(outs))
        mid = outs[len(outs) // 2]
        ok = ((i1[outs] == i0[outs] + 1) & (l0[outs] == l0[mid]) & (l1[outs] == l1[mid])
              & (i0[outs] - k == i0[mid] - len(outs) // 2))
        best, start = (0, 0), None
        for q in range(len(outs) + 1):  # the longest run of regular outputs of this phase
            if q < len(outs) and ok[q]:
                start = q if start is None else start
            elif start is not None:
                best = max(best, (q - start, start))
                start = None
        count, q0 = best
        if count:
            o0 = int(outs[q0])
            segments.append((o0, f, count, int(i0[o0]), l0[o0], l1[o0]))
            covered[o0:o0 + f * (count - 1) + 1:f] = True
    rest = np.nonzero(~covered)[0].astype(np.int64)
    for arr in (i0, i1, l0, l1, rest):
        arr.setflags(write=False)
    return _LerpPlan(i0, i1, l0, l1, tuple(segments), rest)


def _lerp_axis(x: NDArray[np.float32], axis: int, plan: _LerpPlan, exact: bool,
               out: NDArray[np.float32], scratch: Scratch) -> None:
    """``out = fma(x[i0], l0, x[i1] * l1)`` along ``axis`` (float32; ``exact``: every float64
    sum is known exact, so a single rounding of it is the fused multiply-add)."""
    nd = x.ndim
    parts: list[tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32] | np.float32,
                      NDArray[np.float32] | np.float32, tuple[slice | NDArray[np.int64], ...]]] = []
    for o0, f, count, i0, l0, l1 in plan.segments:
        parts.append((x[_along(nd, axis, slice(i0, i0 + count))],
                      x[_along(nd, axis, slice(i0 + 1, i0 + 1 + count))], l0, l1,
                      _along(nd, axis, _strided(o0, f, count))))
    if plan.rest.size:
        bshape = [1] * nd
        bshape[axis] = plan.rest.size
        parts.append((np.take(x, plan.i0[plan.rest], axis=axis),
                      np.take(x, plan.i1[plan.rest], axis=axis),
                      plan.l0[plan.rest].reshape(bshape), plan.l1[plan.rest].reshape(bshape),
                      _along(nd, axis, plan.rest)))
    for a, b, la, lb, where in parts:
        pb = scratch.get("lerp-b", a.shape, F32)
        np.multiply(b, lb, out=pb)
        if exact:
            s = scratch.get("lerp-64", a.shape, F64)
            np.multiply(a, la, out=s, dtype=F64)
            if isinstance(where[axis], slice):
                np.add(s, pb, out=out[where], casting="unsafe")
            else:
                out[where] = (s + pb).astype(F32)
        else:
            out[where] = fma32(a, la, pb)


def _lerp_is_exact(x: Bounds | None, la: NDArray[np.float32], lb: NDArray[np.float32]) -> bool:
    """Whether every ``x0 * la + RN32(x1 * lb)`` is exact in float64, x0 and x1 in bounds."""
    nz = lb[lb != 0.0]
    if x is None:
        return False
    if nz.size == 0:
        return _sum_is_exact(x, la, None, c_zero=True)
    return _sum_is_exact(x, la, _scaled(x, float(nz.min()), float(nz.max())))


def upsample_bilinear(d: NDArray[np.float32], out_h: int, out_w: int,
                      scratch: Scratch | None = None) -> NDArray[np.float32]:
    """``F.interpolate(d[:, None], size=(out_h, out_w), mode="bilinear",
    align_corners=False)[:, 0]`` of float32 ``d`` (N x H x W, one channel), byte for byte; a
    new array (``scratch``: for the temporaries).

    Torch takes this generic kernel for one channel when ``out_h + out_w > 128`` (smaller
    outputs go to another kernel, with other roundings); smaller sizes raise ValueError."""
    if out_h + out_w <= 128:
        raise ValueError(f"upsample_bilinear: {out_w}x{out_h} is torch's other kernel (h + w <= 128)")
    ws = scratch if scratch is not None else Scratch()
    d = np.asarray(d, dtype=F32)
    h, w = d.shape[-2], d.shape[-1]
    ph, pw = _lerp_plan(h, out_h), _lerp_plan(w, out_w)
    b = data_bounds(d)
    # t of every input row, x[h, w0] * l0 + x[h, w1] * l1, then the rows' t0 * h0 + t1 * h1
    rows = ws.get("up-rows", (*d.shape[:-1], out_w), F32)
    _lerp_axis(d, d.ndim - 1, pw, _lerp_is_exact(b, pw.l0, pw.l1), rows, ws)
    lam = np.concatenate([pw.l0, pw.l1])
    nz = lam[lam != 0.0]
    rb = _scaled(b, float(nz.min()), float((pw.l0.astype(F64) + pw.l1).max())) if nz.size else None
    out = np.empty((*d.shape[:-2], out_h, out_w), F32)
    _lerp_axis(rows, d.ndim - 2, ph, _lerp_is_exact(rb, ph.l0, ph.l1), out, ws)
    return out
