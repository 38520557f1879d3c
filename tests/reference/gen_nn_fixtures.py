#!/usr/bin/python3
"""Writes the PyTorch reference fixtures that tests/nn/test_nn_parity.cpp checks our networks
(nn/resnet.h, nn/decoders.h) and Adam (nn/optim.h) against, and the converted weight file that
checks tools/convert_torch_weights.py end to end.

Run from the repo root with Debian's PyTorch 1.13 and torchvision:
    /usr/bin/python3 tests/reference/gen_nn_fixtures.py
It rewrites tests/reference/fixtures/nn/ (format: tests/reference/FORMAT.md, version 1; what
each case holds: tests/reference/FORMAT_NN.md), then runs tests/reference/check_converter.py.

No weights are stored. Every parameter, input and output weight g_i is filled by the hash of
nn_reference.py, which the C++ test recomputes, so a full-size ResNet18 case costs only its
outputs and gradients. The networks run in float64 from those float32 values and the results are
rounded once to float32: the reference is exact to float32, and the C++ test measures our float32
arithmetic alone.

Stored per network case: the outputs in full, the gradient of L = sum_i sum(out_i * g_i) with
respect to the inputs in full, and for every parameter its gradient's sum, sum of squares and
dot product with a hashed probe in [-1, 1), plus either the whole gradient (at most 4096
elements) or 64 elements at hashed indices. BatchNorm running statistics (the eval case's
inputs, the train cases' updated values) are stored in full: they are small. ReLU and max-pool
decisions near their kink get an explicit allowance (see run_network and FORMAT_NN.md).
"""
import copy
import os
import subprocess
import sys
import tempfile
from collections import OrderedDict

import torch
import torch.nn as nn
import torchvision

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)

import nn_reference as R  # noqa: E402
from gen_fixtures import encode  # noqa: E402  (the .bin writer of FORMAT.md)

OUT_DIR = os.path.join(HERE, "fixtures", "nn")
CONVERTER = os.path.join(ROOT, "tools", "convert_torch_weights.py")
GENERATOR = "tests/reference/gen_nn_fixtures.py"
BATCH, H, W = 2, 64, 208
FULL_GRAD_MAX = 4096  # parameters up to this size store their whole gradient
SAMPLES = 64


def hashed(meta, tensors_meta_name, key, shape, offset, scale):
    """A hashed float64 tensor; its rule goes into meta["hashed"][name]."""
    meta["hashed"][tensors_meta_name] = OrderedDict(key=key, shape=list(shape), offset=offset,
                                                    scale=scale)
    return R.hash_values(key, tuple(shape), offset, scale)


def bn_modules(model):
    return [(n, m) for n, m in model.named_modules() if isinstance(m, nn.BatchNorm2d)]


KINK_WIDTHS = 8  # a decision counts as near its kink within 8 float32-error widths (see below)


def stats_of(g, probe):
    g = g.reshape(-1)
    return torch.stack([g.sum(), (g * g).sum(), (g * probe).sum()])


def forward_backward(model, inputs, forward, gouts, kinks):
    """Outputs and {name: dL/d name} for the inputs and every parameter."""
    xs = OrderedDict((n, x.detach().clone().requires_grad_(True)) for n, x in inputs.items())
    outs = forward(model, xs, kinks)
    loss = sum((o * g).sum() for o, g in zip(outs, gouts))
    params = list(model.named_parameters())
    grads = torch.autograd.grad(loss, list(xs.values()) + [p for _, p in params])
    names = list(xs) + [n for n, _ in params]
    return outs, OrderedDict(zip(names, grads))


