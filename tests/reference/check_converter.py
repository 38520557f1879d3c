#!/usr/bin/python3
"""Checks tools/convert_torch_weights.py on full-size checkpoints built here (nothing downloaded):
  1. a torchvision resnet18 state dict (.pth, with fc.* and int64 num_batches_tracked);
  2. a Monodepth2 checkpoint folder (legacy torch format; encoder.pth with "encoder." keys and height / width /
     use_stereo, depth.pth, pose_encoder.pth with 6 input channels, pose.pth predicting 2 frames,
     adam.pth to be skipped);
  3. a ManyDepth / DynamicDepth folder (the matching encoder's layer0 / layer1.1 names, its cost
     volume convolutions and pixel grids, min/max_depth_bin, "convs.*" pose keys, mono_encoder.pth
     and mono_depth.pth);
  4. bad input: each error must name the file and the key.
Each converted file is read back by the independent reader below and compared exactly (names,
shapes, values) with what our modules expect. Run by gen_nn_fixtures.py; on its own:
    /usr/bin/python3 tests/reference/check_converter.py
"""
import json
import os
import struct
import subprocess
import sys
import tempfile
from collections import OrderedDict

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import nn_reference as R  # noqa: E402

CONVERTER = os.path.join(ROOT, "tools", "convert_torch_weights.py")


def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    assert n % 8 == 0, f"{path}: header length {n} is not a multiple of 8"
    header = json.loads(data[8:8 + n].decode("utf-8"))
    meta = header.pop("__metadata__", {})
    body = data[8 + n:]
    out, end = OrderedDict(), 0
    for name, h in sorted(header.items(), key=lambda kv: kv[1]["data_offsets"][0]):
        assert h["dtype"] == "F32", (path, name, h["dtype"])
        b, e = h["data_offsets"]
        assert b == end, f"{path}: {name} does not start where the previous tensor ended"
        count = int(np.prod(h["shape"])) if h["shape"] else 1
        assert e - b == 4 * count, (path, name)
        out[name] = torch.from_numpy(np.frombuffer(body[b:e], "<f4").copy()).reshape(h["shape"])
        end = e
    assert end == len(body), f"{path}: {len(body) - end} bytes after the last tensor"
    return out, meta


def convert(*args):
    r = subprocess.run([sys.executable, CONVERTER, *args], capture_output=True, text=True)
    return r.returncode, r.stdout, r.stderr


def expect_ok(*args):
    code, out, err = convert(*args)
    assert code == 0, f"converter failed on {args}:\n{out}\n{err}"
    return out


def expect_error(needles, *args):
    code, out, err = convert(*args)
    assert code == 1, f"converter should have failed on {args}:\n{out}\n{err}"
    for n in needles:
        assert n in err, f"error for {args} does not name {n!r}: {err}"
    return err


def hashed_state_dict(module, prefix):
    """The module's state dict (float32) with hashed parameters and running statistics."""
    R.hash_init_(module, prefix)
    sd = OrderedDict()
    for n, t in module.state_dict().items():
        if n.endswith("running_mean"):
            t = R.hash_values(prefix + n, tuple(t.shape), 0.0, R.f32(0.2)).float()
        elif n.endswith("running_var"):
            t = R.hash_values(prefix + n, tuple(t.shape), 1.0, 0.5).float()
        elif n.endswith("num_batches_tracked"):
            t = torch.tensor(5, dtype=torch.int64)
        sd[n] = t.clone()
    return sd


def torchvision_resnet18(prefix, num_frames=1):
    import torchvision

    r = torchvision.models.resnet18()
    if num_frames != 1:
        r.conv1 = torch.nn.Conv2d(3 * num_frames, 64, 7, 2, 3, bias=False)
    return hashed_state_dict(r, prefix)


def ours_from(sd):
    """What our encoder's state dict must be: torchvision's minus fc, all float32."""
    return OrderedDict((k, v.to(torch.float32)) for k, v in sd.items() if not k.startswith("fc."))


def compare(path, want):
    got, meta = read_safetensors(path)
    assert list(sorted(got)) == list(sorted(want)), (
        f"{path}: names differ: extra {sorted(set(got) - set(want))[:5]}, "
        f"missing {sorted(set(want) - set(got))[:5]}")
    for n, w in want.items():
        assert tuple(got[n].shape) == tuple(w.shape), (path, n, got[n].shape, w.shape)
        assert torch.equal(got[n], w.to(torch.float32)), f"{path}: values of {n} differ"
    return meta


