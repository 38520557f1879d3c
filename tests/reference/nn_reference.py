"""The PyTorch side of the network parity checks: the hash that fills weights reproducibly in both
languages, and reference networks whose state-dict keys are the names of our C++ modules.

The reference networks are written here from the papers' descriptions (Monodepth2, Godard et al.
2019), in plain PyTorch, so that the parity fixtures need nothing but torch and torchvision:
  - Encoder: torchvision's resnet18 (1 or 2 stacked frames; or the same layout at a narrower stem
    width w: stages w, w, 2w, 4w, 8w), without the classifier, returning
    the five maps relu(bn1(conv1(x))), layer1(maxpool(.)), layer2, layer3, layer4 of the
    normalised input (x - 0.45) / 0.225;
  - DepthDecoder: Monodepth2's decoder, modules decoder.0 .. decoder.13 in its insertion order
    (upconv (4,0), (4,1), ..., (0,1), then dispconv 0..3);
  - PoseDecoder: Monodepth2's pose decoder for one feature map and one frame, modules net.0..3.

The hash (tests/nn/test_nn_parity.cpp has the same few lines in C++):
    fnv1a32(key)  = FNV-1a over the UTF-8 bytes of key (offset 2166136261, prime 16777619)
    mix32(x)      = x ^= x >> 16; x *= 0x7feb352d; x ^= x >> 15; x *= 0x846ca68b; x ^= x >> 16
                    (Wellons' "lowbias32"; all arithmetic mod 2^32)
    u_i           = mix32(fnv1a32(key) + i * 0x9E3779B9)          for element i (row-major)
    v_i           = (u_i >> 8) * 2^-24                            in [0, 1), exact in float32
    value_i       = float32(offset + scale * (v_i - 0.5))         evaluated in float64
`scale` is always a float32 number, so scale * (v_i - 0.5) (24 x 24 significant bits) is exact in
float64 and the result does not depend on whether a compiler fuses the multiply-add.
"""
from collections import OrderedDict

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision

GOLDEN = 0x9E3779B9
MASK32 = 0xFFFFFFFF


def fnv1a32(key):
    h = 2166136261
    for b in key.encode("utf-8"):
        h ^= b
        h = (h * 16777619) & MASK32
    return h


def mix32(x):
    """lowbias32 on a numpy uint64 array holding 32-bit values."""
    x = x ^ (x >> np.uint64(16))
    x = (x * np.uint64(0x7FEB352D)) & np.uint64(MASK32)
    x = x ^ (x >> np.uint64(15))
    x = (x * np.uint64(0x846CA68B)) & np.uint64(MASK32)
    x = x ^ (x >> np.uint64(16))
    return x


def hash_u32(key, n):
    i = np.arange(n, dtype=np.uint64)
    return mix32((np.uint64(fnv1a32(key)) + i * np.uint64(GOLDEN)) & np.uint64(MASK32))


def f32(x):
    """The nearest float32, as a Python float."""
    return float(np.float32(x))


def hash_values(key, shape, offset, scale):
    """float64 tensor of `shape` holding the float32 values offset + scale * (v - 0.5)."""
    assert f32(scale) == scale, f"scale {scale} of {key} must be a float32 number"
    n = int(np.prod(shape)) if len(shape) else 1
    v = (hash_u32(key, n) >> np.uint64(8)).astype(np.float64) * 2.0 ** -24
    vals = (offset + scale * (v - 0.5)).astype(np.float32).astype(np.float64)
    return torch.from_numpy(vals.reshape(shape))


def hash_indices(key, count, numel):
    """`count` element indices of a tensor of `numel` elements, drawn by the hash (may repeat)."""
    return torch.from_numpy((hash_u32(key, count) % np.uint64(numel)).astype(np.int64))


def init_rule(name, shape):
    """(offset, scale) of the hashed initial value of a parameter of our networks.

    Convolution weights: uniform with the variance 2 / fan_in of He et al. (half-width
    sqrt(6 / fan_in)), so activations stay O(1) through the ELU decoder and the eval-mode ResNet;
    biases in [-0.1, 0.1); BatchNorm gamma in [0.75, 1.25), beta in [-0.1, 0.1)."""
    if name.endswith("weight") and len(shape) == 4:
        fan_in = shape[1] * shape[2] * shape[3]
        return 0.0, f32(2.0 * (6.0 / fan_in) ** 0.5)
    if name.endswith("weight") and len(shape) == 2:  # a classifier (fc), for the converter's checks
        return 0.0, f32(2.0 * (6.0 / shape[1]) ** 0.5)
    if name.endswith("bias"):
        return 0.0, f32(0.2)
    if name.endswith("weight") and len(shape) == 1:  # BatchNorm gamma
        return 1.0, f32(0.5)
    raise ValueError(f"no init rule for {name} {list(shape)}")