def near_kinks(ref, f32):
    """The ReLU inputs and max-pool windows of the float64 pass `ref` that sit within
    KINK_WIDTHS float32-error widths of their kink. The width of a site is the rms difference
    between torch's own float32 pass and the float64 pass at that site: float32 arithmetic in
    another order (ours) lands at about that distance, so a decision closer to its kink than a
    few widths may come out the other way in float32 while one further away will not."""
    found = []
    for site, r in ref.sites.items():
        x32 = f32.sites[site]["x"].double()
        width = float((x32 - r["x"]).pow(2).mean().sqrt())
        tau = KINK_WIDTHS * width
        if r["kind"] == "relu":
            near = (r["x"].abs() < tau).view(-1).nonzero().view(-1)
            vals = r["x"].reshape(-1)[near]
            shape = r["x"].shape
        else:  # a near-tie of the two largest, in a window whose maximum is positive
            tau *= 2 ** 0.5
            near = ((r["gap"] < tau) & (r["top"] > 0)).view(-1).nonzero().view(-1)
            vals = r["gap"].reshape(-1)[near]
            shape = r["out_shape"]
        for j, v in zip(near.tolist(), vals.tolist()):
            idx, rest = [], j
            for d in reversed(shape):
                idx.insert(0, rest % d)
                rest //= d
            found.append(OrderedDict(site=site, kind=r["kind"], flat=j, index=idx, value=v,
                                     width=width))
    return found


def run_network(case, model, inputs, forward, training, meta, tensors):
    """Forward, L = sum_i sum(out_i * g_i), gradients w.r.t. inputs and every parameter, and the
    kink allowances.

    A ReLU input or max-pool gap within float32 error of its kink can be decided the other way
    by any float32 implementation, and then that one element's gradient takes the other path:
    a local change that the layers below spread. So for every decision near its kink (see
    near_kinks) the reference is run again with that decision flipped, and the change c_j of
    every stored gradient quantity is summed as an allowance u = sum_j |c_j| ("kink:" tensors):
    whatever subset of these decisions a float32 run flips changes the gradient by at most u
    (to first order). Everywhere else the allowance is 0 and the tolerance stays tight."""
    model.train(training)
    flip_model = copy.deepcopy(model)  # kink passes: untouched by the reference pass
    f32_model = copy.deepcopy(model).float()

    ref = R.Kinks(record=True)
    with torch.no_grad():
        shapes = [tuple(o.shape) for o in forward(copy.deepcopy(model), inputs, R.Kinks())]
    gouts = [hashed(meta, f"gout{i}", f"{case}:gout{i}", s, 0.0, 2.0)
             for i, s in enumerate(shapes)]
    outs, grads = forward_backward(model, inputs, forward, gouts, ref)
    for i, o in enumerate(outs):
        tensors[f"out{i}"] = o.detach()
    params = [n for n, _ in model.named_parameters()]
    probes = {n: R.hash_values("probe:" + meta["hashed"][n]["key"], (grads[n].numel(),), 0.0,
                               2.0) for n in params}
    samples = {n: R.hash_indices("sample:" + meta["hashed"][n]["key"], SAMPLES, grads[n].numel())
               for n in params if grads[n].numel() > FULL_GRAD_MAX}
    for n in inputs:
        tensors["grad_" + n] = grads[n]
    for n in params:
        g = grads[n]
        tensors["grad_stats:" + n] = stats_of(g, probes[n])
        if n in samples:
            tensors["grad_idx:" + n] = samples[n].to(torch.float64)  # exact: numel < 2^24
            tensors["grad_sample:" + n] = g.reshape(-1)[samples[n]]
        else:
            tensors["grad:" + n] = g

    k32 = R.Kinks(record=True)
    with torch.no_grad():
        forward(f32_model, OrderedDict((n, x.float()) for n, x in inputs.items()), k32)
    near = near_kinks(ref, k32) if ref.sites else []
    if near:
        allow = OrderedDict((n, torch.zeros_like(g)) for n, g in grads.items())
        allow_stats = OrderedDict((n, torch.zeros(3, dtype=torch.float64)) for n in params)
        for k in near:
            _, flipped = forward_backward(flip_model, inputs, forward, gouts,
                                          R.Kinks(flips={k["site"]: [k["flat"]]}))
            for n in grads:
                allow[n] += (flipped[n] - grads[n]).abs()
            for n in params:
                allow_stats[n] += (stats_of(flipped[n], probes[n]) -
                                   stats_of(grads[n], probes[n])).abs()
        for n in inputs:
            tensors["kink:grad_" + n] = allow[n]
        for n in params:
            tensors["kink:grad_stats:" + n] = allow_stats[n]
            if n in samples:
                tensors["kink:grad_sample:" + n] = allow[n].reshape(-1)[samples[n]]
            else:
                tensors["kink:grad:" + n] = allow[n]
    meta["near_kinks"] = near
    meta["kink_widths"] = KINK_WIDTHS
    meta["outputs"] = [f"out{i}" for i in range(len(outs))]
    meta["params"] = params
    return outs


