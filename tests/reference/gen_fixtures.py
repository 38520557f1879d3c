#!/usr/bin/python3
"""Writes the PyTorch reference fixtures that tests/core/test_parity.cpp checks our ops against.

Run from the repo root with Debian's PyTorch (1.13):
    /usr/bin/python3 tests/reference/gen_fixtures.py
It rewrites tests/reference/fixtures/*.bin, one file per case, in the format of
tests/reference/FORMAT.md. The output is deterministic: every case seeds torch with a hash of its
own name, so adding or removing a case changes no other file.

How a case is made:
  - inputs are drawn at random, then rounded to float32 (the values the C++ test will see), and kept
    away from the op's kinks (|x| > 0.05 from 0 for abs/relu/elu, from lo/hi for clamp, no ties for
    min/max/max_pool, bilinear sample points away from integer pixel positions), so that the
    reference gradient is the one every correct implementation must give; the "on the kinks" cases
    then put inputs exactly on them, to pin PyTorch's subgradients there;
  - the forward output and the gradients of sum(out * gout) with respect to every differentiable
    input ("grad_<input>") are computed in float64 from those float32 values, then stored as
    float32: the reference is exact to float32 and only our float32 arithmetic is being tested;
  - "gout" is a random weight tensor of the output's shape (also float32-exact).
"""
import json
import os
import struct
import sys
import zlib
from collections import OrderedDict

import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
OUT_DIR = os.path.join(HERE, "fixtures")
MAGIC = b"DDFX"
VERSION = 1

CASES = OrderedDict()  # name -> function returning a case dict


def case(name):
    def register(fn):
        assert name not in CASES, name
        CASES[name] = fn
        return fn

    return register


# ---- input helpers: float32-exact values, drawn from torch's seeded generator ----


def f32(t):
    """Rounds to float32 and returns float64 holding exactly those values."""
    return t.to(torch.float32).to(torch.float64)


def bf16(t):
    """Rounds to bfloat16 (to nearest, ties to even) and returns float64 holding those values."""
    return t.to(torch.bfloat16).to(torch.float64)


def randn(*shape, std=1.0):
    return f32(torch.randn(shape, dtype=torch.float64) * std)


def uniform(*shape, lo=0.0, hi=1.0):
    return f32(torch.rand(shape, dtype=torch.float64) * (hi - lo) + lo)


def uniform_away(*shape, lo, hi, kinks, margin=0.05):
    """Uniform in [lo, hi], redrawing every value within `margin` of a kink."""
    x = uniform(*shape, lo=lo, hi=hi)
    for _ in range(100):
        bad = torch.zeros_like(x, dtype=torch.bool)
        for k in kinks:
            bad |= (x - k).abs() <= margin
        if not bad.any():
            return x
        x = torch.where(bad, uniform(*shape, lo=lo, hi=hi), x)
    raise RuntimeError("uniform_away: could not avoid the kinks")


def signed_away(*shape, margin=0.05, hi=2.0):
    """Random sign times a magnitude in [2 * margin, hi]: never within `margin` of 0."""
    mag = uniform(*shape, lo=2 * margin, hi=hi)
    sign = torch.where(torch.rand(*shape) < 0.5, -1.0, 1.0).to(torch.float64)
    return mag * sign


def distinct(*shape, lo=-2.0, hi=2.0):
    """All values distinct (a random permutation of an even grid): no ties for min/max/max_pool."""
    n = 1
    for s in shape:
        n *= s
    grid = torch.linspace(lo, hi, n, dtype=torch.float64)
    return f32(grid[torch.randperm(n)].reshape(*shape))


def mask(*shape, p=0.5):
    return (torch.rand(*shape) < p).to(torch.float64)


def kaiming(cout, cin, k):
    """Weights scaled by 1/sqrt(fan_in) so conv outputs are O(1) (absolute tolerances stay fair)."""
    return randn(cout, cin, k, k, std=1.0 / (cin * k * k) ** 0.5)


def make(op, inputs, grads, fn, params=None, int_outputs=(), gout_rounding=f32):
    """A case: `fn(**inputs)` returns the differentiable output "out" (or a dict of outputs, in which
    "out" is the differentiable one; names in `int_outputs` hold exact integers). `gout_rounding`
    makes the output gradient exact in the op's arithmetic (bf16 for the bf16 convolution)."""
    return dict(op=op, inputs=inputs, grads=list(grads), fn=fn, params=params or {},
                int_outputs=list(int_outputs), gout_rounding=gout_rounding)


# ---- elementwise ----

A_SHAPE, B_SHAPE = (2, 3, 4, 5), (3, 1, 5)  # broadcasting: [2, 3, 4, 5] with [3, 1, 5]

