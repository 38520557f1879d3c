#!/usr/bin/python3
"""Converts PyTorch weights into safetensors files with the parameter names of our C++ modules.

Needs PyTorch (Debian: apt-get install python3-torch; run with /usr/bin/python3). The engine itself
never needs Python: this is a one-off step to bring published weights in.

What it reads:
  - a torchvision ResNet18 state dict (.pth), e.g. ImageNet's resnet18-f37072fd.pth: the
    classifier (fc.*) is dropped, num_batches_tracked (int64) becomes F32, every tensor F32.
    Load it into the encoder with ResNet18Encoder::load_pretrained (which also widens conv1 for the
    two-frame pose encoder).
  - a Monodepth2 / ManyDepth / DynamicDepth checkpoint folder (models/weights_N/), file by file:
      encoder.pth, mono_encoder.pth, pose_encoder.pth
          Monodepth2's ResnetEncoder: "encoder.conv1.weight", ... -> "conv1.weight", ...;
          encoder.fc.* dropped. ManyDepth's multi-frame ResnetEncoderMatching: layer0.0 -> conv1,
          layer0.1 -> bn1, layer1.1.N -> layer1.N, layer2..4, prematching_conv.0 and reduce_conv.0
          kept; its backprojector / projector (pixel grids derived from the image size, not
          weights) dropped. The non-tensor entries height, width, use_stereo, min_depth_bin,
          max_depth_bin are printed and kept in the file's __metadata__ (as strings).
      depth.pth, mono_depth.pth
          Monodepth2's DepthDecoder: decoder.N.conv.conv.weight ... kept as they are.
      pose.pth
          Monodepth2's PoseDecoder: net.0 .. net.3 (a state dict with "convs.squeeze",
          "convs.pose_0" / "convs.pose.0" ... style keys is mapped to net.N). The authors predict
          for 2 frames (net.3 has 12 outputs) and use only the first: it is cut to 6.
    Other files (adam.pth, ...) are skipped with a note.
Every tensor is checked against the shapes our modules have; an unknown or missing key, a bad
shape or a non-float tensor stops the conversion with an error naming the file and the key.

The output is safetensors (8-byte little-endian header length, JSON header padded with spaces to a
multiple of 8, then the raw little-endian F32 data), written here without the safetensors package.

Examples:
  convert_torch_weights.py resnet18-f37072fd.pth weights/resnet18_imagenet.safetensors
  convert_torch_weights.py ~/manydepth/models/weights_19 weights/dynamicdepth_kitti/
  convert_torch_weights.py --kind plain part.pth part.safetensors   # no architecture check
"""
import argparse
import json
import os
import re
import struct
import sys
from collections import OrderedDict

# The file names of a Monodepth2-family checkpoint folder and what each holds.
FOLDER_FILES = OrderedDict([
    ("encoder.pth", "encoder"),
    ("depth.pth", "depth"),
    ("pose_encoder.pth", "pose_encoder"),
    ("pose.pth", "pose"),
    ("mono_encoder.pth", "encoder"),
    ("mono_depth.pth", "depth"),
])
# Non-tensor entries the authors' trainers add to encoder.pth.
ENCODER_METADATA = ("height", "width", "use_stereo", "min_depth_bin", "max_depth_bin")
KINDS = ("auto", "resnet18", "encoder", "pose_encoder", "depth", "pose", "plain")


class ConvertError(Exception):
    pass


# ---- the names and shapes of our modules (nn/resnet.h, nn/decoders.h) ----


def resnet18_shapes(in_channels):
    """torchvision ResNet18 without fc: name -> shape."""
    shapes = OrderedDict()

    def bn(prefix, c):
        for n in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"{prefix}.{n}"] = (c,)
        shapes[f"{prefix}.num_batches_tracked"] = ()

    shapes["conv1.weight"] = (64, in_channels, 7, 7)
    bn("bn1", 64)
    cin = 64
    for layer, cout in zip((1, 2, 3, 4), (64, 128, 256, 512)):
        for block in (0, 1):
            p = f"layer{layer}.{block}"
            c_in = cin if block == 0 else cout
            shapes[f"{p}.conv1.weight"] = (cout, c_in, 3, 3)
            bn(f"{p}.bn1", cout)
            shapes[f"{p}.conv2.weight"] = (cout, cout, 3, 3)
            bn(f"{p}.bn2", cout)
            if block == 0 and layer > 1:
                shapes[f"{p}.downsample.0.weight"] = (cout, c_in, 1, 1)
                bn(f"{p}.downsample.1", cout)
        cin = cout
    return shapes