def new_meta(case, model_kind, **extra):
    meta = OrderedDict(case=case, model=model_kind, **extra)
    meta["hashed"] = OrderedDict()
    return meta


def hash_params(meta, model, case):
    for n, rule in R.hash_init_(model, case + ":").items():
        meta["hashed"][n] = rule


# ---- the cases ----


def resnet_case(case, num_frames, training, width=64, size=(H, W)):
    """ResNet18 of stem width `width` on a batch of BATCH images of `size`. The meta holds
    "width" only for a width other than 64 (the C++ test's default), so that the width-64
    fixtures stay as they were."""
    h, w = size
    model = R.Encoder(num_frames, width).double()
    extra = OrderedDict() if width == 64 else OrderedDict(width=width)
    meta = new_meta(case, "resnet18", num_frames=num_frames, training=training, momentum=0.1,
                    eps=1e-5, **extra)
    hash_params(meta, model, case)
    tensors = OrderedDict()
    bns = bn_modules(model)
    if not training:
        # Non-trivial running statistics: the batch statistics of another hashed input (one
        # cumulative-average step makes them exactly that), then perturbed per channel, so that
        # eval-mode activations stay O(1) yet differ from any batch's statistics.
        calib = R.hash_values(case + ":calibration", (BATCH, 3 * num_frames, h, w), 0.5, 1.0)
        for _, m in bns:
            m.momentum = None
        model.train()
        with torch.no_grad():
            model(calib)
        with torch.no_grad():
            for n, m in bns:
                c = m.num_features
                h1 = R.hash_values(f"{case}:{n}.mean_shift", (c,), 0.0, 2.0)
                h2 = R.hash_values(f"{case}:{n}.var_scale", (c,), 1.0, 1.0)  # [0.5, 1.5)
                m.running_mean.copy_((m.running_mean + 0.1 * m.running_var.sqrt() * h1)
                                     .float().double())
                m.running_var.copy_((m.running_var * h2).float().double())
                m.momentum = 0.1
                tensors[f"running_mean:{n}"] = m.running_mean.clone()
                tensors[f"running_var:{n}"] = m.running_var.clone()
    meta["batch_norms"] = [n for n, _ in bns]
    meta["inputs"] = ["x"]
    x = hashed(meta, "x", case + ":x", (BATCH, 3 * num_frames, h, w), 0.5, 1.0)  # [0, 1)
    with torch.no_grad():  # the spelled-out forward (with its kink sites) is torchvision's own
        spelled, own = copy.deepcopy(model).eval(), copy.deepcopy(model).eval()
        for a, b in zip(spelled(x), own.torchvision_forward(x)):
            assert torch.equal(a, b), "Encoder.forward differs from torchvision's forward"
    run_network(case, model, OrderedDict(x=x), lambda m, i, k: m(i["x"], k), training, meta,
                tensors)
    if training:
        for n, m in bns:
            tensors[f"running_mean_out:{n}"] = m.running_mean.clone()
            tensors[f"running_var_out:{n}"] = m.running_var.clone()
    return meta, tensors