for _name, _f in [("add", torch.add), ("sub", torch.sub), ("mul", torch.mul)]:
    @case(f"{_name}-broadcast")
    def _binary(_f=_f, _name=_name):
        return make(_name, dict(a=randn(*A_SHAPE), b=randn(*B_SHAPE)), "ab", lambda a, b: _f(a, b))

    @case(f"{_name}-broadcast_rev")  # the broadcast operand first
    def _binary_rev(_f=_f, _name=_name):
        return make(_name, dict(a=randn(*B_SHAPE), b=randn(*A_SHAPE)), "ab", lambda a, b: _f(a, b))

    @case(f"{_name}-same")
    def _binary_same(_f=_f, _name=_name):
        return make(_name, dict(a=randn(*A_SHAPE), b=randn(*A_SHAPE)), "ab", lambda a, b: _f(a, b))


@case("div-broadcast")
def _div():
    # |b| >= 0.5: the quotient and its gradient stay O(1).
    return make("div", dict(a=randn(*A_SHAPE), b=signed_away(*B_SHAPE, margin=0.25, hi=2.0)), "ab",
                lambda a, b: a / b)


@case("div-broadcast_rev")
def _div_rev():
    return make("div", dict(a=randn(*B_SHAPE), b=signed_away(*A_SHAPE, margin=0.25, hi=2.0)), "ab",
                lambda a, b: a / b)


for _name, _f in [("minimum", torch.minimum), ("maximum", torch.maximum)]:
    @case(f"{_name}-same")
    def _minmax(_f=_f, _name=_name):
        # a = b + d with |d| > 0.05: never a tie, so the gradient goes to exactly one side.
        b = randn(*A_SHAPE)
        a = f32(b + signed_away(*A_SHAPE, hi=1.0))
        assert ((a - b).abs() > 0.05).all()
        return make(_name, dict(a=a, b=b), "ab", lambda a, b: _f(a, b))

    @case(f"{_name}-broadcast")
    def _minmax_b(_f=_f, _name=_name):
        b = randn(*B_SHAPE)
        a = f32(b.expand(*A_SHAPE) + signed_away(*A_SHAPE, hi=1.0))
        assert ((a - b).abs() > 0.05).all()
        return make(_name, dict(a=a, b=b), "ab", lambda a, b: _f(a, b))


@case("pow-2.5")
def _pow():
    return make("pow", dict(a=uniform(*A_SHAPE, lo=0.2, hi=2.0)), "a", lambda a: a ** 2.5,
                dict(exponent=2.5))


@case("add_scalar-0.7")
def _add_scalar():
    return make("add_scalar", dict(a=randn(*A_SHAPE)), "a", lambda a: a + 0.7, dict(scalar=0.7))


@case("mul_scalar-m1.3")
def _mul_scalar():
    return make("mul_scalar", dict(a=randn(*A_SHAPE)), "a", lambda a: a * -1.3, dict(scalar=-1.3))


@case("neg-plain")
def _neg():
    return make("neg", dict(a=randn(*A_SHAPE)), "a", lambda a: -a)


@case("exp-plain")
def _exp():
    return make("exp", dict(a=uniform(*A_SHAPE, lo=-3.0, hi=3.0)), "a", lambda a: torch.exp(a))


@case("log-plain")
def _log():
    return make("log", dict(a=uniform(*A_SHAPE, lo=0.1, hi=5.0)), "a", lambda a: torch.log(a))


@case("abs-plain")
def _abs():
    return make("abs", dict(a=signed_away(*A_SHAPE)), "a", lambda a: torch.abs(a))


@case("sqrt-plain")
def _sqrt():
    return make("sqrt", dict(a=uniform(*A_SHAPE, lo=0.1, hi=4.0)), "a", lambda a: torch.sqrt(a))


@case("clamp-m0.5_0.5")
def _clamp():
    lo, hi = -0.5, 0.5
    a = uniform_away(*A_SHAPE, lo=-1.0, hi=1.0, kinks=[lo, hi])
    return make("clamp", dict(a=a), "a", lambda a: a.clamp(lo, hi), dict(lo=lo, hi=hi))


@case("relu-plain")
def _relu():
    return make("relu", dict(a=signed_away(*A_SHAPE)), "a", lambda a: F.relu(a))


@case("elu-alpha1")
def _elu():
    return make("elu", dict(a=signed_away(*A_SHAPE, hi=3.0)), "a", lambda a: F.elu(a, 1.0),
                dict(alpha=1.0))


@case("elu-alpha0.5")
def _elu_half():
    return make("elu", dict(a=signed_away(*A_SHAPE, hi=3.0)), "a", lambda a: F.elu(a, 0.5),
                dict(alpha=0.5))


@case("sigmoid-plain")
def _sigmoid():
    return make("sigmoid", dict(a=uniform(*A_SHAPE, lo=-5.0, hi=5.0)), "a", lambda a: torch.sigmoid(a))