# ManyDepth's multi-frame encoder adds these around its cost volume (96 depth bins).
MATCHING_EXTRA = OrderedDict([
    ("prematching_conv.0.weight", (16, 64, 1, 1)),
    ("prematching_conv.0.bias", (16,)),
    ("reduce_conv.0.weight", (64, 64 + 96, 3, 3)),
    ("reduce_conv.0.bias", (64,)),
])


def depth_decoder_shapes(enc=(64, 64, 128, 256, 512), ch=(16, 32, 64, 128, 256)):
    shapes = OrderedDict()
    index = 0
    for i in range(4, -1, -1):
        cin = enc[4] if i == 4 else ch[i + 1]
        for cin_ in (cin, ch[i] + (enc[i - 1] if i > 0 else 0)):  # upconv (i, 0), (i, 1)
            shapes[f"decoder.{index}.conv.conv.weight"] = (ch[i], cin_, 3, 3)
            shapes[f"decoder.{index}.conv.conv.bias"] = (ch[i],)
            index += 1
    for s in range(4):
        shapes[f"decoder.{index}.conv.weight"] = (1, ch[s], 3, 3)
        shapes[f"decoder.{index}.conv.bias"] = (1,)
        index += 1
    return shapes


def pose_decoder_shapes(enc=512):
    return OrderedDict([
        ("net.0.weight", (256, enc, 1, 1)), ("net.0.bias", (256,)),
        ("net.1.weight", (256, 256, 3, 3)), ("net.1.bias", (256,)),
        ("net.2.weight", (256, 256, 3, 3)), ("net.2.bias", (256,)),
        ("net.3.weight", (6, 256, 1, 1)), ("net.3.bias", (6,)),
    ])


# ---- key mapping, per kind ----


def map_encoder_key(key, matching):
    """Our name for a key of an encoder checkpoint, or None to drop it (with the reason).
    `matching`: the state dict is ManyDepth's ResnetEncoderMatching (it has layer0.* keys), whose
    layer1.1.N is torchvision's layer1.N (in torchvision's own layout layer1.1 is a block)."""
    if key.startswith("encoder."):  # Monodepth2's ResnetEncoder wraps torchvision's ResNet
        key = key[len("encoder."):]
    if key.startswith("fc."):
        return None, "classifier"
    if key.startswith(("backprojector.", "projector.")):
        return None, "pixel grid derived from the image size"
    if not matching:
        return key, None
    m = re.match(r"layer0\.([01])\.(.*)$", key)  # ManyDepth: Sequential(conv1, bn1, relu)
    if m:
        return ("conv1." if m.group(1) == "0" else "bn1.") + m.group(2), None
    m = re.match(r"layer1\.1\.(.*)$", key)  # ManyDepth: Sequential(maxpool, layer1)
    if m:
        return "layer1." + m.group(1), None
    return key, None


POSE_CONVS = {"squeeze": 0, "pose_0": 1, "pose_1": 2, "pose_2": 3}


def map_pose_key(key):
    m = re.match(r"convs\.(.+)\.(weight|bias)$", key)
    if not m:
        return key, None
    name = re.sub(r"[^a-z0-9]+", "_", m.group(1).lower()).strip("_")  # ('pose', 0) -> pose_0
    if name not in POSE_CONVS:
        return key, None  # reported as unknown by the shape check
    return f"net.{POSE_CONVS[name]}.{m.group(2)}", None


# ---- loading ----


def restricted_pickle_module():
    """A pickle module for torch.load that rebuilds tensors, dicts and plain numbers but refuses
    every other global, so that loading a checkpoint cannot run code from it. (torch 1.13's own
    weights_only=True refuses the Python floats that ManyDepth's encoder.pth holds.)"""
    import pickle
    import types

    allowed = {("collections", "OrderedDict"), ("torch", "Size"), ("torch", "device"),
               ("torch._tensor", "_rebuild_from_type_v2"), ("torch", "Tensor"),
               ("torch.nn.parameter", "Parameter"), ("numpy.core.multiarray", "scalar"),
               ("numpy", "dtype"), ("builtins", "set"), ("builtins", "bool"),
               ("builtins", "int"), ("builtins", "float")}

    class Unpickler(pickle.Unpickler):
        def find_class(self, module, name):
            if (module, name) in allowed or (module == "torch._utils" and
                                             name.startswith("_rebuild_")):
                return super().find_class(module, name)
            raise pickle.UnpicklingError(f"refusing to load the global {module}.{name}")

    m = types.ModuleType("restricted_pickle")
    m.Unpickler = Unpickler
    m.load = lambda f, **kw: Unpickler(f, **kw).load()
    m.__name__ = "restricted_pickle"
    return m