def main():
    with tempfile.TemporaryDirectory() as tmp:
        # 1. torchvision ResNet18.
        tv = torchvision_resnet18("tv:")
        src = os.path.join(tmp, "resnet18-hashed.pth")
        torch.save(tv, src)
        out = expect_ok(src, os.path.join(tmp, "resnet18.safetensors"))
        assert "resnet18" in out and "dropped fc.weight" in out, out
        compare(os.path.join(tmp, "resnet18.safetensors"), ours_from(tv))

        # 2. Monodepth2 folder.
        md = os.path.join(tmp, "monodepth2")
        os.makedirs(md)
        enc = torchvision_resnet18("md_enc:")
        enc_pth = OrderedDict(("encoder." + k, v) for k, v in enc.items())
        enc_pth.update(height=192, width=640, use_stereo=False)
        # Monodepth2's published models predate torch 1.6: the legacy (non-zip) format.
        torch.save(enc_pth, os.path.join(md, "encoder.pth"), _use_new_zipfile_serialization=False)
        depth = hashed_state_dict(R.DepthDecoder(), "md_depth:")
        torch.save(depth, os.path.join(md, "depth.pth"), _use_new_zipfile_serialization=False)
        penc = torchvision_resnet18("md_penc:", num_frames=2)
        torch.save(OrderedDict(("encoder." + k, v) for k, v in penc.items()),
                   os.path.join(md, "pose_encoder.pth"))
        pose12 = hashed_state_dict(R.PoseDecoder(outputs=12), "md_pose:")
        torch.save(pose12, os.path.join(md, "pose.pth"))
        torch.save({"state": {}, "param_groups": []}, os.path.join(md, "adam.pth"))
        out_dir = os.path.join(tmp, "md_out")
        out = expect_ok(md, out_dir)
        assert "adam.pth: skipped" in out and "height = 192" in out, out
        meta = compare(os.path.join(out_dir, "encoder.safetensors"), ours_from(enc))
        assert meta.get("height") == "192" and meta.get("width") == "640", meta
        assert meta.get("use_stereo") == "False", meta
        compare(os.path.join(out_dir, "depth.safetensors"), depth)
        compare(os.path.join(out_dir, "pose_encoder.safetensors"), ours_from(penc))
        pose6 = OrderedDict(pose12)
        pose6["net.3.weight"], pose6["net.3.bias"] = pose12["net.3.weight"][:6], pose12[
            "net.3.bias"][:6]
        compare(os.path.join(out_dir, "pose.safetensors"), pose6)
        assert sorted(os.listdir(out_dir)) == ["depth.safetensors", "encoder.safetensors",
                                               "pose.safetensors", "pose_encoder.safetensors"]

        # 3. ManyDepth / DynamicDepth folder.
        mf = os.path.join(tmp, "manydepth")
        os.makedirs(mf)
        menc = torchvision_resnet18("mf_enc:")
        matching = OrderedDict()
        for k, v in menc.items():
            if k.startswith("fc."):
                continue
            if k.startswith("conv1."):
                k = "layer0.0." + k[len("conv1."):]
            elif k.startswith("bn1."):
                k = "layer0.1." + k[len("bn1."):]
            elif k.startswith("layer1."):
                k = "layer1.1." + k[len("layer1."):]
            matching[k] = v
        extra = OrderedDict()
        for n, s in [("prematching_conv.0.weight", (16, 64, 1, 1)), ("prematching_conv.0.bias",
                     (16,)), ("reduce_conv.0.weight", (64, 160, 3, 3)),
                     ("reduce_conv.0.bias", (64,))]:
            extra[n] = R.hash_values("mf:" + n, s, 0.0, R.f32(0.2)).float()
        matching.update(extra)
        matching["backprojector.id_coords"] = torch.zeros(2, 48, 160)
        matching["backprojector.ones"] = torch.ones(96, 1, 7680)
        matching["projector.dummy"] = torch.zeros(1)
        matching.update(height=192, width=640, min_depth_bin=torch.tensor(0.53),
                        max_depth_bin=17.5)
        torch.save(matching, os.path.join(mf, "encoder.pth"))
        want = ours_from(menc)
        want.update(extra)
        pconvs = hashed_state_dict(R.PoseDecoder(outputs=12), "mf_pose:")
        renamed = OrderedDict()
        for k, v in pconvs.items():
            i, what = k.split(".")[1], k.split(".")[2]
            renamed[f"convs.{['squeeze', 'pose_0', 'pose_1', 'pose_2'][int(i)]}.{what}"] = v
        torch.save(renamed, os.path.join(mf, "pose.pth"))
        monoenc = torchvision_resnet18("mf_mono:")
        torch.save(OrderedDict(("encoder." + k, v) for k, v in monoenc.items()),
                   os.path.join(mf, "mono_encoder.pth"))
        monodepth = hashed_state_dict(R.DepthDecoder(), "mf_mdepth:")
        torch.save(monodepth, os.path.join(mf, "mono_depth.pth"))
        out_dir = os.path.join(tmp, "mf_out")
        out = expect_ok(mf, out_dir)
        assert "min_depth_bin = 0.529999" in out and "max_depth_bin = 17.5" in out, out
        assert "dropped backprojector.id_coords" in out, out
        meta = compare(os.path.join(out_dir, "encoder.safetensors"), want)
        assert float(meta["min_depth_bin"]) == np.float32(0.53), meta
        p6 = OrderedDict(pconvs)
        p6["net.3.weight"], p6["net.3.bias"] = pconvs["net.3.weight"][:6], pconvs["net.3.bias"][:6]
        compare(os.path.join(out_dir, "pose.safetensors"), p6)
        compare(os.path.join(out_dir, "mono_encoder.safetensors"), ours_from(monoenc))
        compare(os.path.join(out_dir, "mono_depth.safetensors"), monodepth)

        # 4. Errors name the file and the key.
        def bad(name, sd):
            p = os.path.join(tmp, name)
            torch.save(sd, p)
            return p

        dst = os.path.join(tmp, "bad.safetensors")
        sd = OrderedDict(tv)
        sd["layer1.2.conv1.weight"] = torch.zeros(64, 64, 3, 3)  # a ResNet34 block
        p = bad("resnet34ish.pth", sd)
        expect_error([p, "layer1.2.conv1.weight", "unexpected"], p, dst)
        sd = OrderedDict(tv)
        sd["layer2.0.conv1.weight"] = torch.zeros(128, 64, 5, 5)
        p = bad("badshape.pth", sd)
        expect_error([p, "layer2.0.conv1.weight", "[128, 64, 5, 5]", "[128, 64, 3, 3]"], p, dst)
        sd = OrderedDict(tv)
        del sd["layer4.1.bn2.running_var"]
        p = bad("missing.pth", sd)
        expect_error([p, "layer4.1.bn2.running_var", "missing"], p, dst)
        sd = OrderedDict(tv)
        sd["bn1.weight"] = sd["bn1.weight"].to(torch.int32)
        p = bad("intweight.pth", sd)
        expect_error([p, "bn1.weight", "torch.int32"], p, dst)
        sd = OrderedDict(depth)
        sd["decoder.3.conv.conv.bias"] = "not a tensor"
        p = bad("depth_str.pth", sd)
        expect_error([p, "decoder.3.conv.conv.bias", "str"], p, dst, "--kind", "depth")
        p = bad("nothing.pth", OrderedDict(foo=torch.zeros(1)))
        expect_error([p, "--kind"], p, dst)
        import argparse

        p = bad("pickled_object.pth", OrderedDict(w=torch.zeros(1), opt=argparse.Namespace(a=1)))
        expect_error([p, "refusing to load the global argparse.Namespace", "--trust"], p, dst)
        expect_error([os.path.join(tmp, "absent.pth"), "no such file"],
                     os.path.join(tmp, "absent.pth"), dst)
        # A file cut short is damaged, not "other Python objects": no --trust hint.
        with open(src, "rb") as f:
            blob = f.read()
        p = os.path.join(tmp, "cut.pth")
        with open(p, "wb") as f:
            f.write(blob[: len(blob) // 2])
        err = expect_error([p, "truncated or corrupt"], p, dst)
        assert "--trust" not in err, "a truncated file must not suggest --trust: " + err
        assert not os.path.exists(dst), "a failed conversion must not leave an output file"
        code, out, _ = convert("--help")
        assert code == 0 and "Monodepth2" in out and "safetensors" in out
    print("check_converter: torchvision, Monodepth2 and ManyDepth conversions exact; "
          "9 kinds of bad input refused naming file and key")


if __name__ == "__main__":
    main()