@case("where-same")
def _where():
    return make("where", dict(cond=mask(*A_SHAPE), a=randn(*A_SHAPE), b=randn(*A_SHAPE)), "ab",
                lambda cond, a, b: torch.where(cond != 0, a, b))


@case("where-broadcast")  # cond [4, 1], a [2, 3, 4, 5], b [3, 1, 5]
def _where_b():
    return make("where", dict(cond=mask(4, 1), a=randn(*A_SHAPE), b=randn(*B_SHAPE)), "ab",
                lambda cond, a, b: torch.where(cond != 0, a, b))


@case("gt-broadcast")
def _gt():
    b = randn(*B_SHAPE)
    a = f32(b.expand(*A_SHAPE) + signed_away(*A_SHAPE, hi=1.0))
    return make("gt", dict(a=a, b=b), "", lambda a, b: (a > b).double())


@case("lt-broadcast")
def _lt():
    b = randn(*B_SHAPE)
    a = f32(b.expand(*A_SHAPE) + signed_away(*A_SHAPE, hi=1.0))
    return make("lt", dict(a=a, b=b), "", lambda a, b: (a < b).double())


@case("gt_scalar-0.3")
def _gt_s():
    a = uniform_away(*A_SHAPE, lo=-1.0, hi=1.0, kinks=[0.3])
    return make("gt_scalar", dict(a=a), "", lambda a: (a > 0.3).double(), dict(scalar=0.3))


@case("lt_scalar-0.3")
def _lt_s():
    a = uniform_away(*A_SHAPE, lo=-1.0, hi=1.0, kinks=[0.3])
    return make("lt_scalar", dict(a=a), "", lambda a: (a < 0.3).double(), dict(scalar=0.3))


@case("sum_to-3_1_5")
def _sum_to():
    return make("sum_to", dict(a=randn(*A_SHAPE)), "a", lambda a: a.sum(0).sum(1, keepdim=True),
                dict(shape=[3, 1, 5]))


@case("sum_to-1_4_1")
def _sum_to2():
    return make("sum_to", dict(a=randn(*A_SHAPE)), "a",
                lambda a: a.sum(0).sum(0, keepdim=True).sum(2, keepdim=True), dict(shape=[1, 4, 1]))


# ---- reductions ----

R_SHAPE = (2, 3, 4, 5)


@case("sum-all")
def _sum_all():
    return make("sum", dict(a=randn(*R_SHAPE)), "a", lambda a: a.sum(), dict(dims=None))


@case("mean-all")
def _mean_all():
    return make("mean", dict(a=randn(*R_SHAPE)), "a", lambda a: a.mean(), dict(dims=None))


for _name in ["sum", "mean"]:
    for _dims in [[1], [0, 2], [-1], [1, 2, 3]]:
        for _keep in [False, True]:
            _tag = "_".join(str(d) for d in _dims).replace("-", "m")

            @case(f"{_name}-dims{_tag}_keep{int(_keep)}")
            def _red(_name=_name, _dims=_dims, _keep=_keep):
                f = torch.sum if _name == "sum" else torch.mean
                return make(_name, dict(a=randn(*R_SHAPE)), "a",
                            lambda a: f(a, dim=_dims, keepdim=_keep), dict(dims=_dims, keepdim=_keep))

for _name in ["min", "max"]:
    for _dim, _keep in [(1, False), (1, True), (-1, False), (0, True)]:
        @case(f"{_name}-dim{_dim}_keep{int(_keep)}".replace("-1", "m1"))
        def _minmax_dim(_name=_name, _dim=_dim, _keep=_keep):
            f = torch.min if _name == "min" else torch.max

            def fn(a):
                values, indices = f(a, dim=_dim, keepdim=_keep)
                return dict(out=values, indices=indices.double())

            return make(_name, dict(a=distinct(*R_SHAPE)), "a", fn, dict(dim=_dim, keepdim=_keep),
                        int_outputs=["indices"])

for _name in ["argmin", "argmax"]:
    for _dim, _keep in [(1, False), (1, True), (3, False), (-2, True)]:
        @case(f"{_name}-dim{_dim}_keep{int(_keep)}".replace("-2", "m2"))
        def _arg(_name=_name, _dim=_dim, _keep=_keep):
            f = torch.argmin if _name == "argmin" else torch.argmax
            return make(_name, dict(a=distinct(*R_SHAPE)), "",
                        lambda a: f(a, dim=_dim, keepdim=_keep).double(),
                        dict(dim=_dim, keepdim=_keep), int_outputs=["out"])


# ---- matmul ----


@case("matmul-2d")
def _mm():
    return make("matmul", dict(a=randn(5, 7), b=randn(7, 4)), "ab", lambda a, b: torch.matmul(a, b))


@case("matmul-3d")
def _bmm():
    return make("matmul", dict(a=randn(3, 5, 7), b=randn(3, 7, 4)), "ab", lambda a, b: torch.matmul(a, b))