def torch_load_restricted(path):
    """torch.load through restricted_pickle_module(). torch 1.13's torch.load ignores its
    pickle_module argument unless weights_only is set (and then refuses it), so this calls the
    loaders behind it: _load for the zip format (torch >= 1.6), _legacy_load for the older one
    (Monodepth2's published models). Falls back to weights_only=True if they are gone."""
    import torch
    import torch.serialization as S

    if not all(hasattr(S, n) for n in ("_is_zipfile", "_open_zipfile_reader", "_load",
                                       "_legacy_load")):
        return torch.load(path, map_location="cpu", weights_only=True)
    module = restricted_pickle_module()
    with open(path, "rb") as f:
        if S._is_zipfile(f):
            with S._open_zipfile_reader(f) as z:
                return S._load(z, "cpu", module, encoding="utf-8")
        return S._legacy_load(f, "cpu", module, encoding="utf-8")


def load_pth(path, trust):
    import torch

    if not os.path.isfile(path):
        raise ConvertError(f"{path}: no such file")
    try:
        if trust:
            obj = torch.load(path, map_location="cpu")
        else:
            obj = torch_load_restricted(path)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds; all mean "cannot read"
        # Only the restricted unpickler's refusal of a global means "other Python objects";
        # anything else (a short read, a broken zip, EOF) is a damaged file, --trust or not.
        refused = "refusing to load the global" in str(e)
        if refused and not trust:
            hint = " (it holds other Python objects: rerun with --trust if you trust the file)"
        else:
            hint = f" (truncated or corrupt: {os.path.getsize(path)} bytes)"
        raise ConvertError(f"{path}: cannot load with torch.load: {e}{hint}") from None
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise ConvertError(f"{path}: expected a state dict (a dict of tensors), got "
                           f"{type(obj).__name__}")
    return obj


def detect_kind(path, sd):
    base = os.path.basename(path)
    if base in FOLDER_FILES:
        return FOLDER_FILES[base]
    keys = list(sd)
    if any(k.startswith("encoder.") or k.startswith("layer0.") for k in keys):
        return "encoder"
    if any(k.startswith("decoder.") for k in keys):
        return "depth"
    if any(k.startswith("net.") or k.startswith("convs.") for k in keys):
        return "pose"
    if "conv1.weight" in sd:
        return "resnet18"
    raise ConvertError(f"{path}: cannot tell what this state dict is (first keys: "
                       f"{', '.join(keys[:4])}); pass --kind")


def to_f32(path, key, value):
    import torch

    if not isinstance(value, torch.Tensor):
        raise ConvertError(f"{path}: key \"{key}\" is a {type(value).__name__}, not a tensor")
    if value.is_floating_point():
        return value.detach().to(torch.float32).contiguous()
    if key.endswith("num_batches_tracked") and value.dtype == torch.int64 and value.dim() == 0:
        n = int(value.item())
        if n >= 2 ** 24:
            print(f"note: {path}: {key} = {n} is not exact in float32", file=sys.stderr)
        return value.to(torch.float32)
    raise ConvertError(f"{path}: key \"{key}\" has dtype {value.dtype}; only floating point "
                       f"tensors (and an int64 num_batches_tracked) can be converted")


def convert_state_dict(path, sd, kind, log):
    """-> (OrderedDict name -> float32 tensor, metadata dict of strings)."""
    import torch

    metadata = OrderedDict(source=os.path.basename(path), kind=kind)
    out = OrderedDict()
    dropped = []
    matching = any(k.startswith("layer0.") for k in sd)

    def put(name, key, value):
        if name in out:
            raise ConvertError(f"{path}: key \"{key}\" maps to \"{name}\", which another key "
                               f"already gave")
        out[name] = to_f32(path, key, value)

    for key, value in sd.items():
        if kind in ("encoder", "pose_encoder") and key in ENCODER_METADATA:
            v = value.item() if isinstance(value, torch.Tensor) and value.numel() == 1 else value
            log(f"{path}: {key} = {v}")
            metadata[key] = str(v)
            continue
        if kind in ("encoder", "pose_encoder"):
            name, why = map_encoder_key(key, matching)
        elif kind == "pose":
            name, why = map_pose_key(key)
        elif kind in ("resnet18", "plain"):
            name, why = (None, "classifier") if key.startswith("fc.") else (key, None)
        else:
            name, why = key, None
        if name is None:
            dropped.append(f"{key} ({why})")
            continue
        put(name, key, value)

    if kind == "pose" and "net.3.weight" in out and out["net.3.weight"].shape[0] == 12:
        # Monodepth2 / ManyDepth predict 2 frames (12 outputs) and use only the first 6.
        out["net.3.weight"] = out["net.3.weight"][:6].contiguous()
        if "net.3.bias" in out:
            out["net.3.bias"] = out["net.3.bias"][:6].contiguous()
        log(f"{path}: net.3 predicts 2 frames (12 outputs); kept the first frame's 6, the ones "
            f"the authors' trainers use")
    for d in dropped:
        log(f"{path}: dropped {d}")
    if kind != "plain":
        check_shapes(path, kind, out)
    return out, metadata