# The decoders' inputs: the encoder maps of a 64 x 192 image (the decoder needs H and W multiples
# of 32; the encoder cases use 208 = 6.5 x 32 to test odd sizes, 13 -> 7 at layer4).
DEC_W = 192
ENC_SHAPES = [(BATCH, c, H // s, DEC_W // s)
              for c, s in zip((64, 64, 128, 256, 512), (2, 4, 8, 16, 32))]


def enc_shapes(channels, batch, h, w):
    """The five encoder maps of a batch x 3 x h x w image (h, w multiples of 32, and at least 64:
    the decoder's reflection padding needs maps of at least 2 x 2)."""
    return [(batch, c, h // s, w // s) for c, s in zip(channels, (2, 4, 8, 16, 32))]


def depth_decoder_case(case, width=16, enc=None, size=None):
    """Monodepth2's decoder (`width` 16) over the maps of ENC_SHAPES, or for a narrower network
    over encoder channels `enc` of images of `size` (batch, h, w); then the meta holds "width" and
    "encoder_channels" (without them the C++ test builds the default DepthDecoder)."""
    if enc is None:
        model, shapes, extra = R.DepthDecoder().double(), ENC_SHAPES, OrderedDict()
    else:
        model = R.DepthDecoder(enc, width).double()
        shapes = enc_shapes(enc, *size)
        extra = OrderedDict(width=width, encoder_channels=list(enc))
    meta = new_meta(case, "depth_decoder", **extra)
    hash_params(meta, model, case)
    tensors = OrderedDict()
    # Encoder maps are ReLU outputs: non-negative, O(1).
    feats = OrderedDict((f"f{i}", hashed(meta, f"f{i}", f"{case}:f{i}", s, 0.5, 1.0))
                        for i, s in enumerate(shapes))
    meta["inputs"] = list(feats)
    run_network(case, model, feats, lambda m, i, k: m(list(i.values()), k), True, meta, tensors)
    return meta, tensors


def pose_decoder_case(case, hidden=256, shape=None):
    """Monodepth2's pose decoder (`hidden` 256) on [2, 512, 2, 7], or with `hidden` channels on
    an input of `shape`; then the meta holds "hidden" and "encoder_channels" (shape[1])."""
    if shape is None:
        model, shape, extra = R.PoseDecoder().double(), ENC_SHAPES[4], OrderedDict()
    else:
        model = R.PoseDecoder(shape[1], hidden=hidden).double()
        extra = OrderedDict(hidden=hidden, encoder_channels=shape[1])
    meta = new_meta(case, "pose_decoder", **extra)
    hash_params(meta, model, case)
    tensors = OrderedDict()
    x = hashed(meta, "x", case + ":x", shape, 0.5, 1.0)
    meta["inputs"] = ["x"]
    run_network(case, model, OrderedDict(x=x), lambda m, i, k: [m(i["x"], k)], True, meta, tensors)
    return meta, tensors


def resnet18_channels(width):
    """nn::resnet18_channels(width): w, w, 2w, 4w, 8w."""
    return (width, width, 2 * width, 4 * width, 8 * width)


def adam_case(case, weight_decay, steps=3):
    """torch.optim.Adam on three small tensors for `steps` steps, each with its own gradient.
    Gradients include exact zeros and values near eps (1e-8), where eps decides the update."""
    torch.manual_seed(20240611)
    shapes = OrderedDict(p0=(3, 4), p1=(5,), p2=(2, 3, 3))
    tensors = OrderedDict()
    params = OrderedDict()
    for n, s in shapes.items():
        params[n] = torch.randn(s, dtype=torch.float64).float().double().requires_grad_(True)
        tensors[n] = params[n].detach().clone()
    lr, betas, eps = 1e-3, (0.9, 0.999), 1e-8
    opt = torch.optim.Adam(list(params.values()), lr=lr, betas=betas, eps=eps,
                           weight_decay=weight_decay)
    for k in range(1, steps + 1):
        for n, p in params.items():
            g = torch.randn(p.shape, dtype=torch.float64)
            flat = g.view(-1)
            flat[0] = 0.0
            flat[1] = 3e-9 * (1 if k % 2 else -1)
            flat[2] = 2e-8
            g = g.float().double()
            tensors[f"grad{k}:{n}"] = g
            p.grad = g.clone()
        opt.step()
        for n, p in params.items():
            tensors[f"param{k}:{n}"] = p.detach().clone()
    for n, p in params.items():
        st = opt.state[p]
        tensors[f"exp_avg:{n}"] = st["exp_avg"].clone()
        tensors[f"exp_avg_sq:{n}"] = st["exp_avg_sq"].clone()
    meta = OrderedDict(case=case, model="adam", params=list(shapes), steps=steps, lr=lr,
                       beta1=betas[0], beta2=betas[1], eps=eps, weight_decay=weight_decay)
    return meta, tensors


def hash_check_case(case):
    """A few hashed tensors stored in full, so that the C++ hash is checked bit for bit on its
    own before any network depends on it."""
    meta = new_meta(case, "hash")
    tensors = OrderedDict()
    for name, shape, offset, scale in [("a", (1000,), 0.5, 1.0), ("b", (7, 3), 1.0, R.f32(0.2)),
                                       ("c", (64, 3, 7, 7), 0.0, R.f32(2 * (6 / 147) ** 0.5)),
                                       ("d", (), -3.0, 0.25)]:
        tensors[name] = hashed(meta, name, f"{case}:{name}", shape, offset, scale)
    idx = R.hash_indices("sample:hash-check", SAMPLES, 2359296)
    tensors["idx"] = idx.to(torch.float64)
    meta["idx"] = OrderedDict(key="sample:hash-check", count=SAMPLES, numel=2359296)
    return meta, tensors


CASES = OrderedDict([
    ("hash-check", lambda: hash_check_case("hash-check")),
    ("resnet18-train", lambda: resnet_case("resnet18-train", 1, True)),
    ("resnet18-eval", lambda: resnet_case("resnet18-eval", 1, False)),
    ("resnet18_2frames-train", lambda: resnet_case("resnet18_2frames-train", 2, True)),
    ("depth_decoder-train", lambda: depth_decoder_case("depth_decoder-train")),
    ("pose_decoder-train", lambda: pose_decoder_case("pose_decoder-train")),
    # The narrower networks (config encoder_width / decoder_width / pose_width), on smaller
    # images to keep the fixtures small: 36 x 40 for the encoders (rows 18, 9, 5, 3, 2, columns
    # 20, 10, 5, 3, 2: odd sizes at every stride; 32 rows, 1 at layer4, would leave train-mode
    # BatchNorm 4 values per channel there, and torch's own float32 pass then misses these
    # tolerances by up to 1.2x: 36 x 40 brings it to 0.17x),
    # the maps of one 64 x 64 image for the depth decoder (its smallest size: 2 x 2 at the
    # deepest map; the decoder has no batch-wise operation, and depth_decoder-train covers
    # batch 2 and H != W).
    ("resnet18_w32-train", lambda: resnet_case("resnet18_w32-train", 1, True, 32, (36, 40))),
    ("resnet18_w16_2frames-train",
     lambda: resnet_case("resnet18_w16_2frames-train", 2, True, 16, (36, 40))),
    ("depth_decoder_w8-train",
     lambda: depth_decoder_case("depth_decoder_w8-train", 8, resnet18_channels(32), (1, 64, 64))),
    ("pose_decoder_h64-train",
     lambda: pose_decoder_case("pose_decoder_h64-train", 64,
                               (BATCH, resnet18_channels(16)[4], 2, 5))),
    ("adam-wd0", lambda: adam_case("adam-wd0", 0.0)),
    ("adam-wd0.01", lambda: adam_case("adam-wd0.01", 1e-2)),
])


# ---- the converter's committed end-to-end case ----


def convert_case(tmp):
    """A small torchvision-like state dict (one torchvision BasicBlock 4 -> 8 with stride 2 and
    a downsample, plus a classifier fc.* to be dropped, an int64 num_batches_tracked and a float64
    tensor) run through the converter; the C++ test loads the result into nn::BasicBlock by
    name and checks every value against the hash."""
    from torchvision.models.resnet import BasicBlock, conv1x1

    block = BasicBlock(4, 8, stride=2,
                       downsample=nn.Sequential(conv1x1(4, 8, 2), nn.BatchNorm2d(8)))
    meta = new_meta("convert-basicblock", "convert")
    meta["hashed"].update(R.hash_init_(block, "convert:"))
    sd = OrderedDict()
    for n, t in block.state_dict().items():
        if n.endswith("running_mean"):
            t = hashed(meta, n, "convert:" + n, tuple(t.shape), 0.0, R.f32(0.2)).float()
        elif n.endswith("running_var"):
            t = hashed(meta, n, "convert:" + n, tuple(t.shape), 1.0, 0.5).float()
        elif n.endswith("num_batches_tracked"):
            t = torch.tensor(7, dtype=torch.int64)
        sd[n] = t
    sd["conv2.weight"] = sd["conv2.weight"].double()  # the converter must make it F32
    sd["fc.weight"] = torch.zeros(10, 8)
    sd["fc.bias"] = torch.zeros(10)
    src = os.path.join(tmp, "basicblock.pth")
    torch.save(sd, src)
    dst = os.path.join(OUT_DIR, "converted_basicblock.safetensors")
    subprocess.run([sys.executable, CONVERTER, "--kind", "plain", "--quiet", src, dst],
                   check=True)
    # The rules of every hashed value, for the C++ test (no tensors: they are in the file).
    meta["safetensors"] = os.path.basename(dst)
    meta["num_batches_tracked"] = 7
    meta["dropped"] = ["fc.weight", "fc.bias"]
    meta["names"] = [n for n in sd if not n.startswith("fc.")]
    meta["generator"] = GENERATOR
    data = encode(meta, OrderedDict())
    with open(os.path.join(OUT_DIR, "convert-basicblock.bin"), "wb") as f:
        f.write(data)
    return os.path.getsize(dst) + len(data)


def main():
    torch.set_num_threads(2)
    only = sys.argv[1:]
    os.makedirs(OUT_DIR, exist_ok=True)
    if not only:
        for f in os.listdir(OUT_DIR):
            if f.endswith(".bin") or f.endswith(".safetensors"):
                os.remove(os.path.join(OUT_DIR, f))
    total = 0
    for name, build in CASES.items():
        if only and not any(name.startswith(o) for o in only):
            continue
        meta, tensors = build()
        meta["generator"] = GENERATOR
        meta["torch"] = torch.__version__
        meta["torchvision"] = torchvision.__version__
        data = encode(meta, tensors)
        with open(os.path.join(OUT_DIR, name + ".bin"), "wb") as f:
            f.write(data)
        total += len(data)
        kinks = meta.get("near_kinks")
        print(f"{name}: {len(data)} bytes" +
              (f", {len(kinks)} decisions near their kink" if kinks is not None else ""))
        for k in kinks or []:
            print(f"    {k['site']} {k['index']}: {k['value']:.3g} (float32 width {k['width']:.2g})")
    if not only or any("convert".startswith(o) for o in only):
        with tempfile.TemporaryDirectory() as tmp:
            size = convert_case(tmp)
        total += size
        print(f"converted_basicblock.safetensors + convert-basicblock.bin: {size} bytes")
        subprocess.run([sys.executable, os.path.join(HERE, "check_converter.py")], check=True)
    print(f"gen_nn_fixtures: {total} bytes in {OUT_DIR}")


if __name__ == "__main__":
    main()