# ---- joining and indexing ----


@case("concat-dim1")
def _cat1():
    ins = dict(t0=randn(2, 3, 4), t1=randn(2, 1, 4), t2=randn(2, 2, 4))
    return make("concat", ins, list(ins), lambda **t: torch.cat(list(t.values()), 1), dict(dim=1))


@case("concat-dim0")
def _cat0():
    ins = dict(t0=randn(1, 3, 4), t1=randn(2, 3, 4))
    return make("concat", ins, list(ins), lambda **t: torch.cat(list(t.values()), 0), dict(dim=0))


@case("concat-dimm1")
def _catm1():
    ins = dict(t0=randn(2, 3, 4), t1=randn(2, 3, 1), t2=randn(2, 3, 3))
    return make("concat", ins, list(ins), lambda **t: torch.cat(list(t.values()), -1), dict(dim=-1))


for _dim in [0, 1, 3, -1]:
    @case(f"stack-dim{_dim}".replace("-1", "m1"))
    def _stack(_dim=_dim):
        ins = dict(t0=randn(2, 3, 4), t1=randn(2, 3, 4), t2=randn(2, 3, 4))
        return make("stack", ins, list(ins), lambda **t: torch.stack(list(t.values()), _dim),
                    dict(dim=_dim))


@case("masked_select-same")
def _msel():
    return make("masked_select", dict(a=randn(3, 4, 5), mask=mask(3, 4, 5)), "a",
                lambda a, mask: torch.masked_select(a, mask != 0))


@case("masked_select-broadcast")  # mask [4, 5] broadcast to a [3, 4, 5]
def _msel_b():
    return make("masked_select", dict(a=randn(3, 4, 5), mask=mask(4, 5)), "a",
                lambda a, mask: torch.masked_select(a, mask != 0))


# ---- convolution ----

for _k, _s, _p, _d, _hw in [(1, 1, 0, 1, (9, 11)), (1, 2, 0, 1, (9, 11)), (3, 1, 1, 1, (9, 11)),
                            (3, 2, 1, 1, (9, 11)), (7, 2, 3, 1, (13, 15)), (3, 1, 2, 2, (9, 11))]:
    for _bias in [True, False]:
        @case(f"conv2d-k{_k}_s{_s}_p{_p}_d{_d}_{'bias' if _bias else 'nobias'}")
        def _conv(_k=_k, _s=_s, _p=_p, _d=_d, _hw=_hw, _bias=_bias):
            ins = dict(x=randn(2, 3, *_hw), weight=kaiming(4, 3, _k))
            if _bias:
                ins["bias"] = randn(4, std=0.5)
            return make("conv2d", ins, list(ins),
                        lambda x, weight, bias=None: F.conv2d(x, weight, bias, _s, _p, _d),
                        dict(stride=_s, padding=_p, dilation=_d, bias=_bias))


# Batch 1 and wider channels: the shapes where the kernels split rows (not images) across threads
# and where the GEMM blocks have tails.
for _n, _cin, _cout, _k, _s, _p, _hw in [(1, 16, 24, 3, 1, 1, (12, 14)), (1, 32, 20, 1, 2, 0, (9, 13)),
                                         (1, 5, 17, 7, 2, 3, (15, 17))]:
    @case(f"conv2d-k{_k}_s{_s}_p{_p}_d1_bias_n{_n}_{_cin}to{_cout}")
    def _conv_wide(_n=_n, _cin=_cin, _cout=_cout, _k=_k, _s=_s, _p=_p, _hw=_hw):
        ins = dict(x=randn(_n, _cin, *_hw), weight=kaiming(_cout, _cin, _k), bias=randn(_cout, std=0.5))
        return make("conv2d", ins, list(ins), lambda x, weight, bias: F.conv2d(x, weight, bias, _s, _p),
                    dict(stride=_s, padding=_p, dilation=1, bias=True))


# bf16 products (ConvPrecision::bf16): inputs and gout exact in bfloat16, so that every product is
# exact in float32 and the float64 reference holds for our bf16 kernels as for the float32 ones.
# 64 channels in and out over 512 columns: the smallest shape on which the op takes bf16 for all
# three passes (conv2d_bf16_pays).
@case("conv2d_bf16-k3_s1_p1_d1_bias_n1_64to64")
def _conv_bf16():
    ins = dict(x=bf16(randn(1, 64, 16, 32)), weight=bf16(kaiming(64, 64, 3)), bias=randn(64, std=0.5))
    return make("conv2d_bf16", ins, list(ins), lambda x, weight, bias: F.conv2d(x, weight, bias, 1, 1),
                dict(stride=1, padding=1, dilation=1, bias=True), gout_rounding=bf16)


# ---- batch norm ----

BN_SHAPE = (2, 4, 5, 7)
BN_MOMENTUM, BN_EPS = 0.1, 1e-5