def check_shapes(path, kind, out):
    if kind in ("resnet18", "encoder", "pose_encoder"):
        c = out.get("conv1.weight")
        in_channels = c.shape[1] if c is not None and c.dim() == 4 else 3
        if in_channels not in (3, 6):
            raise ConvertError(f"{path}: key \"conv1.weight\" has {in_channels} input channels; "
                               f"the encoder takes 1 or 2 frames (3 or 6)")
        expected = resnet18_shapes(in_channels)
        if kind == "encoder" and any(k in out for k in MATCHING_EXTRA):
            expected.update(MATCHING_EXTRA)
    elif kind == "depth":
        expected = depth_decoder_shapes()
    elif kind == "pose":
        expected = pose_decoder_shapes()
    else:
        raise ConvertError(f"unknown kind {kind}")
    for name, t in out.items():
        if name not in expected:
            raise ConvertError(f"{path}: unexpected key \"{name}\" for a {kind} state dict "
                               f"(not a parameter of our module; is this a ResNet18?)")
        if tuple(t.shape) != tuple(expected[name]):
            raise ConvertError(f"{path}: key \"{name}\" has shape {list(t.shape)}, our module "
                               f"expects {list(expected[name])}")
    missing = [n for n in expected if n not in out]
    if missing:
        raise ConvertError(f"{path}: missing key \"{missing[0]}\" ({len(missing)} missing in all) "
                           f"for a {kind} state dict")


# ---- writing ----


def write_safetensors(path, tensors, metadata):
    """8-byte LE header length, JSON header (space-padded to a multiple of 8), F32 data."""
    header = OrderedDict()
    if metadata:
        header["__metadata__"] = OrderedDict((str(k), str(v)) for k, v in metadata.items())
    blobs, offset = [], 0
    for name in sorted(tensors):
        t = tensors[name]
        data = t.contiguous().numpy().astype("<f4").tobytes()
        header[name] = OrderedDict(dtype="F32", shape=list(t.shape),
                                   data_offsets=[offset, offset + len(data)])
        blobs.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)
    return 8 + len(text) + offset


def convert_file(src, dst, kind, trust, log):
    sd = load_pth(src, trust)
    if kind == "auto":
        kind = detect_kind(src, sd)
    tensors, metadata = convert_state_dict(src, sd, kind, log)
    size = write_safetensors(dst, tensors, metadata)
    log(f"{src} -> {dst}: {kind}, {len(tensors)} tensors, {size} bytes")


def convert_folder(src, dst, trust, log):
    if os.path.exists(dst) and not os.path.isdir(dst):
        raise ConvertError(f"{dst}: the input is a folder, so the output must be a folder")
    found = 0
    for name in sorted(os.listdir(src)):
        if not name.endswith(".pth"):
            continue
        if name not in FOLDER_FILES:
            log(f"{os.path.join(src, name)}: skipped (not a network: "
                f"{'optimiser state' if name.startswith('adam') else 'unknown file'})")
            continue
        convert_file(os.path.join(src, name),
                     os.path.join(dst, name[:-len(".pth")] + ".safetensors"),
                     FOLDER_FILES[name], trust, log)
        found += 1
    if not found:
        raise ConvertError(f"{src}: no checkpoint file ({', '.join(FOLDER_FILES)}) in the folder")


def main(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__[__doc__.index("What it reads:"):],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="a .pth state dict, or a Monodepth2-family checkpoint folder")
    p.add_argument("output", help="a .safetensors file (or a folder, for a folder input)")
    p.add_argument("--kind", choices=KINDS, default="auto",
                   help="what a single .pth holds (default: from its file name, else its keys); "
                        "'plain' converts any state dict with torchvision's conventions (drops "
                        "fc.*, num_batches_tracked to F32) without checking the architecture")
    p.add_argument("--trust", action="store_true",
                   help="unpickle arbitrary Python objects (needed for some old checkpoints; "
                        "only for files you trust)")
    p.add_argument("--quiet", action="store_true", help="print errors only")
    args = p.parse_args(argv)
    log = (lambda msg: None) if args.quiet else (lambda msg: print(msg))
    try:
        if os.path.isdir(args.input):
            if args.kind != "auto":
                raise ConvertError("--kind applies to a single .pth, not a folder")
            convert_folder(args.input, args.output, args.trust, log)
        else:
            convert_file(args.input, args.output, args.kind, args.trust, log)
    except ConvertError as e:
        print(f"convert_torch_weights: error: {e}", file=sys.stderr)
        return 1
    except ImportError:
        print("convert_torch_weights: error: needs PyTorch (Debian: apt-get install "
              "python3-torch; run with /usr/bin/python3)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