def hash_init_(module, prefix):
    """Fills every parameter of `module` with the hash (key = prefix + name); returns the rules
    {name: {"key", "offset", "scale"}} for the fixture's meta."""
    rules = OrderedDict()
    with torch.no_grad():
        for name, p in module.named_parameters():
            offset, scale = init_rule(name, tuple(p.shape))
            key = prefix + name
            p.copy_(hash_values(key, tuple(p.shape), offset, scale).to(p.dtype))
            rules[name] = OrderedDict(key=key, shape=list(p.shape), offset=offset, scale=scale)
    return rules


# ---- kinks: ReLU decisions and max-pool choices ----


class Kinks:
    """The non-smooth decisions of a forward pass, made explicit so that they can be recorded and,
    one at a time, flipped.

    relu(site, x) is x * (x > 0) and max_pool(site, x) a gather at the argmax of each window:
    the same values and gradients as F.relu and F.max_pool2d. When recording, each site keeps
    its input (and for max-pool the best and second-best element of every window). `flips` maps
    a site to flat element indices (ReLU: the input element; max-pool: the output element, whose
    gradient then goes to the window's second-best input) whose decision is inverted."""

    def __init__(self, record=False, flips=None):
        self.record = record
        self.flips = flips or {}
        self.sites = OrderedDict()  # name -> dict(kind, x, ...)

    def relu(self, site, x):
        m = (x > 0).to(x.dtype)
        if self.record:
            self.sites[site] = dict(kind="relu", x=x.detach())
        if site in self.flips:
            m = m.clone()
            flat = m.view(-1)
            idx = torch.tensor(self.flips[site], dtype=torch.long)
            flat[idx] = 1 - flat[idx]
        return x * m

    def max_pool(self, site, x, k=3, s=2, p=1):
        n, c, h, w = x.shape
        ho, wo = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
        cols = F.unfold(F.pad(x.detach(), (p, p, p, p), value=float("-inf")), k, stride=s)
        top = cols.view(n, c, k * k, ho * wo).topk(2, dim=2)
        oy = torch.arange(ho).repeat_interleave(wo) * s - p  # top-left corner of each window
        ox = torch.arange(wo).repeat(ho) * s - p

        def flat_index(pos):  # position 0..k*k-1 in the window -> flat index in the H x W plane
            return (oy + pos // k) * w + (ox + pos % k)

        best, second = flat_index(top.indices[:, :, 0]), flat_index(top.indices[:, :, 1])
        if self.record:
            self.sites[site] = dict(kind="max_pool", x=x.detach(), top=top.values[:, :, 0],
                                    gap=top.values[:, :, 0] - top.values[:, :, 1],
                                    out_shape=(n, c, ho, wo))
        idx = best
        if site in self.flips:
            idx = best.clone().view(-1)
            f = torch.tensor(self.flips[site], dtype=torch.long)
            idx[f] = second.reshape(-1)[f]
            idx = idx.view(n, c, ho * wo)
        return x.reshape(n, c, h * w).gather(2, idx).view(n, c, ho, wo)


PLAIN = Kinks()


# ---- reference networks ----


class Encoder(nn.Module):
    """torchvision resnet18 returning the five feature maps, without the classifier. Its modules
    are torchvision's own, attached under torchvision's names (conv1, bn1, layer1..4), so the
    state-dict keys are torchvision's minus fc.*. forward() spells out torchvision's
    BasicBlock.forward so that every ReLU and the max-pool go through `kinks` (sites "relu",
    "maxpool", "layerL.B.relu1" after bn1 and "layerL.B.relu2" after the residual add);
    torchvision_forward() is torchvision's own code, to check that the two agree.

    `width` is the stem width w (nn::resnet18_channels): stages w, w, 2w, 4w, 8w. w = 64 is
    torchvision's resnet18 itself; another w builds the same layout from torchvision's own
    BasicBlock, conv1x1 and the stem of torchvision's ResNet (7x7 stride-2 conv without bias, BN,
    ReLU, 3x3 stride-2 max-pool), registered in the same order under the same names."""

    def __init__(self, num_frames=1, width=64):
        super().__init__()
        if width == 64:
            r = torchvision.models.resnet18()
            if num_frames != 1:
                r.conv1 = nn.Conv2d(3 * num_frames, 64, kernel_size=7, stride=2, padding=3,
                                    bias=False)
            self.conv1, self.bn1, self.relu, self.maxpool = r.conv1, r.bn1, r.relu, r.maxpool
            self.layer1, self.layer2, self.layer3 = r.layer1, r.layer2, r.layer3
            self.layer4 = r.layer4
            return
        from torchvision.models.resnet import BasicBlock, conv1x1

        self.conv1 = nn.Conv2d(3 * num_frames, width, kernel_size=7, stride=2, padding=3,
                               bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        inplanes = width
        for li, (planes, stride) in enumerate(
                [(width, 1), (2 * width, 2), (4 * width, 2), (8 * width, 2)], 1):
            downsample = None
            if stride != 1 or inplanes != planes:  # torchvision's ResNet._make_layer
                downsample = nn.Sequential(conv1x1(inplanes, planes, stride),
                                           nn.BatchNorm2d(planes))
            setattr(self, f"layer{li}",
                    nn.Sequential(BasicBlock(inplanes, planes, stride, downsample),
                                  BasicBlock(planes, planes)))
            inplanes = planes

    def forward(self, x, kinks=None):
        kinks = kinks or PLAIN
        x = (x - 0.45) / 0.225  # Monodepth2's normalisation
        f0 = kinks.relu("relu", self.bn1(self.conv1(x)))
        feats = [f0]
        x = kinks.max_pool("maxpool", f0)
        for li, layer in enumerate((self.layer1, self.layer2, self.layer3, self.layer4), 1):
            for bi, b in enumerate(layer):
                site = f"layer{li}.{bi}"
                out = kinks.relu(site + ".relu1", b.bn1(b.conv1(x)))
                out = b.bn2(b.conv2(out))
                identity = b.downsample(x) if b.downsample is not None else x
                x = kinks.relu(site + ".relu2", out + identity)
            feats.append(x)
        return feats

    def torchvision_forward(self, x):
        x = (x - 0.45) / 0.225
        f0 = self.relu(self.bn1(self.conv1(x)))
        f1 = self.layer1(self.maxpool(f0))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        return [f0, f1, f2, f3, self.layer4(f3)]


class Conv3x3(nn.Module):
    """Reflection pad 1 and a 3x3 convolution with bias: same H, W."""

    def __init__(self, cin, cout):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x):
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = Conv3x3(cin, cout)

    def forward(self, x):
        return F.elu(self.conv(x))


class DepthDecoder(nn.Module):
    """Channels width * (1, 2, 4, 8, 16): Monodepth2's (16, 32, 64, 128, 256) at width 16."""

    def __init__(self, enc=(64, 64, 128, 256, 512), width=16):
        super().__init__()
        self.CH = tuple(width << i for i in range(5))
        mods, self.up0, self.up1 = [], {}, {}
        for i in range(4, -1, -1):
            cin = enc[4] if i == 4 else self.CH[i + 1]
            self.up0[i] = len(mods)
            mods.append(ConvBlock(cin, self.CH[i]))
            self.up1[i] = len(mods)
            mods.append(ConvBlock(self.CH[i] + (enc[i - 1] if i > 0 else 0), self.CH[i]))
        self.disp = {}
        for s in range(4):
            self.disp[s] = len(mods)
            mods.append(Conv3x3(self.CH[s], 1))
        self.decoder = nn.ModuleList(mods)

    def forward(self, features, kinks=None):  # ELU and sigmoid: no kinks
        d = self.decoder
        out = [None] * 4
        x = features[4]
        for i in range(4, -1, -1):
            x = F.interpolate(d[self.up0[i]](x), scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, features[i - 1]], 1)
            x = d[self.up1[i]](x)
            if i < 4:
                out[i] = torch.sigmoid(d[self.disp[i]](x))
        return out


class PoseDecoder(nn.Module):
    """Monodepth2's pose decoder with `hidden` channels (256 there)."""

    def __init__(self, enc=512, outputs=6, hidden=256):
        super().__init__()
        self.net = nn.ModuleList([nn.Conv2d(enc, hidden, 1), nn.Conv2d(hidden, hidden, 3, 1, 1),
                                  nn.Conv2d(hidden, hidden, 3, 1, 1),
                                  nn.Conv2d(hidden, outputs, 1)])

    def forward(self, x, kinks=None):
        kinks = kinks or PLAIN
        for i in range(3):
            x = kinks.relu(f"net.{i}", self.net[i](x))
        x = self.net[3](x)
        return 0.01 * x.mean(3).mean(2)