def bn_inputs(relu, training):
    x = randn(*BN_SHAPE, std=1.5) + 0.3
    gamma = uniform(BN_SHAPE[1], lo=0.5, hi=1.5) * torch.where(torch.arange(4) == 2, -1.0, 1.0)
    gamma = f32(gamma)
    beta = randn(BN_SHAPE[1], std=0.5)
    rm = randn(BN_SHAPE[1], std=0.5)
    rv = uniform(BN_SHAPE[1], lo=0.5, hi=2.0)
    if relu:
        # Keep the ReLU kink away from every element: beta puts each channel's zero in the middle
        # of the widest gap between its normalised values near the centre.
        if training:
            mean = x.mean(dim=(0, 2, 3))
            var = x.var(dim=(0, 2, 3), unbiased=False)
        else:
            mean, var = rm, rv
        xhat = (x - mean[None, :, None, None]) / (var[None, :, None, None] + BN_EPS).sqrt()
        betas = []
        for c in range(BN_SHAPE[1]):
            v = xhat[:, c].flatten().sort().values
            v = v[(v > -1.0) & (v < 1.0)]
            gaps = v[1:] - v[:-1]
            i = int(gaps.argmax())
            betas.append(-gamma[c] * (v[i] + v[i + 1]) / 2)
        beta = f32(torch.stack(betas))
        y = gamma[None, :, None, None] * xhat + beta[None, :, None, None]
        assert y.abs().min() > 0.05, float(y.abs().min())
    return dict(x=x, gamma=gamma, beta=beta, running_mean=rm, running_var=rv)


for _relu in [False, True]:
    for _training in [True, False]:
        _op = "batch_norm2d_relu" if _relu else "batch_norm2d"

        @case(f"{_op}-{'train' if _training else 'eval'}")
        def _bn(_relu=_relu, _training=_training, _op=_op):
            def fn(x, gamma, beta, running_mean, running_var):
                rm, rv = running_mean.detach().clone(), running_var.detach().clone()
                y = F.batch_norm(x, rm, rv, gamma, beta, _training, BN_MOMENTUM, BN_EPS)
                if _relu:
                    y = F.relu(y)
                return dict(out=y, running_mean_out=rm, running_var_out=rv)

            return make(_op, bn_inputs(_relu, _training), ["x", "gamma", "beta"], fn,
                        dict(training=_training, momentum=BN_MOMENTUM, eps=BN_EPS))


# ---- pooling and padding ----

P_SHAPE = (2, 3, 9, 11)


@case("max_pool2d-k3_s2_p1")
def _maxpool():
    return make("max_pool2d", dict(x=distinct(*P_SHAPE)), "x", lambda x: F.max_pool2d(x, 3, 2, 1),
                dict(kernel=3, stride=2, padding=1))


@case("max_pool2d-k3_s2_p1_n1")  # batch 1, a wider plane: the vectorised interior path
def _maxpool_n1():
    return make("max_pool2d", dict(x=distinct(1, 3, 21, 38)), "x", lambda x: F.max_pool2d(x, 3, 2, 1),
                dict(kernel=3, stride=2, padding=1))


@case("max_pool2d-k2_s2_p0")
def _maxpool2():
    return make("max_pool2d", dict(x=distinct(2, 3, 8, 10)), "x",
                lambda x: F.max_pool2d(x, 2, 2, 0), dict(kernel=2, stride=2, padding=0))


@case("avg_pool2d-k3_s1_p0")
def _avgpool():
    return make("avg_pool2d", dict(x=randn(*P_SHAPE)), "x", lambda x: F.avg_pool2d(x, 3, 1, 0),
                dict(kernel=3, stride=1, padding=0))


@case("avg_pool2d-k3_s2_p1")  # zero padding counted in the divisor (count_include_pad=True)
def _avgpool2():
    return make("avg_pool2d", dict(x=randn(*P_SHAPE)), "x",
                lambda x: F.avg_pool2d(x, 3, 2, 1, count_include_pad=True),
                dict(kernel=3, stride=2, padding=1))


for _pad in [1, 2]:
    @case(f"reflection_pad2d-p{_pad}")
    def _rpad(_pad=_pad):
        return make("reflection_pad2d", dict(x=randn(2, 3, 5, 7)), "x",
                    lambda x: F.pad(x, (_pad,) * 4, mode="reflect"), dict(pad=_pad))


# ---- resampling ----


@case("upsample_nearest2d-x2")
def _nearest():
    return make("upsample_nearest2d", dict(x=randn(2, 3, 4, 5)), "x",
                lambda x: F.interpolate(x, scale_factor=2, mode="nearest"), dict(scale=2))


@case("upsample_nearest2d-x3")
def _nearest3():
    return make("upsample_nearest2d", dict(x=randn(1, 2, 3, 4)), "x",
                lambda x: F.interpolate(x, scale_factor=3, mode="nearest"), dict(scale=3))


for _out in [(8, 10), (7, 9)]:  # 2x, and a non-integer ratio (4x5 -> 7x9)
    for _ac in [False, True]:
        @case(f"upsample_bilinear2d-{_out[0]}x{_out[1]}_ac{int(_ac)}")
        def _bilinear(_out=_out, _ac=_ac):
            return make("upsample_bilinear2d", dict(x=randn(2, 3, 4, 5)), "x",
                        lambda x: F.interpolate(x, size=_out, mode="bilinear", align_corners=_ac),
                        dict(out_h=_out[0], out_w=_out[1], align_corners=_ac))


def sample_grid_away(n, ho, wo, h, w, align_corners, margin=0.05):
    """A grid of (x, y) whose pixel positions lie in [-1.7, size + 0.7] (so some normalised
    coordinates are outside [-1, 1], wholly outside the image too) and at least `margin` from any
    integer (where bilinear interpolation, and the border clamp, have their kinks)."""
    gen_size = [w, h]
    comps = []
    for size in gen_size:
        p = uniform(n, ho, wo, lo=-1.7, hi=size + 0.7)
        for _ in range(200):
            bad = (p - p.round()).abs() <= margin
            if not bad.any():
                break
            p = torch.where(bad, uniform(n, ho, wo, lo=-1.7, hi=size + 0.7), p)
        if align_corners:
            g = f32(p / (size - 1) * 2 - 1)
            back = (g + 1) / 2 * (size - 1)
        else:
            g = f32((p * 2 + 1) / size - 1)
            back = ((g + 1) * size - 1) / 2
        assert ((back - back.round()).abs() > margin * 0.9).all()
        comps.append(g)
    grid = torch.stack(comps, dim=-1)
    assert (grid < -1).any() and (grid > 1).any()
    return grid


for _padding in ["zeros", "border"]:
    for _ac in [False, True]:
        @case(f"grid_sample-{_padding}_ac{int(_ac)}")
        def _gs(_padding=_padding, _ac=_ac):
            x = randn(2, 3, 5, 7)
            grid = sample_grid_away(2, 4, 6, 5, 7, _ac)
            return make("grid_sample", dict(x=x, grid=grid), ["x", "grid"],
                        lambda x, grid: F.grid_sample(x, grid, mode="bilinear",
                                                      padding_mode=_padding, align_corners=_ac),
                        dict(padding=_padding, align_corners=_ac))


@case("grid_sample-zeros_ac0_n1")  # batch 1: the kernel must split rows, not images
def _gs_n1():
    x = randn(1, 4, 9, 13)
    grid = sample_grid_away(1, 7, 11, 9, 13, False)
    return make("grid_sample", dict(x=x, grid=grid), ["x", "grid"],
                lambda x, grid: F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros",
                                              align_corners=False),
                dict(padding="zeros", align_corners=False))


# ---- the plane-sweep cost (ManyDepth / DynamicDepth Eq. 3, core/plane_sweep.h) ----


def warped_planes(f_s, pos):
    """[B, P, C, h, w]: f_s bilinearly sampled at each plane's points, pos in pixels of f_s, zeros
    outside (grid_sample with align_corners=True)."""
    h, w = f_s.shape[2], f_s.shape[3]
    grid = torch.stack([pos[..., 0] / (w - 1) * 2 - 1, pos[..., 1] / (h - 1) * 2 - 1], dim=-1)
    return torch.stack([F.grid_sample(f_s, grid[:, p], mode="bilinear", padding_mode="zeros",
                                      align_corners=True) for p in range(pos.shape[1])], dim=1)


def plane_sweep_cost(f_t, f_s, pos):
    """cost[b, p] = mean over channels of |f_t - warped_planes(f_s, pos)[b, p]|: what
    dd::plane_sweep_cost computes without the P copies."""
    return (f_t.unsqueeze(1) - warped_planes(f_s, pos)).abs().mean(dim=2)


@case("plane_sweep_cost-b2_c4_p3")
def _plane_sweep():
    B, C, P, h, w = 2, 4, 3, 5, 7
    f_s = randn(B, C, h, w)
    # Sample points in pixels, some outside the map (zeros there), none within 0.05 of an integer
    # (the bilinear kinks): sample_grid_away's normalised grid taken back to pixels.
    grid = sample_grid_away(B * P, h, w, h, w, True).reshape(B, P, h, w, 2)
    pos = f32(torch.stack([(grid[..., 0] + 1) / 2 * (w - 1), (grid[..., 1] + 1) / 2 * (h - 1)],
                          dim=-1))
    # f_t at least 0.05 from every warped value, so that no |f_t - warped| sits at its kink.
    with torch.no_grad():
        samples = warped_planes(f_s, pos)
    f_t = randn(B, C, h, w)
    for _ in range(200):
        bad = ((f_t.unsqueeze(1) - samples).abs() <= 0.05).any(dim=1)
        if not bad.any():
            break
        f_t = torch.where(bad, randn(B, C, h, w), f_t)
    assert not ((f_t.unsqueeze(1) - samples).abs() <= 0.05).any()
    return make("plane_sweep_cost", dict(f_t=f_t, f_s=f_s, pos=pos), ["f_t", "f_s"],
                plane_sweep_cost)


# ---- the pose (Monodepth2's transformation_from_parameters, geometry/pose.h) ----


def rot_from_axisangle(vec):
    """Monodepth2's layers.rot_from_axisangle: vec [B, 3] axis-angle -> [B, 4, 4] rotation."""
    angle = torch.norm(vec, 2, 1, True)
    axis = vec / (angle + 1e-7)
    ca, sa = torch.cos(angle), torch.sin(angle)
    C = 1 - ca
    x, y, z = axis[:, 0:1], axis[:, 1:2], axis[:, 2:3]
    xs, ys, zs = x * sa, y * sa, z * sa
    xC, yC, zC = x * C, y * C, z * C
    xyC, yzC, zxC = x * yC, y * zC, z * xC
    zero, one = torch.zeros_like(x), torch.ones_like(x)
    rows = [[x * xC + ca, xyC - zs, zxC + ys, zero],
            [xyC + zs, y * yC + ca, yzC - xs, zero],
            [zxC - ys, yzC + xs, z * zC + ca, zero],
            [zero, zero, zero, one]]
    return torch.stack([torch.cat(r, dim=1) for r in rows], dim=1)


def transformation_from_parameters(vec, invert):
    """Monodepth2's layers.transformation_from_parameters on [axis-angle | translation]."""
    R = rot_from_axisangle(vec[:, :3])
    t = vec[:, 3:]
    if invert:
        R = R.transpose(1, 2)
        t = -t
    T = torch.eye(4, dtype=vec.dtype).repeat(vec.shape[0], 1, 1)
    T = torch.cat([T[:, :, :3], torch.cat([t, torch.ones_like(t[:, :1])], dim=1).unsqueeze(2)], 2)
    return torch.matmul(R, T) if invert else torch.matmul(T, R)


for _invert in [False, True]:
    @case(f"pose_vec_to_mat-invert{int(_invert)}")
    def _pose(_invert=_invert):
        # Angles of 0.35 to 1.04 rad (away from 0, where the axis is undefined), translations O(1).
        vec = torch.cat([signed_away(3, 3, margin=0.1, hi=0.6), randn(3, 3)], dim=1)
        return make("pose_vec_to_mat", dict(vec=vec), ["vec"],
                    lambda vec: transformation_from_parameters(vec, _invert), dict(invert=_invert))


# ---- SSIM (Monodepth2's layers.SSIM) ----


def ssim_loss(x, y):
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    pad = torch.nn.ReflectionPad2d(1)
    pool = torch.nn.AvgPool2d(3, 1)
    x, y = pad(x), pad(y)
    mu_x, mu_y = pool(x), pool(y)
    sigma_x = pool(x ** 2) - mu_x ** 2
    sigma_y = pool(y ** 2) - mu_y ** 2
    sigma_xy = pool(x * y) - mu_x * mu_y
    n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    d = (mu_x ** 2 + mu_y ** 2 + C1) * (sigma_x + sigma_y + C2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


@case("ssim_loss-independent")
def _ssim():
    return make("ssim_loss", dict(x=uniform(2, 3, 6, 8), y=uniform(2, 3, 6, 8)), "xy", ssim_loss)


@case("ssim_loss-correlated")  # y close to x, as for a good reprojection: SSIM near 1
def _ssim_corr():
    x = uniform(2, 3, 6, 8)
    y = f32((0.8 * x + 0.2 * torch.rand(2, 3, 6, 8, dtype=torch.float64)).clamp(0, 1))
    return make("ssim_loss", dict(x=x, y=y), "xy", ssim_loss)


# ---- on the kinks: PyTorch's choice where the derivative is not defined ----
# The cases above keep away from the kinks. These put inputs exactly on them, so that the tests
# pin our subgradients to PyTorch's: clamp passes the gradient at its bounds, minimum/maximum split
# a tie in halves, min/max over a dim and max_pool2d give it to the first extremum (in scan order),
# relu and abs give 0 at 0, elu gives alpha at 0.


def on_grid(*shape):
    """Multiples of 0.5 in [-1.5, 1.5]: exact zeros, exact ties, exact clamp bounds."""
    return torch.randint(-3, 4, shape).to(torch.float64) / 2


for _name, _f in [("minimum", torch.minimum), ("maximum", torch.maximum)]:
    @case(f"{_name}-ties")
    def _minmax_ties(_f=_f, _name=_name):
        a, b = on_grid(*A_SHAPE), on_grid(*A_SHAPE)
        assert (a == b).any()
        return make(_name, dict(a=a, b=b), "ab", lambda a, b: _f(a, b))


@case("clamp-at_bounds")
def _clamp_bounds():
    a = on_grid(*A_SHAPE)
    assert (a == 0.5).any() and (a == -0.5).any()
    return make("clamp", dict(a=a), "a", lambda a: a.clamp(-0.5, 0.5), dict(lo=-0.5, hi=0.5))


for _name, _f in [("relu", F.relu), ("abs", torch.abs)]:
    @case(f"{_name}-at_zero")
    def _at_zero(_f=_f, _name=_name):
        a = on_grid(*A_SHAPE)
        assert (a == 0).any()
        return make(_name, dict(a=a), "a", lambda a: _f(a))


@case("elu-at_zero")
def _elu_zero():
    return make("elu", dict(a=on_grid(*A_SHAPE)), "a", lambda a: F.elu(a, 0.5), dict(alpha=0.5))


for _name in ["min", "max"]:
    @case(f"{_name}-dim1_ties")
    def _minmax_dim_ties(_name=_name):
        f = torch.min if _name == "min" else torch.max

        def fn(a):
            values, indices = f(a, dim=1)
            return dict(out=values, indices=indices.double())

        return make(_name, dict(a=on_grid(*R_SHAPE)), "a", fn, dict(dim=1, keepdim=False),
                    int_outputs=["indices"])


@case("max_pool2d-k3_s2_p1_ties")
def _maxpool_ties():
    return make("max_pool2d", dict(x=on_grid(*P_SHAPE)), "x", lambda x: F.max_pool2d(x, 3, 2, 1),
                dict(kernel=3, stride=2, padding=1))


@case("max_pool2d-k3_s2_p1_n1_ties")  # the vectorised interior path
def _maxpool_n1_ties():
    return make("max_pool2d", dict(x=on_grid(1, 3, 21, 38)), "x",
                lambda x: F.max_pool2d(x, 3, 2, 1), dict(kernel=3, stride=2, padding=1))


# ---- running a case and writing its file ----


def run_case(name, build):
    torch.manual_seed(zlib.crc32(name.encode()))
    c = build()
    inputs = OrderedDict((k, v.detach().to(torch.float64)) for k, v in c["inputs"].items())
    for k in c["grads"]:
        inputs[k].requires_grad_(True)
    outs = c["fn"](**inputs)
    if not isinstance(outs, dict):
        outs = dict(out=outs)
    tensors = OrderedDict()
    for k, v in inputs.items():
        tensors[k] = v.detach()
    for k, v in outs.items():
        tensors[k] = v.detach()
    out = outs["out"]
    if c["grads"]:
        gout = c["gout_rounding"](randn(*out.shape))
        tensors["gout"] = gout
        grads = torch.autograd.grad((out * gout).sum(), [inputs[k] for k in c["grads"]])
        for k, g in zip(c["grads"], grads):
            tensors["grad_" + k] = g
    meta = OrderedDict(
        op=c["op"],
        case=name,
        params=c["params"],
        inputs=list(c["inputs"]),
        grads=c["grads"],
        outputs=list(outs),
        int_outputs=c["int_outputs"],
        seed=zlib.crc32(name.encode()),
        generator="tests/reference/gen_fixtures.py",
        torch=torch.__version__,
    )
    return meta, tensors


def encode(meta, tensors):
    meta_bytes = json.dumps(meta, separators=(",", ":")).encode("utf-8")
    parts = [MAGIC, struct.pack("<I", VERSION), struct.pack("<I", len(meta_bytes)), meta_bytes,
             struct.pack("<I", len(tensors))]
    for name, t in tensors.items():
        nb = name.encode("utf-8")
        t32 = t.to(torch.float32).contiguous()
        parts += [struct.pack("<I", len(nb)), nb, struct.pack("<I", t32.dim())]
        parts += [struct.pack("<q", s) for s in t32.shape]
        parts.append(t32.numpy().astype("<f4").tobytes())
    return b"".join(parts)


def main():
    torch.set_num_threads(1)  # float64 results do not depend on it, but keep runs alike
    only = sys.argv[1:]
    os.makedirs(OUT_DIR, exist_ok=True)
    if not only:
        for f in os.listdir(OUT_DIR):
            if f.endswith(".bin"):
                os.remove(os.path.join(OUT_DIR, f))
    total = 0
    for name, build in CASES.items():
        if only and not any(name.startswith(o) for o in only):
            continue
        meta, tensors = run_case(name, build)
        data = encode(meta, tensors)
        with open(os.path.join(OUT_DIR, name + ".bin"), "wb") as f:
            f.write(data)
        total += len(data)
    print(f"gen_fixtures: wrote {len(CASES) if not only else 'some'} cases, {total} bytes to {OUT_DIR}")


if __name__ == "__main__":
    main()
